"""StoreWriter: create a store, write/commit units (safe from parallel dask tasks), relabel, lock, finalize."""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import socket
import traceback as tb_module

import numpy as np
import zarr

import gtg_data
from gtg_data.config import config_hash, to_dict
from gtg_data.errors import StoreError
from gtg_data.graphs.csr import CSRGraphs
from gtg_data.grasp import GraspArray
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.store.format.arrays import ZARR_JSON, content_hash, encode_arrays, group_document
from gtg_data.store.format.changes import mark_changed
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.integrity import file_checksum, unit_checksums, unit_prefix
from gtg_data.store.format.layout import (
    CANDIDATE_COLUMNS,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_COLUMNS,
    LOCK_FILE,
    META_FILE,
    PROVENANCE_COLUMNS,
    RESERVED_NAMES,
    UNITS_GROUP,
    StoreLayout,
    UnitSpec,
    candidate_array,
    graph_array,
    index_part_path,
    label_array,
    label_group,
    manifest_path,
    unit_path,
)
from gtg_data.store.format.lock import STALE_AFTER_S, StoreLock, read_lock
from gtg_data.store.format.manifest import current_catalog
from gtg_data.store.format.meta import StoreMeta, now_iso
from gtg_data.store.format.objectstore import PROBE_PREFIX
from gtg_data.store.format.partials import (
    partial_stats,
    read_index_part,
    relabel_index_table,
    relabelled_partial_stats,
    table_bytes,
    unit_index_table,
    write_index_part,
)

log = logging.getLogger(__name__)
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")


def _as_dict(obj) -> dict:
    if obj is None:
        return {}
    if hasattr(obj, "to_dict"):
        return dict(obj.to_dict())
    if dataclasses.is_dataclass(obj):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    return dict(obj)


def _class_counts(cls: np.ndarray) -> dict[str, int]:
    counts = np.bincount(np.asarray(cls, np.int64).clip(0), minlength=len(CLASS_NAMES))
    return {name: int(counts[code]) for code, name in CLASS_NAMES.items()}


def _gripper_field(gripper):
    """gtg_meta.json `gripper`: a name or a definition dict (a gripper object is stored as its dict)."""
    if isinstance(gripper, (str, dict)):
        return gripper
    return "evaluator" if gripper is None else to_dict(gripper)


def normalize_labels(labels, n: int, *, source: str = "labels") -> dict[str, np.ndarray]:
    """The seven label columns (LABEL_COLUMNS) cast to their dtypes; ValueError naming what is wrong."""
    d = _as_dict(labels)
    missing = sorted(set(LABEL_COLUMNS) - set(d))
    unknown = sorted(set(d) - set(LABEL_COLUMNS))
    if missing or unknown:
        raise ValueError(f"{source}: missing {missing} / unknown {unknown} label column(s); expected {list(LABEL_COLUMNS)}")
    out = {}
    for name, dtype in LABEL_COLUMNS.items():
        a = np.asarray(d[name]).reshape(-1)
        if len(a) != n:
            raise ValueError(f"{source}.{name} has {len(a)} rows for {n} candidates")
        out[name] = a.astype(dtype)
    return out


