"""manifest/<key>.json: one commit record per unit; a unit exists for readers only once its entry is written."""

from __future__ import annotations

import json

from gtg_data.errors import SchemaError
from gtg_data.store.fs import StoreFS
from gtg_data.store.layout import MANIFEST_DIR, UnitSpec
from gtg_data.store.meta import validate_manifest_entry


def manifest_path(key: str) -> str:
    return f"{MANIFEST_DIR}/{key}.json"


def read_manifest(fs: StoreFS) -> dict[str, dict]:
    """Every manifest entry (committed and failed), keyed by unit key, in canonical unit order."""
    entries = {}
    for name in fs.listdir(MANIFEST_DIR):
        if not name.endswith(".json") or ".tmp-" in name:
            continue  # temporary files of an interrupted atomic write
        source = f"{fs.url}/{MANIFEST_DIR}/{name}"
        try:
            entry = json.loads(fs.read_bytes(f"{MANIFEST_DIR}/{name}"))
        except json.JSONDecodeError as exc:
            raise SchemaError(source, f"not valid JSON: {exc}") from exc
        validate_manifest_entry(entry, source)
        if entry["key"] != name[: -len(".json")]:
            raise SchemaError(source, f"entry key {entry['key']!r} does not match its file name")
        entries[entry["key"]] = entry
    return {k: entries[k] for k in sorted(entries, key=UnitSpec.parse)}
