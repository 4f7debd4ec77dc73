"""The supported public API (gtg_data.PUBLIC_API): every listed name imports, options are keyword-only
(at most 3 positional parameters per listed function, constructor and public method), listed *Config /
*Result dataclasses are frozen and keyword-only, and docs/ARCHITECTURE.md lists the same names."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import gtg_data
from gtg_data import LIBRARY_CONSTRUCTED, PUBLIC_API

MAX_POSITIONAL = 3
POSITIONAL = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
ARCHITECTURE = Path(__file__).resolve().parents[1] / "docs" / "ARCHITECTURE.md"


def _listed():
    return [(m, n) for m, names in PUBLIC_API.items() for n in names]


def positional_problem(fn, what: str, *, bound: bool = False) -> str | None:
    """None when `fn` takes at most MAX_POSITIONAL positional parameters (besides self/cls when `bound`),
    else the problem in words."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # builtins without a signature
        return None
    params = list(sig.parameters.values())
    if bound and params and params[0].kind in POSITIONAL:
        params = params[1:]
    if any(p.kind is inspect.Parameter.VAR_POSITIONAL for p in params):
        return f"{what} takes *args: make the options keyword-only"
    pos = [p.name for p in params if p.kind in POSITIONAL]
    if len(pos) > MAX_POSITIONAL:
        return f"{what}({', '.join(pos)}): {len(pos)} positional parameters, at most {MAX_POSITIONAL}; options after `*`"
    return None


def _own_methods(cls):
    """(name, function, bound) of the public methods that gtg_data defines on cls or its gtg_data bases."""
    seen = set()
    for base in cls.__mro__:
        if not base.__module__.startswith("gtg_data"):
            continue
        for name, attr in vars(base).items():
            if name.startswith("_") or name in seen:
                continue
            seen.add(name)
            if isinstance(attr, staticmethod):
                yield name, attr.__func__, False
            elif isinstance(attr, classmethod):
                yield name, attr.__func__, True
            elif inspect.isfunction(attr):
                yield name, attr, True


def api_problems(obj, where: str) -> list[str]:
    """Every keyword-only / frozen rule that the listed object `obj` (named `where`) breaks; the constructor
    of a LIBRARY_CONSTRUCTED type is private (its methods are checked)."""
    problems = []
    if inspect.isclass(obj):
        if issubclass(obj, BaseException):
            return []  # the error tree: constructed by the library, its arguments are its message parts
        config_like = obj.__name__.endswith(("Config", "Result"))
        private_init = config_like or where in LIBRARY_CONSTRUCTED  # configs: the kw_only check below
        problem = None if private_init else positional_problem(obj, where)
        if problem:
            problems.append(problem)
        for name, fn, bound in _own_methods(obj):
            problem = positional_problem(fn, f"{where}.{name}", bound=bound)
            if problem:
                problems.append(problem)
        if config_like:
            if not dataclasses.is_dataclass(obj):
                problems.append(f"{where} is a config/result but not a dataclass")
            else:
                if not obj.__dataclass_params__.frozen:
                    problems.append(f"{where} is not frozen: @dataclass(frozen=True, kw_only=True)")
                positional = [f.name for f in dataclasses.fields(obj) if f.init and not f.kw_only]
                if positional:
                    problems.append(f"{where} is not kw_only (positional fields {', '.join(positional)})")
    elif callable(obj):
        problem = positional_problem(obj, where)
        if problem:
            problems.append(problem)
    return problems


def test_public_api_is_listed_without_importing_anything():
    assert PUBLIC_API and all(m.startswith("gtg_data.") for m in PUBLIC_API)
    assert set(LIBRARY_CONSTRUCTED) <= {f"{m}.{n}" for m, n in _listed()}
    assert all(names and len(set(names)) == len(names) for names in PUBLIC_API.values())
    code = "import sys, gtg_data; print(sorted(m for m in sys.modules if m.startswith('gtg_data')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(Path(gtg_data.__file__).parents[1])}).stdout
    assert out.strip() == "['gtg_data']"  # listing the API imports nothing: `import gtg_data` stays cheap


@pytest.mark.parametrize("module", sorted(PUBLIC_API))
def test_every_listed_name_imports(module):
    mod = importlib.import_module(module)
    missing = [n for n in PUBLIC_API[module] if not hasattr(mod, n)]
    assert not missing, f"{module} does not provide {missing}"


def test_listed_functions_take_options_by_keyword_and_configs_are_frozen():
    problems = []
    for module, name in _listed():
        problems += api_problems(getattr(importlib.import_module(module), name), f"{module}.{name}")
    assert not problems, "public API rules broken:\n" + "\n".join(problems)


def test_the_checker_catches_what_it_checks():
    """The rules above fail on what they forbid (so the API test can fail)."""

    def four(a, b, c, d):
        pass

    def ok(a, b, c, *, d=1):
        pass

    def star(*parts):
        pass

    @dataclasses.dataclass
    class LooseConfig:
        a: int = 0

    @dataclasses.dataclass(frozen=True)
    class PositionalResult:
        a: int = 0

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class GoodConfig:
        a: int = 0
        b: int = 0
        c: int = 0
        d: int = 0

    class Thing:
        def method(self, a, b, c, d):
            pass

    Thing.__module__ = "gtg_data.fake"
    assert api_problems(four, "four") and not api_problems(ok, "ok") and api_problems(star, "star")
    assert any("not frozen" in p for p in api_problems(LooseConfig, "LooseConfig"))
    assert any("kw_only" in p for p in api_problems(PositionalResult, "PositionalResult"))
    assert not api_problems(GoodConfig, "GoodConfig")
    assert any("Thing.method" in p for p in api_problems(Thing, "Thing"))


def _documented_api() -> dict[str, set[str]]:
    text = ARCHITECTURE.read_text()
    section = re.search(r"^## Public API\n(.*?)^## ", text, flags=re.S | re.M)
    assert section, "docs/ARCHITECTURE.md has no '## Public API' section"
    block = re.search(r"```text\n(.*?)```", section.group(1), flags=re.S)
    assert block, "the Public API section has no ```text block"
    doc: dict[str, set[str]] = {}
    module = None
    for line in block.group(1).splitlines():
        if not line.strip():
            continue
        if not line.startswith(" "):
            module, _, rest = line.partition(":")
            module = module.strip()
            doc.setdefault(module, set())
        else:
            rest = line
        doc[module] |= {n.strip() for n in rest.split(",") if n.strip()}
    return doc


def test_architecture_page_lists_the_same_api():
    assert _documented_api() == {m: set(names) for m, names in PUBLIC_API.items()}
