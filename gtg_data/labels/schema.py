"""A small JSON-Schema (draft 2020-12 subset) validator for gtg-data's own schema documents.

`jsonschema` is not a dependency, so this implements exactly the keywords our schemas use: type, enum,
required, properties, additionalProperties (false), items, minItems, minLength, minimum,
exclusiveMinimum and local "$ref" (#/$defs/...). Errors are SchemaError naming the file and the key path.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from gtg_data.errors import SchemaError

_TYPES = {
    "object": dict,
    "array": list,
    "string": str,
    "boolean": bool,
}


def _type_ok(value: Any, name: str) -> bool:
    if name == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if name == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, _TYPES[name])


def _resolve(root: dict, ref: str) -> dict:
    if not ref.startswith("#/"):
        raise ValueError(f"only local $ref are supported, got {ref!r}")
    node: Any = root
    for part in ref[2:].split("/"):
        node = node[part]
    return node


def validate(doc: Any, schema: dict, source: str | Path) -> None:
    """Raise SchemaError(source, "<key path>: problem") at the first violation of `schema` by `doc`."""
    _check(doc, schema, schema, source, "")


def _check(value: Any, node: dict, root: dict, source, path: str) -> None:
    where = path or "<document>"
    if "$ref" in node:
        node = _resolve(root, node["$ref"])
    t = node.get("type")
    if t is not None and not _type_ok(value, t):
        raise SchemaError(source, f"{where}: expected {t}, got {type(value).__name__} {value!r}")
    if "enum" in node and value not in node["enum"]:
        raise SchemaError(source, f"{where}: {value!r} is not one of {node['enum']}")
    if isinstance(value, str) and len(value) < node.get("minLength", 0):
        raise SchemaError(source, f"{where}: string shorter than {node['minLength']}")
    if _type_ok(value, "number"):
        if "minimum" in node and value < node["minimum"]:
            raise SchemaError(source, f"{where}: {value} is below the minimum {node['minimum']}")
        if "exclusiveMinimum" in node and value <= node["exclusiveMinimum"]:
            raise SchemaError(source, f"{where}: {value} must be > {node['exclusiveMinimum']}")
    if isinstance(value, dict):
        for key in node.get("required", []):
            if key not in value:
                raise SchemaError(source, f"{where}: missing required key {key!r}")
        props = node.get("properties", {})
        if node.get("additionalProperties", True) is False:
            extra = sorted(set(value) - set(props))
            if extra:
                raise SchemaError(source, f"{where}: unknown key(s) {extra}; allowed: {sorted(props)}")
        for key, sub in props.items():
            if key in value:
                _check(value[key], sub, root, source, f"{path}.{key}" if path else key)
    if isinstance(value, list):
        if len(value) < node.get("minItems", 0):
            raise SchemaError(source, f"{where}: needs at least {node['minItems']} item(s), got {len(value)}")
        if "items" in node:
            for i, item in enumerate(value):
                _check(item, node["items"], root, source, f"{where}[{i}]")


@cache
def load_schema(name: str) -> dict:
    """A schema document by file name, e.g. "gripper.schema.json".

    Looked up as package data (gtg_data/schemas/) first, then in the repository's schemas/ folder.
    """
    pkg = resources.files("gtg_data") / "schemas" / name
    if pkg.is_file():
        return json.loads(pkg.read_text())
    repo = Path(__file__).resolve().parents[2] / "schemas" / name
    if repo.is_file():
        return json.loads(repo.read_text())
    raise SchemaError(name, f"schema document not found in gtg_data/schemas/ or {repo.parent}")
