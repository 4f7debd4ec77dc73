"""`--where` filters: a small, safe expression language over named columns, evaluated with numpy.

The text is parsed with Python's `ast` (mode "eval") and only a whitelist of node types is accepted:
column names, numbers, strings, booleans, lists/tuples of constants, comparisons (== != < <= > >= in,
not in, chained), `and` / `or` / `not` (and `&` `|` `~`), unary minus, + - * / and abs(). Nothing is
ever passed to eval(); anything else (attributes, calls other than abs, subscripts, lambdas...) is
refused with a one-line error naming the offending piece. Every value the grammar can build is bounded:
the text is at most MAX_LENGTH characters and nests at most MAX_DEPTH levels, and arithmetic takes only
numbers and numeric columns (so no `'palm' * 1000000000` or `[0] * 10**9` is ever built).

    cls == 0 and part == 'palm'        score > 0.5        object_id in [3, 7]        not empty
"""

from __future__ import annotations

import ast
import operator

import numpy as np

from gtg_data.errors import WhereError

_CMP = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
        ast.Gt: operator.gt, ast.GtE: operator.ge}
_ARITH = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}
_BITS = {ast.BitAnd: np.logical_and, ast.BitOr: np.logical_or}
MAX_LENGTH = 2000  # characters of an expression [design choice: a filter is a line, not a program]
MAX_DEPTH = 50  # nesting levels of its syntax tree (e.g. `not not ... x`, parentheses, a + b + ... terms)


def parse_where(expr: str) -> ast.Expression:
    """The checked syntax tree of expr (WhereError if it is not in the grammar)."""
    text = str(expr).strip()
    if len(text) > MAX_LENGTH:
        raise WhereError(text, f"too long: at most {MAX_LENGTH:,} characters are accepted")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise WhereError(expr, f"not a valid expression ({exc.msg})") from None
    except (RecursionError, MemoryError):
        raise WhereError(expr, f"nests too deeply to parse; at most {MAX_DEPTH} levels are accepted") from None
    depth = _depth(tree)
    if depth > MAX_DEPTH:
        raise WhereError(expr, f"nests {depth} levels deep; at most {MAX_DEPTH} are accepted")
    for node in ast.walk(tree):
        ok = isinstance(node, (ast.Expression, ast.BoolOp, ast.And, ast.Or, ast.UnaryOp, ast.Not, ast.USub,
                               ast.UAdd, ast.Invert, ast.Compare, ast.Name, ast.Load, ast.Constant, ast.List,
                               ast.Tuple, ast.BinOp, *_CMP, *_ARITH, *_BITS, ast.In, ast.NotIn))
        if isinstance(node, ast.Call):
            ok = isinstance(node.func, ast.Name) and node.func.id == "abs" and len(node.args) == 1 and not node.keywords
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float, str, bool)):
            ok = False
        if not ok:
            raise WhereError(expr, f"{type(node).__name__} is not allowed (use column names, numbers, strings, "
                                   "comparisons, in [...], and/or/not, + - * / and abs())")
    return tree


def _depth(tree: ast.AST) -> int:
    """Nesting depth of a syntax tree, without recursion."""
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((c, d + 1) for c in ast.iter_child_nodes(node))
    return deepest


def _numeric(v) -> bool:
    """A number (bool included) or a numeric/bool array: what arithmetic may take."""
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "biuf"
    return isinstance(v, (bool, int, float, np.number, np.bool_))


def column_names(expr: str) -> set[str]:
    """Column names an expression reads (abs excluded)."""
    tree = parse_where(expr)
    calls = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and id(n) not in calls
            and n.id not in ("True", "False")}


def evaluate_where(expr: str, columns: dict[str, np.ndarray], *, length: int | None = None) -> np.ndarray:
    """Boolean mask (N,) of the rows of `columns` (name -> (N,) array) for which expr holds."""
    tree = parse_where(expr)
    n = length if length is not None else (len(next(iter(columns.values()))) if columns else 0)

    def ev(node):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, (ast.List, ast.Tuple)):
            vals = [ev(e) for e in node.elts]
            if any(isinstance(v, np.ndarray) for v in vals):
                raise WhereError(expr, "lists may only hold constants")
            return vals
        if isinstance(node, ast.Name):
            if node.id not in columns:
                raise WhereError(expr, f"unknown column {node.id!r}; known: {', '.join(sorted(columns))}")
            return np.asarray(columns[node.id])
        if isinstance(node, ast.Call):  # abs (checked by parse_where)
            return np.abs(ev(node.args[0]))
        if isinstance(node, ast.UnaryOp):
            v = ev(node.operand)
            if isinstance(node.op, ast.USub):
                return -v
            if isinstance(node.op, ast.UAdd):
                return v
            return np.logical_not(v)  # Not, Invert
        if isinstance(node, ast.BinOp):
            a, b = ev(node.left), ev(node.right)
            if type(node.op) in _BITS:
                return _BITS[type(node.op)](a, b)
            for v in (a, b):
                if not _numeric(v):
                    what = f"a {v.dtype} column" if isinstance(v, np.ndarray) else f"the {type(v).__name__} {v!r:.40}"
                    raise WhereError(expr, f"arithmetic takes numbers and numeric columns, not {what}")
            return _ARITH[type(node.op)](a, b)
        if isinstance(node, ast.BoolOp):
            vals = [np.asarray(ev(v), bool) for v in node.values]
            f = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
            out = vals[0]
            for v in vals[1:]:
                out = f(out, v)
            return out
        if isinstance(node, ast.Compare):
            left = ev(node.left)
            out = np.ones(n, bool)
            for op, right_node in zip(node.ops, node.comparators):
                right = ev(right_node)
                if isinstance(op, (ast.In, ast.NotIn)):
                    if not isinstance(right, list):
                        raise WhereError(expr, "'in' needs a list of constants, e.g. cls in [0, 1]")
                    hit = np.isin(np.asarray(left), np.asarray(right, dtype=object if any(
                        isinstance(r, str) for r in right) else None))
                    res = hit if isinstance(op, ast.In) else ~hit
                else:
                    res = _CMP[type(op)](left, right)
                out = out & np.asarray(res, bool)
                left = right
            return out
        raise WhereError(expr, f"{type(node).__name__} is not allowed")  # unreachable after parse_where

    try:
        mask = ev(tree)
    except WhereError:
        raise
    except (TypeError, ValueError, ArithmeticError) as exc:  # ArithmeticError: 1/0, an int too large for numpy
        raise WhereError(expr, f"cannot be evaluated ({type(exc).__name__}: {exc})") from None
    mask = np.asarray(mask)
    if mask.dtype != bool:
        raise WhereError(expr, f"does not give a true/false value per row (got {mask.dtype})")
    return np.broadcast_to(mask, (n,)).copy()
