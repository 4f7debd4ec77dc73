"""StoreMeta (gtg_meta.json) and manifest entries: the versioned documents of a store, validated on load."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

import gtg_data
from gtg_data.config import config_hash
from gtg_data.errors import SchemaError, StoreError
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.store.format.layout import FORMAT_NAME, FORMAT_VERSION, MIGRATE_COMMAND, StoreLayout

SOURCE_KINDS = ("real", "synthetic", "unknown")
OPTIONAL_META_FIELDS = ("label_inputs", "files", "checksum")  # added in format 2.1 / 2.2; absent in older documents
UNIT_STATUSES = ("committed", "failed")


def now_iso() -> str:
    """UTC time stamp, ISO 8601 with seconds."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def parse_version(v: str, source: str) -> tuple[int, int]:
    try:
        major, minor = (int(x) for x in str(v).split("."))
    except ValueError as exc:
        raise SchemaError(source, f"format_version {v!r} is not MAJOR.MINOR") from exc
    return major, minor


def _check_types(obj, spec: dict[str, type | tuple], source: str):
    for name, types in spec.items():
        value = getattr(obj, name)
        if not isinstance(value, types):
            raise SchemaError(source, f"field {name!r} must be {types}, got {type(value).__name__} {value!r}")


def _empty_counts() -> dict[str, int]:
    return {"units_committed": 0, "units_failed": 0, "graphs": 0, "nodes": 0}


def _empty_classes() -> dict[str, int]:
    return {name: 0 for name in CLASS_NAMES.values()}


