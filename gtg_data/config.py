"""Config dataclasses <-> TOML dictionaries, and the stable config hash written into every output.

A field that only trades memory for speed (a batch size, a cell size of an acceleration grid, a thread
count) is declared with `non_content(...)`: its value never changes a result, so `to_dict(cfg,
content_only=True)` (what the pipeline hashes) leaves it out and changing it never forces a rebuild. Every
other field is content: a new field is hashed unless it is marked, so it cannot silently skip a rebuild.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, TypeVar

from gtg_data.errors import SchemaError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

T = TypeVar("T")

NON_CONTENT = "gtg_data.non_content"  # dataclass field metadata key: why the field does not change results


def non_content(default: Any = dataclasses.MISSING, *, why: str) -> Any:
    """A dataclass field that does not change results (memory/speed only), so content hashes leave it out.

    `why` says what it trades (kept in the field's metadata, shown by `non_content_fields`)."""
    if not why:
        raise ValueError("non_content needs a reason (why=...)")
    return dataclasses.field(default=default, metadata={NON_CONTENT: why})


def is_content_field(f: dataclasses.Field) -> bool:
    """False for a field declared with non_content()."""
    return NON_CONTENT not in f.metadata


def non_content_fields(cls_or_obj, prefix: str = "") -> dict[str, str]:
    """{"sub.field": why} of every non_content field of a (nested) config; nested configs are followed through
    their default values (an instance: through its values)."""
    out: dict[str, str] = {}
    obj = cls_or_obj if not isinstance(cls_or_obj, type) else None
    for f in dataclasses.fields(cls_or_obj):
        name = f"{prefix}{f.name}"
        if not is_content_field(f):
            out[name] = f.metadata[NON_CONTENT]
        if obj is not None:
            value = getattr(obj, f.name)
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            value = f.default
        if dataclasses.is_dataclass(value):
            out.update(non_content_fields(value, f"{name}."))
    return out


def to_dict(obj, *, content_only: bool = False) -> dict[str, Any]:
    """Plain dict of a (nested) dataclass; tuples become lists so the result is JSON/TOML friendly.

    content_only: leave out the non_content() fields at every depth (what content hashes are computed from)."""
    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)
                    if not content_only or is_content_field(f)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, Path):
            return str(v)
        return v

    return conv(obj)


def _check_type(f: dataclasses.Field, value, source: str) -> None:
    """A value must have the kind of its field's default (bool, int, float, str); SchemaError naming the key.

    Fields typed Any or a union (e.g. "0-99" or a list of ids) and fields without a plain default are left to
    the dataclass's own checks."""
    default = f.default
    annotation = str(f.type)
    if default is dataclasses.MISSING or default is None or "Any" in annotation or "|" in annotation:
        return
    kind = annotation if annotation in ("bool", "int", "float", "str") else type(default).__name__
    if kind == "bool":
        ok, want = isinstance(value, bool), "a boolean (true/false)"
    elif kind == "int":
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif kind == "float":
        ok, want = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
    elif kind == "str":
        ok, want = isinstance(value, str), "a string"
    elif isinstance(default, tuple):
        ok, want = isinstance(value, (list, tuple, str)), "a list"
    else:
        return
    if not ok:
        raise SchemaError(source, f"key {f.name!r} must be {want}, got {type(value).__name__} {value!r}")


def from_dict(cls: type[T], data: dict[str, Any] | None, source: str = "config") -> T:
    """Build dataclass `cls` from a dict, refusing unknown keys (named in the error) and converting nested dataclasses."""
    data = dict(data or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise SchemaError(source, f"unknown key(s) {unknown} for {cls.__name__}; known: {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        ftype = fields[name].type
        default = fields[name].default_factory if fields[name].default_factory is not dataclasses.MISSING else None
        sub = default() if default is not None else None
        if sub is not None and dataclasses.is_dataclass(sub) and isinstance(value, dict):
            kwargs[name] = from_dict(type(sub), value, f"{source}.{name}")
        elif isinstance(value, list) and isinstance(fields[name].default, tuple):
            kwargs[name] = tuple(value)
        else:
            _check_type(fields[name], value, source)
            kwargs[name] = value
        del ftype
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise SchemaError(source, str(exc)) from exc


def override(cfg: T, values: dict[str, Any]) -> T:
    """A copy of dataclass `cfg` with `values` applied; the one way CLI flags become configs.

    Keys are field names, dotted for nested configs (`"loader.batch_size"`); a None value is skipped (a flag
    that was not given). Each changed dataclass is rebuilt with dataclasses.replace, so its __post_init__
    validates the new values. ValueError for a key that names no field.
    """
    names = {f.name for f in dataclasses.fields(cfg)}
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        if value is None:
            continue
        head, _, rest = key.partition(".")
        if head not in names:
            raise ValueError(f"{type(cfg).__name__} has no field {head!r} (override {key!r})")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[head] = value
    for head, sub in nested.items():
        top[head] = override(getattr(cfg, head), sub)
    return dataclasses.replace(cfg, **top) if top else cfg


def config_hash(obj) -> str:
    """Short, stable hash of a config (dataclass or dict): sha256 of its canonical JSON, 16 hex digits."""
    d = to_dict(obj) if dataclasses.is_dataclass(obj) else obj
    blob = json.dumps(d, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise SchemaError(path, "file not found") from exc
    return parse_toml(data, path)


def parse_toml(data: bytes, source: str | Path) -> dict[str, Any]:
    """The TOML document in `data` (bytes already read from `source`); SchemaError naming `source` if invalid."""
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SchemaError(source, f"not valid TOML: {exc}") from exc