class StoreWriter:
    """Writes a gtg-data store at url (local path or fsspec URL).

    The driver creates the store (pipeline_config, source, gripper go into gtg_meta.json) and holds
    the lock; dask tasks open the same url (optionally with the driver's run_id) and call write_unit
    for their own unit only. finalize() is for the driver once all units are done.
    """

    def __init__(self, url, *, pipeline_config=None, source: dict | None = None, gripper=None,
                 label_inputs: dict | None = None,
                 layout: StoreLayout | None = None, graph_k: int = 5, graph_max_nodes: int = 140,
                 run_id: str | None = None, allow_config_change: bool = False,
                 stale_after_s: float = STALE_AFTER_S, heartbeat_s: float = 30.0, check_meta: bool = True):
        self.url = str(url)
        self.fs = StoreFS(url)
        self.run_id = run_id
        self._given_run_id = run_id  # a task's writer works for this run; None: lock-less unless acquire_lock
        self._lock = StoreLock(self.fs, run_id=run_id, stale_after_s=stale_after_s, heartbeat_s=heartbeat_s)
        self._init_args = dict(stale_after_s=stale_after_s, heartbeat_s=heartbeat_s)
        cfg = {} if pipeline_config is None else (
            to_dict(pipeline_config) if dataclasses.is_dataclass(pipeline_config) else dict(pipeline_config))
        # A changed recipe is recorded only once this writer holds the lock (acquire_lock) or, for a lock-less
        # writer, at its first write; a new store is created under a short-lived lock. So a writer refused by
        # the lock leaves the store exactly as it was, and of two writers creating one store the loser is
        # told who holds the lock.
        self._meta_dirty = False
        self._groups_present: set[str] = set()  # groups above units/<key>/ seen to exist (_write_unit_files)
        has_meta = self.fs.exists(META_FILE)
        if not has_meta and not self.fs.is_empty_or_missing() and not self.fs.exists(LOCK_FILE):
            # a writer creating this store may have written its metadata and released its creation lock
            # between the looks above: look at the metadata once more before calling the folder foreign
            has_meta = self.fs.exists(META_FILE)
            if not has_meta:
                raise StoreError(f"{self.url} exists and is not a gtg-data store (no {META_FILE}); "
                                 "refusing to write into it")
        if has_meta:
            self.meta = StoreMeta.from_json(self.fs.read_bytes(META_FILE), f"{self.url}/{META_FILE}",
                                            check_checksum=check_meta)  # off only for `gtg-data repair`
            if pipeline_config is not None and config_hash(cfg) != self.meta.config_hash:
                if not allow_config_change:
                    raise StoreError(
                        f"store {self.url} was written with pipeline config hash {self.meta.config_hash}, this run "
                        f"has {config_hash(cfg)}: write to a new store, or pass allow_config_change=True")
                self.meta.pipeline_config, self.meta.config_hash = cfg, config_hash(cfg)
                self._meta_dirty = True
            if pipeline_config is not None and gripper is not None:  # label fields follow the labels of this run
                g = _gripper_field(gripper)
                if g != self.meta.gripper:
                    self.meta.gripper = g
                    self._meta_dirty = True
            if pipeline_config is not None and label_inputs is not None and label_inputs != self.meta.label_inputs:
                self.meta.label_inputs = dict(label_inputs)
                self._meta_dirty = True
        else:
            # empty, missing, or being created right now by a writer that holds its lock (acquire_lock decides)
            src = dict(source or {"root": "", "kind": "unknown"})
            src = {"root": str(src.get("root", "")), "kind": src.get("kind", "unknown")}
            self.meta = StoreMeta(
                source=src, pipeline_config=cfg, config_hash=config_hash(cfg), gripper=_gripper_field(gripper),
                label_inputs=dict(label_inputs or {}),
                layout=dataclasses.asdict(layout or StoreLayout()),
                graph={"k": int(graph_k), "max_nodes": int(graph_max_nodes)},
            )
            self._lock.acquire(heartbeat=False)
            try:
                self._create_store()
            finally:
                self._lock.release()
        if layout is not None and dataclasses.asdict(layout) != self.meta.layout:
            log.warning("store %s keeps its recorded layout %s; the requested layout %s is ignored",
                        self.url, self.meta.layout, dataclasses.asdict(layout))
        self.layout = self.meta.store_layout

    def _create_store(self) -> None:
        """Write the root group and gtg_meta.json of a new store (the caller holds the lock)."""
        if self.fs.exists(META_FILE):  # created by another writer between the check and the lock
            self.meta = StoreMeta.from_json(self.fs.read_bytes(META_FILE), f"{self.url}/{META_FILE}")
            return
        leftovers = sorted(n for n in set(self.fs.listdir("")) - {LOCK_FILE, "zarr.json", UNITS_GROUP}
                           if not n.startswith(PROBE_PREFIX))  # another writer's conditional-write probe
        if leftovers:
            raise StoreError(f"{self.url} exists and is not a gtg-data store (no {META_FILE}, holds "
                             f"{leftovers[:3]}); refusing to write into it")
        root = zarr.open_group(store=self.fs.zarr_store, mode="a")
        root.attrs.update({"gtg_format": FORMAT_NAME, "format_version": FORMAT_VERSION})
        zarr.open_group(store=self.fs.zarr_store, path=UNITS_GROUP, mode="a")
        self._write_meta()

    def _flush_pending(self) -> None:
        """Record a changed recipe / gripper (after the lock, or at a lock-less writer's first write)."""
        if self._meta_dirty:
            self._write_meta()
            self._meta_dirty = False

    # ---------------------------------------------------------------- pickling for dask tasks
    def __reduce__(self):
        return (_reopen_writer, (self.url, self.run_id, self._init_args))

    # ---------------------------------------------------------------- lock
    def acquire_lock(self, *, heartbeat: bool = True):
        """Take lock.json for this run (StoreError if a live run holds it; a stale lock is taken over)."""
        info = self._lock.acquire(heartbeat=heartbeat)
        self.run_id = self._lock.run_id
        try:
            self._flush_pending()
        except BaseException:
            self._lock.release()
            raise
        return info

    def release_lock(self) -> None:
        self._lock.release()
        self._lock.lost = None
        self.run_id = self._given_run_id

    def heartbeat(self) -> None:
        self._lock.heartbeat()

    def __enter__(self) -> StoreWriter:
        self.acquire_lock()
        return self

    def __exit__(self, *exc) -> None:
        self.release_lock()

    def check_lock(self) -> None:
        """StoreError unless this writer's run still holds lock.json (a writer without a run id: no check).

        Called before every commit: a run whose lock was removed (`gtg-data info --break-lock --force`) or
        taken over by another run commits nothing more."""
        if self.run_id is None:
            return
        if self._lock.info is not None or self._lock.lost is not None:  # the driver: it acquired the lock itself
            self._lock.check()
            return
        held = read_lock(self.fs)  # a task's writer: the driver's run must still hold it
        if held is None:
            raise StoreError(f"store {self.url} is no longer locked by this run {self.run_id} (lock.json was removed): "
                             "committing nothing more")
        if held.run_id != self.run_id:
            raise StoreError(f"store {self.url} is now locked by {held.describe()}, not by this run {self.run_id}")

    def _check_run(self):
        self.check_lock()
        self._flush_pending()

    # ---------------------------------------------------------------- units
    def _entry(self, spec: UnitSpec, status: str, **fields) -> dict:
        entry = {
            "key": spec.key, "scene": int(spec.scene), "camera": spec.camera, "frame": int(spec.frame),
            "status": status, "format_version": FORMAT_VERSION, "num_graphs": 0, "num_nodes": 0,
            "candidate_hash": None, "label_hash": None, "config_hashes": {}, "timings": {},
            "class_counts": _class_counts(np.zeros(0)), "error": None, "traceback": None, "written": now_iso(),
            "relabelled": None, "host": socket.gethostname(), "pid": os.getpid(), "run_id": self.run_id,
            "code_version": gtg_data.__version__, "extra_columns": {}, "partial_stats": None, "stored_bytes": 0,
            "files": {},
        }
        entry.update(fields)
        return entry

    def is_committed(self, unit) -> bool:
        """True when the unit has a committed manifest entry (a rerun may skip it)."""
        key = UnitSpec.parse(unit).key
        if not self.fs.exists(manifest_path(key)):
            return False
        return self.fs.read_json(manifest_path(key)).get("status") == "committed"

    def write_unit(self, unit, *, grasps, provenance=None, labels, graphs: CSRGraphs, config_hashes: dict | None = None,
                   timings: dict | None = None) -> dict:
        """Write one unit's graphs, candidate columns and labels, then commit its manifest entry (last).

        unit: key, (scene, camera, frame) or UnitSpec. grasps: GraspArray / (N,17) array / CandidateSet
        (then provenance=None takes its provenance). provenance: dict of PROVENANCE_COLUMNS arrays
        (absent ones are filled: -1 / False / NaN; source defaults to 0 raw). labels: LabelResult or dict
        of LABEL_COLUMNS. Returns the manifest entry.
        """
        spec = UnitSpec.parse(unit)
        if hasattr(grasps, "grasps") and hasattr(grasps, "provenance"):
            provenance = grasps.provenance if provenance is None else provenance
            grasps = grasps.grasps
        g = grasps if isinstance(grasps, GraspArray) else GraspArray(np.asarray(grasps))
        n = len(g)
        if not isinstance(graphs, CSRGraphs):
            raise ValueError(f"unit {spec.key}: graphs must be CSRGraphs, got {type(graphs).__name__}")
        if graphs.num_graphs != n:
            raise ValueError(f"unit {spec.key}: {graphs.num_graphs} graphs for {n} candidates")
        if graphs.k != self.meta.graph["k"]:
            raise ValueError(f"unit {spec.key}: graphs have k={graphs.k}, the store holds k={self.meta.graph['k']}")
        if n and graphs.num_nodes.max() > self.meta.graph["max_nodes"]:
            raise ValueError(f"unit {spec.key}: a graph has {graphs.num_nodes.max()} nodes > "
                             f"max_nodes={self.meta.graph['max_nodes']}")
        lab = normalize_labels(labels, n, source=f"unit {spec.key} labels")
        cand, extras = self._candidate_columns(spec, n, provenance)
        self._check_run()

        key = spec.key
        mark_changed(self.fs, key)  # the journal first: finalize and readers look at this unit again
        self.fs.delete(manifest_path(key))  # a rewritten unit is invisible until its new commit
        self.fs.delete(index_part_path(key))
        self.fs.delete(unit_path(key))  # leftovers of a crashed attempt
        graph_arrays = {"node_xyz": graphs.node_xyz, "node_region": graphs.node_region, "nbr": graphs.nbr,
                        "node_ptr": graphs.node_ptr, "n_inside": graphs.n_inside}
        lay = self.layout
        cand_arrays = {"grasp": g.array, **cand}
        label_hash = content_hash(lab)
        specs = [(unit_path(key, graph_array(name)), graph_arrays[name], lay.node_chunk, lay.node_shard)
                 for name in ("node_xyz", "node_region", "nbr")]
        specs += [(unit_path(key, graph_array(name)), graph_arrays[name], lay.graph_chunk, lay.graph_shard)
                  for name in ("node_ptr", "n_inside")]
        specs += [(unit_path(key, candidate_array(name)), a, lay.graph_chunk, lay.graph_shard)
                  for name, a in cand_arrays.items()]
        specs += self._label_specs(key, label_hash, lab)
        # what readers and `gtg-data verify` check the unit against: the checksums of the bytes just written
        files = self._write_unit_files(key, specs, fresh=unit_path(key))
        part = unit_index_table(spec, lab, source=cand["source"], node_ptr=graphs.node_ptr, n_inside=graphs.n_inside)
        part_bytes = table_bytes(part)
        entry = self._entry(
            spec, "committed", num_graphs=n, num_nodes=int(graphs.node_ptr[-1]),
            candidate_hash=content_hash({**graph_arrays, **{f"c_{k}": v for k, v in cand_arrays.items()}}),
            label_hash=label_hash, config_hashes=dict(config_hashes or {}), extra_columns=extras,
            timings={k: float(v) for k, v in (timings or {}).items()}, class_counts=_class_counts(lab["cls"]),
            partial_stats=partial_stats(lab["cls"], lab["score"], source=cand["source"], node_ptr=graphs.node_ptr,
                                        n_inside=graphs.n_inside, max_nodes=self.meta.graph["max_nodes"]),
            stored_bytes=sum(size for size, _ in files.values()),
            files=files, index_part=file_checksum(part_bytes),
        )
        self.check_lock()  # the lock may have gone while the arrays were written
        self.fs.write_json(manifest_path(key), entry)  # the commit
        # the index part follows the commit, so index/ never shows an uncommitted unit; a crash before it
        # leaves the journal marker, and finalize writes the missing part from the arrays
        write_index_part(self.fs, spec, part_bytes)
        return entry

    def _candidate_columns(self, spec: UnitSpec, n: int, provenance) -> tuple[dict[str, np.ndarray], dict[str, str]]:
        """The standard candidate columns (absent provenance filled) and the extra provenance columns.

        Extra provenance (e.g. GPG's placement_index, top, surface) is kept as further 1-D candidate
        arrays; returns (columns, {extra name: dtype}).
        """
        prov = _as_dict(provenance)
        out = {
            "scene": np.full(n, spec.scene, np.int16), "frame": np.full(n, spec.frame, np.int16),
            "camera": np.full(n, spec.camera_code, np.uint8),
        }
        extras = {}
        for name, values in prov.items():
            a = np.asarray(values)
            if a.ndim != 1 or len(a) != n:
                raise ValueError(f"unit {spec.key}: provenance {name!r} has shape {a.shape}, expected ({n},)")
            if name in PROVENANCE_COLUMNS:
                out[name] = a.astype(CANDIDATE_COLUMNS[name][0])
            elif name in RESERVED_NAMES or not _NAME_RE.match(name) or a.dtype.kind not in "biuf":
                raise ValueError(f"unit {spec.key}: provenance column {name!r} ({a.dtype}) cannot be stored: names "
                                 f"must be identifiers other than {sorted(RESERVED_NAMES)}, values bool/int/float")
            else:
                out[name] = a
                extras[name] = a.dtype.str
        for name in PROVENANCE_COLUMNS:
            if name not in out:
                dtype, fill = CANDIDATE_COLUMNS[name]
                out[name] = np.full(n, fill, dtype)
        return out, extras

    def _label_specs(self, key: str, label_hash: str, lab: dict[str, np.ndarray]) -> list[tuple]:
        """Array specs of a labelling in units/<key>/labels/<label_hash>/ (versioned, so a relabel commit is atomic)."""
        lay = self.layout
        return [(unit_path(key, label_array(label_hash, name)), a, lay.graph_chunk, lay.graph_shard)
                for name, a in lab.items()]

    def _write_unit_files(self, key: str, specs: list[tuple], *, fresh: str) -> dict[str, list]:
        """Encode the arrays (files byte for byte as zarr writes them), add the zarr.json of the groups on their
        way, write everything (one PUT per file on object stores) and return the `files` record of what was
        written: {path relative to units/<key>/: [size, crc32c]}, from the bytes in memory (no read-back).

        Groups under `fresh` (a folder the caller has just emptied) are new; a group above it is written only
        where absent (as zarr does: the root's attributes are never replaced), looked up once per writer."""
        out = encode_arrays(specs, self.layout)
        doc = group_document()
        groups = set()
        for name, *_ in specs:
            parts = name.strip("/").split("/")[:-1]
            groups.update("/".join(parts[:i]) for i in range(len(parts) + 1))
        known = self._groups_present
        for g in sorted(groups):
            rel = f"{g}/{ZARR_JSON}" if g else ZARR_JSON
            if g == fresh or g.startswith(fresh + "/"):
                out[rel] = doc
            elif g not in known:
                if not self.fs.exists(rel):
                    out[rel] = doc
                known.add(g)
        self.fs.write_files(out)
        prefix = unit_prefix(key)
        return {rel[len(prefix):]: file_checksum(data) for rel, data in sorted(out.items()) if rel.startswith(prefix)}

    def write_labels(self, unit, labels, *, config_hashes: dict | None = None) -> dict:
        """Relabel a committed unit: new labels version, manifest re-commit, old version removed; graphs untouched."""
        key = UnitSpec.parse(unit).key
        if not self.is_committed(key):
            raise StoreError(f"unit {key} of {self.url} is not committed; cannot relabel it")
        from gtg_data.store.format.manifest import read_entry

        entry = read_entry(self.fs, key)
        lab = normalize_labels(labels, entry["num_graphs"], source=f"unit {key} labels")
        self._check_run()
        mark_changed(self.fs, key)
        old = entry["label_hash"]
        new = content_hash(lab)
        old_prefix = label_group(old) + "/" if old and old != new else None
        written = self._write_unit_files(key, self._label_specs(key, new, lab), fresh=unit_path(key, label_group(new)))
        if entry.get("files"):  # the record of the files kept, and the new labels' checksums from their bytes
            files = {rel: v for rel, v in entry["files"].items() if not (old_prefix and rel.startswith(old_prefix))}
            files.update(written)
        else:  # a record migrated from 1.x lists no files: read them
            files = unit_checksums(self.fs, key, skip_prefixes=(old_prefix,) if old_prefix else ())
        files = dict(sorted(files.items()))
        try:
            part = relabel_index_table(read_index_part(self.fs, key, expected=entry.get("index_part")), lab)
        except (FileNotFoundError, StoreError):  # part lost (crash after a commit) or damaged: rebuilt from the arrays
            from gtg_data.store.engine.rebuild import unit_part_and_stats

            part = relabel_index_table(unit_part_and_stats(self.fs, entry, self.meta.graph["max_nodes"])[0], lab)
        ps = entry["partial_stats"]
        if ps is None:
            from gtg_data.store.engine.rebuild import unit_part_and_stats

            ps = unit_part_and_stats(self.fs, entry, self.meta.graph["max_nodes"])[1]
        entry.update(label_hash=new, relabelled=now_iso(), class_counts=_class_counts(lab["cls"]), run_id=self.run_id,
                     partial_stats=relabelled_partial_stats(ps, lab["score"]), format_version=FORMAT_VERSION,
                     files=files)
        part_bytes = table_bytes(part)
        entry["index_part"] = file_checksum(part_bytes)
        if config_hashes:
            entry["config_hashes"] = {**entry["config_hashes"], **config_hashes}
        if old_prefix:  # the new labels' bytes are on disk now; the old ones go after the commit
            entry["stored_bytes"] = sum(size for size, _ in files.values())
        self.check_lock()
        self.fs.write_json(manifest_path(key), entry)  # the commit
        write_index_part(self.fs, key, part_bytes)
        if old and old != new:
            self.fs.delete(unit_path(key, label_group(old)))
        return entry

    def write_failure(self, unit, error, *, traceback: str | None = None, timings: dict | None = None,
                      keep_data: bool = False) -> dict:
        """Record a failed unit (status "failed", error text and traceback); its data, if any, is removed
        (kept with keep_data, e.g. a unit marked damaged by `gtg-data verify`; the next build replaces it)."""
        spec = UnitSpec.parse(unit)
        if isinstance(error, BaseException) and traceback is None:
            traceback = "".join(tb_module.format_exception(type(error), error, error.__traceback__))
        text = f"{type(error).__name__}: {error}" if isinstance(error, BaseException) else str(error)
        self._check_run()
        mark_changed(self.fs, spec.key)
        self.fs.delete(manifest_path(spec.key))
        self.fs.delete(index_part_path(spec.key))
        if not keep_data:
            self.fs.delete(unit_path(spec.key))
        entry = self._entry(spec, "failed", error=text, traceback=traceback,
                            timings={k: float(v) for k, v in (timings or {}).items()})
        self.fs.write_json(manifest_path(spec.key), entry)
        return entry

    # ---------------------------------------------------------------- metadata, index, stats
    def _write_meta(self) -> None:
        from gtg_data.store.format.meta import parse_version

        ours = parse_version(FORMAT_VERSION, "gtg_data")
        have = parse_version(self.meta.format_version, META_FILE)
        if have[0] == ours[0] and have < ours:  # this writer adds the newer MINOR's fields (checksum, files)
            self.meta.format_version = FORMAT_VERSION
        self.meta.updated = now_iso()
        self.meta.code_version = gtg_data.__version__
        self.fs.write_bytes(META_FILE, self.meta.to_json().encode())

    def manifest(self) -> dict[str, dict]:
        """Every commit record now (manifest.parquet overlaid with the journal), keyed by unit, canonical order."""
        from gtg_data.store.format.manifest import list_record_keys

        table, _, _ = current_catalog(self.fs, columns=["record"])
        records = records_of(table)
        present = set(list_record_keys(self.fs))  # one listing: a unit whose record file was deleted is not committed
        return {k: e for k, e in records.items() if k in present}

    def finalize(self, *, show_progress: bool = True, full: bool = False) -> dict:
        """Fold the units touched since the last finalize into manifest.parquet, stats.json, the loader's
        column segments and the gtg_meta.json counts. O(touched units); `full=True` lists every record
        (after a lost journal, or to check a store). Returns the statistics."""
        from gtg_data.store.engine.finalize import finalize_store

        self._check_run()
        return finalize_store(self, show_progress=show_progress, full=full)


def records_of(table) -> dict[str, dict]:
    """{key: commit record} of manifest.parquet rows (their `record` column)."""
    import json

    return {k: json.loads(r) for k, r in zip(table.column("key").to_pylist(), table.column("record").to_pylist())}


def _reopen_writer(url, run_id, init_args):
    return StoreWriter(url, run_id=run_id, **init_args)