@dataclass(kw_only=True)
class StoreMeta:  # mutable: a writer updates counts, files and the update time
    """Root metadata of a store (schemas/store_meta.schema.json)."""

    format: str = FORMAT_NAME  # magic: this folder is a gtg-data store
    format_version: str = FORMAT_VERSION  # MAJOR.MINOR of schemas/store.md
    code_version: str = gtg_data.__version__  # gtg_data.__version__ that last wrote the metadata
    created: str = field(default_factory=now_iso)
    updated: str = field(default_factory=now_iso)
    source: dict[str, Any] = field(default_factory=lambda: {"root": "", "kind": "unknown"})  # GraspNet root
    pipeline_config: dict[str, Any] = field(default_factory=dict)  # full resolved pipeline configuration
    config_hash: str = field(default_factory=lambda: config_hash({}))  # gtg_data.config.config_hash of it
    gripper: Any = "evaluator"  # gripper name or its full definition
    layout: dict[str, Any] = field(default_factory=lambda: dataclasses.asdict(StoreLayout()))
    graph: dict[str, int] = field(default_factory=lambda: {"k": 5, "max_nodes": 140})  # graph shape
    counts: dict[str, int] = field(default_factory=_empty_counts)  # as of the last finalize()
    class_counts: dict[str, int] = field(default_factory=_empty_classes)  # as of the last finalize()
    finalized: str | None = None  # time of the last finalize() (index.parquet, stats.json current then)
    # contact model + content hash of each model's textured.sdf the labels were made with (format 2.1; {}: unknown)
    label_inputs: dict[str, Any] = field(default_factory=dict)
    # format 2.2: [size, crc32c] of the store-wide files finalize writes (manifest.parquet, stats.json, columns/...)
    files: dict[str, list] = field(default_factory=dict)
    checksum: str | None = None  # format 2.2: crc32c of this document without it (set by to_json)

    def __post_init__(self):
        self.validate()

    def validate(self, *, source: str = "gtg_meta.json"):
        _check_types(self, {
            "format": str, "format_version": str, "code_version": str, "created": str, "updated": str,
            "source": dict, "pipeline_config": dict, "config_hash": str, "gripper": (str, dict), "layout": dict,
            "graph": dict, "counts": dict, "class_counts": dict, "finalized": (str, type(None)),
            "label_inputs": dict, "files": dict, "checksum": (str, type(None)),
        }, source)
        if self.format != FORMAT_NAME:
            raise SchemaError(source, f"format is {self.format!r}, expected {FORMAT_NAME!r}")
        parse_version(self.format_version, source)
        if set(self.source) - {"root", "kind"} or self.source.get("kind", "unknown") not in SOURCE_KINDS:
            raise SchemaError(source, f"source must be {{root, kind in {SOURCE_KINDS}}}, got {self.source}")
        try:
            StoreLayout(**self.layout)
        except (TypeError, ValueError) as exc:
            raise SchemaError(source, f"layout: {exc}") from exc
        for name, d, keys in (("graph", self.graph, ("k", "max_nodes")), ("counts", self.counts, tuple(_empty_counts())),
                              ("class_counts", self.class_counts, tuple(_empty_classes()))):
            if set(d) != set(keys) or not all(isinstance(v, int) and v >= 0 for v in d.values()):
                raise SchemaError(source, f"{name} must map exactly {list(keys)} to non-negative ints, got {d}")

    @property
    def store_layout(self) -> StoreLayout:
        return StoreLayout(**self.layout)

    def to_json(self) -> str:
        """The document, with `checksum` set to the crc32c of its canonical JSON (so an edit is detected)."""
        body = json.loads(json.dumps({k: v for k, v in dataclasses.asdict(self).items() if k != "checksum"},
                                     default=str))
        self.checksum = meta_checksum(body)
        return json.dumps({**body, "checksum": self.checksum}, indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str | bytes, source: str = "gtg_meta.json", *, accept_majors=None,
                  check_checksum: bool = True) -> StoreMeta:
        """Parse and validate; a MAJOR format version other than this code's (or `accept_majors`) is a StoreError,
        and so (with check_checksum) is a document whose `checksum` does not match its content (edited or damaged)."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SchemaError(source, f"not valid JSON: {exc}") from exc
        if not isinstance(data, dict):
            raise SchemaError(source, "must be a JSON object")
        if data.get("format") != FORMAT_NAME:
            raise StoreError(f"{source}: not a gtg-data store document (format={data.get('format')!r})")
        major, minor = parse_version(data.get("format_version", ""), source)
        ours, our_minor = parse_version(FORMAT_VERSION, "gtg_data")
        if major != ours and major not in (accept_majors or ()):
            store = source.rsplit("/", 1)[0] if "/" in source else "STORE"
            hint = (f"convert it with `{MIGRATE_COMMAND.replace('STORE', store)}`" if major < ours
                    else "use a newer gtg-data")
            raise StoreError(
                f"{source}: store format version {data.get('format_version')} is not readable by gtg-data "
                f"{gtg_data.__version__} (format {FORMAT_VERSION}); {hint}"
            )
        if check_checksum:  # after the version: another MAJOR may checksum differently
            problem = checksum_problem(data)
            if problem:
                raise StoreError(f"{source}: {problem}")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown and (major, minor) > (ours, our_minor):  # a newer MINOR only adds optional fields: ignore them
            data = {k: v for k, v in data.items() if k in fields}
        elif unknown:
            raise SchemaError(source, f"unknown field(s) {unknown}")
        missing = sorted(f for f in fields if f not in data and f not in OPTIONAL_META_FIELDS)
        if missing:
            raise SchemaError(source, f"missing field(s) {missing}")
        meta = cls.__new__(cls)
        for f in dataclasses.fields(cls):  # fields added in a minor version: their default when absent
            if f.name in OPTIONAL_META_FIELDS and f.name not in data:
                setattr(meta, f.name, f.default if f.default_factory is dataclasses.MISSING else f.default_factory())
        for k, v in data.items():
            setattr(meta, k, v)
        meta.validate(source=source)
        return meta


def meta_checksum(body: dict) -> str:
    """crc32c (8 hex) of a gtg_meta.json document without its `checksum`, in canonical JSON."""
    from gtg_data.store.format.integrity import crc32c_hex

    text = json.dumps({k: v for k, v in body.items() if k != "checksum"}, sort_keys=True, separators=(",", ":"))
    return crc32c_hex(text.encode())


def checksum_problem(data: dict) -> str | None:
    """Why a parsed gtg_meta.json does not match its own checksum, or None (also None without one: format < 2.2)."""
    want = data.get("checksum")
    if want is None:
        return None
    got = meta_checksum(data)
    if got != want:
        return (f"crc32c checksum {got} of its content does not match its recorded checksum {want}: edited or "
                "damaged (run `gtg-data verify STORE`; `gtg-data repair STORE` rebuilds it)")
    return None


MANIFEST_FIELDS: dict[str, type | tuple] = {
    "key": str, "scene": int, "camera": str, "frame": int, "status": str, "format_version": str,
    "num_graphs": int, "num_nodes": int, "candidate_hash": (str, type(None)), "label_hash": (str, type(None)),
    "config_hashes": dict, "timings": dict, "class_counts": dict, "error": (str, type(None)),
    "traceback": (str, type(None)), "written": str, "relabelled": (str, type(None)), "host": str, "pid": int,
    "run_id": (str, type(None)), "code_version": str, "extra_columns": dict, "partial_stats": (dict, type(None)),
    "stored_bytes": int, "files": dict, "index_part": (list, type(None)),
}


# fields absent in older entries (1.0: extra_columns; 1.x: partial_stats, stored_bytes; migrated 1.x and
# records written before checksums: files), filled on load; format 2 writers always write them (a committed
# record without partial_stats is repaired by finalize; one without files is checked by content hash)
OPTIONAL_MANIFEST_FIELDS: dict[str, object] = {"extra_columns": {}, "partial_stats": None, "stored_bytes": 0,
                                               "files": {}, "index_part": None}
PARTIAL_STATS_FIELDS = ("score_histogram", "source_counts", "nodes_histogram", "nodes_min", "nodes_max",
                        "inside_total")


def validate_manifest_entry(entry: dict, source: str) -> dict:
    """Check a manifest/<key>.json document against schemas/manifest_entry.schema.json."""
    if not isinstance(entry, dict):
        raise SchemaError(source, "manifest entry must be a JSON object")
    for name, default in OPTIONAL_MANIFEST_FIELDS.items():
        entry.setdefault(name, type(default)(default) if isinstance(default, dict) else default)
    missing = sorted(set(MANIFEST_FIELDS) - set(entry))
    if missing:
        raise SchemaError(source, f"manifest entry misses field(s) {missing}")
    for name, types in MANIFEST_FIELDS.items():
        v = entry[name]
        if not isinstance(v, types) or (isinstance(v, bool) and types is int):
            raise SchemaError(source, f"manifest field {name!r} must be {types}, got {v!r}")
    if entry["status"] not in UNIT_STATUSES:
        raise SchemaError(source, f"manifest status must be one of {UNIT_STATUSES}, got {entry['status']!r}")
    ps = entry["partial_stats"]
    if ps is not None and sorted(ps) != sorted(PARTIAL_STATS_FIELDS):
        raise SchemaError(source, f"manifest partial_stats must have exactly {list(PARTIAL_STATS_FIELDS)}, "
                                  f"got {sorted(ps)}")
    return entry
