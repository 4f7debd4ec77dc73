"""`gtg-data verify`: check a whole store against its manifest, unit by unit (dask), and mark damaged units.

Per committed unit: every file listed in its commit record (`files`) exists with its size and
crc32c; every array decodes and has the unit's row count; the decoded candidate/graph and label arrays give
the entry's content hashes (`candidate_hash`, `label_hash`) for units whose records list no files (migrated 1.x stores), and for
every unit with `deep`; the CSR invariants hold (node_ptr starts at 0, never decreases, ends at the node count; n_inside
within each graph; node_region 0 for the first n_inside nodes and 1 after; neighbour indices inside their
graph); class counts equal the entry's. Per store: each committed unit's index part holds one row per graph and
stats.json agrees with the manifest. `mark_damaged` turns damaged units into failed manifest entries, so
the next `gtg-data run` rebuilds exactly those.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from time import perf_counter

import numpy as np
import pyarrow.compute as pc

from gtg_data.errors import GtgDataError, StoreError
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.store.format.arrays import content_hash
from gtg_data.store.format.integrity import array_name, check_file, describe
from gtg_data.store.format.layout import (
    CANDIDATE_COLUMNS,
    GRAPH_ARRAYS,
    LABEL_COLUMNS,
    STATS_FILE,
    candidate_array,
    graph_array,
    index_part_path,
    label_array,
    unit_path,
)

DAMAGED_PREFIX = "damaged (gtg-data verify): "  # error text of a unit marked damaged


@dataclass(frozen=True, kw_only=True)
class Problem:
    """One finding: where (unit, array, file) and what is wrong."""

    unit: str | None
    what: str
    array: str | None = None
    file: str | None = None
    derived: bool = False  # in a file rebuilt from the unit's intact arrays (its index part), not in its data

    def line(self) -> str:
        where = describe(self.unit, self.array, self.file) if self.unit else "store"
        return f"{where}: {self.what}"


@dataclass(kw_only=True)
class UnitVerdict:  # filled in while the unit is checked
    key: str
    problems: list[Problem] = field(default_factory=list)
    bytes_checked: int = 0  # bytes of the unit's files read and checksummed
    files_checked: int = 0
    legacy: bool = False  # record without file checksums (migrated 1.x unit): content hashes only

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(kw_only=True)
class VerifyReport:
    url: str
    verdicts: list[UnitVerdict]
    store_problems: list[Problem]
    seconds: float

    @property
    def ok(self) -> bool:
        return not self.store_problems and all(v.ok for v in self.verdicts)

    @property
    def damaged(self) -> list[UnitVerdict]:
        return [v for v in self.verdicts if not v.ok]

    @property
    def bytes_checked(self) -> int:
        return sum(v.bytes_checked for v in self.verdicts)

    @property
    def mb_per_s(self) -> float:
        return self.bytes_checked / 1e6 / self.seconds if self.seconds > 0 else 0.0


@functools.lru_cache(maxsize=4)
def _store(url: str):
    """One reader per process and store (tasks in threads share it; dask workers open their own)."""
    from gtg_data.store.engine.reader import Store

    return Store(url, verify=False)  # files are checked here, explicitly, once


def verify_unit(url: str, key: str, *, deep: bool = False, k: int | None = None) -> UnitVerdict:
    """All checks of one committed unit (module docstring); never raises for damage, records it.

    The decoded content hashes (sha256 over every decoded byte, the slowest check) are recomputed for 1.0
    units, whose files carry no checksums, and with `deep` for all units. k: the neighbours per node the
    arrays must have (default gtg_meta.json's; verify_store passes the units' own when the metadata is wrong)."""
    from gtg_data.store.format.layout import manifest_path

    store = _store(url)
    try:
        entry = store.record(key)
    except GtgDataError as exc:  # unreadable JSON or schema
        return UnitVerdict(key=key, problems=[
            Problem(unit=key, what=f"file {manifest_path(key)}: its commit record is unreadable: {exc}")])
    if entry is None:
        return UnitVerdict(key=key, problems=[
            Problem(unit=key, what=f"file {manifest_path(key)}: its commit record is missing (manifest.parquet "
                                   "still lists the unit); `gtg-data repair` restores it from there")])
    v = UnitVerdict(key=key, legacy=not entry.get("files"))
    v.problems.extend(_part_problems(store, entry))
    for rel, expected in sorted((entry.get("files") or {}).items()):
        try:
            v.bytes_checked += check_file(store.fs, key, rel, expected=expected, verify=True)
            v.files_checked += 1
        except StoreError as exc:
            v.problems.append(Problem(unit=key, what=str(exc).split(": ", 1)[-1], array=_array_of(rel), file=unit_path(key, rel)))
    if any(not p.derived for p in v.problems):  # the decoded checks below would only repeat the damage of these files
        return v
    _check_content(store, entry, v, hashes=deep or v.legacy, k=k)
    return v


def _part_problems(store, entry: dict) -> list[Problem]:
    """The unit's index part against its record's `index_part` [size, crc32c] (format 2.2 records)."""
    from gtg_data.store.format.integrity import bytes_problem

    expected = entry.get("index_part")
    if not expected or not entry["num_graphs"]:
        return []
    key, part = entry["key"], index_part_path(entry["key"])
    try:
        data = store.fs.read_bytes(part)
    except FileNotFoundError:
        return [Problem(unit=key, what=f"file {part}: index part is missing", derived=True)]
    problem = bytes_problem(data, expected)
    return [Problem(unit=key, what=f"file {part}: {problem.replace('recorded', 'its commit record has')}",
                    derived=True)] if problem else []


def _array_of(rel: str) -> str:
    return array_name(rel.split("/c/", 1)[0] if "/c/" in rel else rel.rsplit("/", 1)[0])


def _check_content(store, entry: dict, v: UnitVerdict, hashes: bool = True, k: int | None = None) -> None:
    key, n, m = entry["key"], int(entry["num_graphs"]), int(entry["num_nodes"])
    names = {  # the array's name in messages ("graphs/nbr", "labels/score", as in schemas/store.md) -> its path
        **{f"graphs/{a}": unit_path(key, graph_array(a)) for a in GRAPH_ARRAYS},
        **{f"candidates/{c}": unit_path(key, candidate_array(c))
           for c in ("grasp", *CANDIDATE_COLUMNS, *sorted(entry.get("extra_columns") or {}))},
        **{f"labels/{c}": unit_path(key, label_array(entry["label_hash"], c)) for c in LABEL_COLUMNS},
    }
    arrays = {}
    for name, path in names.items():
        try:
            arrays[name] = store._rows(path, None, None)
        except (StoreError, GtgDataError, OSError) as exc:
            v.problems.append(Problem(unit=key, what=f"does not read: {exc}", array=name))
        except Exception as exc:  # noqa: BLE001 - a damaged file can fail inside zarr in many ways
            v.problems.append(Problem(unit=key, what=f"does not read: {type(exc).__name__}: {exc}", array=name))
    if v.problems:
        return
    rows = {name: len(a) for name, a in arrays.items()}
    for name, r in rows.items():
        want = m if name in ("graphs/node_xyz", "graphs/node_region", "graphs/nbr") else (
            n + 1 if name == "graphs/node_ptr" else n)
        if r != want:
            v.problems.append(Problem(unit=key, what=f"{r} rows, the manifest implies {want}", array=name))
    if v.problems:
        return
    graph = {a.split("/", 1)[1]: arrays[a] for a in arrays if a.startswith("graphs/")}
    cand = {f"c_{a.split('/', 1)[1]}": arrays[a] for a in arrays if a.startswith("candidates/")}
    labels = {a.split("/", 1)[1]: arrays[a] for a in arrays if a.startswith("labels/")}
    if hashes and content_hash({**graph, **cand}) != entry["candidate_hash"]:
        v.problems.append(Problem(unit=key, what="decoded graph and candidate arrays do not give the manifest's candidate_hash "
                                       f"{entry['candidate_hash']}", array="graphs+candidates"))
    if hashes and content_hash(labels) != entry["label_hash"]:
        v.problems.append(Problem(unit=key, what=f"decoded label arrays do not give the manifest's label_hash "
                                       f"{entry['label_hash']}", array="labels"))
    v.problems.extend(csr_problems(key, graph, int(store.meta.graph["k"] if k is None else k)))
    cls = labels["cls"].astype(np.int64)
    if n and (cls.min() < 0 or cls.max() >= len(CLASS_NAMES)):
        v.problems.append(Problem(unit=key, what=f"class codes outside 0..{len(CLASS_NAMES) - 1}", array="labels/cls"))
    else:
        counts = np.bincount(cls, minlength=len(CLASS_NAMES))
        got = {name: int(counts[code]) for code, name in CLASS_NAMES.items()}
        if got != entry["class_counts"]:
            v.problems.append(Problem(unit=key, what=f"class counts {got} differ from the manifest's {entry['class_counts']}",
                                      array="labels/cls"))


def csr_problems(key: str, g: dict[str, np.ndarray], k: int) -> list[Problem]:
    """The CSR invariants of one unit's graph arrays (vectorised)."""
    out = []
    ptr, n_in, region, nbr = g["node_ptr"].astype(np.int64), g["n_inside"].astype(np.int64), g["node_region"], g["nbr"]
    m = len(region)
    if len(ptr) == 0 or ptr[0] != 0 or ptr[-1] != m:
        return [Problem(unit=key, what=f"node_ptr must run from 0 to the node count {m}", array="graphs/node_ptr")]
    sizes = np.diff(ptr)
    if (sizes < 0).any():
        return [Problem(unit=key, what=f"node_ptr decreases at graph {int(np.argmax(sizes < 0))}", array="graphs/node_ptr")]
    if ((n_in < 0) | (n_in > sizes)).any():
        out.append(Problem(unit=key, what=f"n_inside outside 0..nodes at graph {int(np.argmax((n_in < 0) | (n_in > sizes)))}",
                           array="graphs/n_inside"))
        return out
    if nbr.ndim != 2 or nbr.shape[1] != k:
        out.append(Problem(unit=key, what=f"nbr has shape {nbr.shape}, expected (M, {k})", array="graphs/nbr"))
        return out
    local = np.arange(m) - np.repeat(ptr[:-1], sizes)
    if not np.array_equal(region, (local >= np.repeat(n_in, sizes)).astype(region.dtype)):
        bad = int(np.argmax(region != (local >= np.repeat(n_in, sizes))))
        out.append(Problem(unit=key, what=f"node_region disagrees with n_inside at node {bad}", array="graphs/node_region"))
    over = nbr.astype(np.int64) >= np.repeat(sizes, sizes)[:, None]  # each node's graph size
    if over.any():
        node = int(np.argmax(over.any(1)))
        out.append(Problem(unit=key, what=f"neighbour index out of its graph at node {node}", array="graphs/nbr"))
    return out


def store_problems(store, *, keys=None) -> list[Problem]:
    """The committed units' index parts (index/; only those of `keys` when given, a sampled verify) and
    stats.json against the commit records (manifest.parquet overlaid with the journal): stale or damaged
    derived files. Reads the catalogue's count columns, not the full records."""
    import io

    import pyarrow.parquet as pq

    from gtg_data.store.format.manifest import current_catalog

    out = []
    table, _, _ = current_catalog(store.fs, columns=["collision", "low_quality", "feasible"])
    table = table.filter(pc.equal(table.column("status"), "committed"))
    n_graphs = dict(zip(table.column("key").to_pylist(), table.column("num_graphs").to_pylist()))
    graphs = sum(n_graphs.values())
    wanted = n_graphs if keys is None else {k: n_graphs[k] for k in keys if k in n_graphs}
    for key, n in wanted.items():  # format 2: each committed unit has its index part with one row per graph
        if not int(n):
            continue
        part = index_part_path(key)
        try:
            rows = pq.ParquetFile(io.BytesIO(store.fs.read_bytes(part))).metadata.num_rows
        except FileNotFoundError:
            out.append(Problem(unit=None, file=part,
                               what=f"{part} is missing (a full finalize, `StoreWriter.finalize(full=True)`, writes it again)"))
            continue
        except Exception as exc:  # noqa: BLE001 - any unreadable Parquet file
            out.append(Problem(unit=None, what=f"{part} is unreadable: {type(exc).__name__}: {exc}", file=part))
            continue
        if rows != int(n):
            out.append(Problem(unit=None, what=f"{part} has {rows} rows, the unit holds {n} graphs "
                                         "(stale or damaged: `gtg-data run` finalizes it again)", file=part))
    if store.fs.exists(STATS_FILE):
        try:
            stats = store.stats()
            want = {name: int(pc.sum(table.column(name)).as_py() or 0) for name in CLASS_NAMES.values()}
            if stats["graphs"] != graphs or stats["units"]["committed"] != len(n_graphs):
                out.append(Problem(unit=None, what=f"{STATS_FILE} counts {stats['graphs']} graphs in {stats['units']['committed']}"
                                         f" units, the manifest {graphs} in {len(n_graphs)}", file=STATS_FILE))
            elif {k: int(v) for k, v in stats["class_counts"]["all"].items()} != want:
                out.append(Problem(unit=None, what=f"{STATS_FILE} class counts {stats['class_counts']['all']} differ from the "
                                         f"manifest's {want}", file=STATS_FILE))
        except Exception as exc:  # noqa: BLE001 - malformed JSON or fields
            out.append(Problem(unit=None, what=f"{STATS_FILE} is unreadable: {type(exc).__name__}: {exc}", file=STATS_FILE))
    return out


def _units_k(store, sample: int = 8) -> int | None:
    """Neighbours per node of the units' nbr arrays (their zarr.json shape; the most common over a few units)."""
    import json
    from collections import Counter

    seen = Counter()
    for u in [u for u in store.units if u.num_nodes][:sample]:
        try:
            doc = json.loads(store.fs.read_bytes(unit_path(u.key, graph_array("nbr")) + "/zarr.json"))
            seen[int(doc["shape"][1])] += 1
        except (FileNotFoundError, ValueError, KeyError, IndexError, TypeError):
            continue
    return seen.most_common(1)[0][0] if seen else None


def meta_problems(store) -> tuple[list[Problem], int]:
    """gtg_meta.json against its own checksum, the arrays (graph.k), the commit records (graph.max_nodes) and
    the catalogue (counts, class counts, as of the last finalize). Returns (problems, the k the units have)."""
    from gtg_data.store.format.layout import META_FILE
    from gtg_data.store.format.meta import checksum_problem

    out = []
    meta = store.meta
    try:
        problem = checksum_problem(store.fs.read_json(META_FILE))
    except (OSError, ValueError) as exc:
        problem = f"unreadable: {exc}"
    if problem:
        out.append(Problem(unit=None, what=f"{META_FILE}: {problem}", file=META_FILE))
    k = int(meta.graph["k"])
    units_k = _units_k(store)
    if units_k is not None and units_k != k:
        out.append(Problem(unit=None, what=f"{META_FILE}: graph.k is {k}, the units' nbr arrays have {units_k} neighbours per "
                                 "node (the metadata is wrong, not the units)", file=META_FILE))
        k = units_k
    table = _catalog(store)
    committed = table.filter(pc.equal(table.column("status"), "committed"))
    lengths = pc.list_value_length(committed.column("nodes_histogram")).to_numpy(zero_copy_only=False)
    lengths = lengths[lengths > 0]
    max_nodes = int(meta.graph["max_nodes"])
    biggest = int(pc.max(committed.column("nodes_max")).as_py() or 0) if len(committed) else 0
    if len(lengths) and (lengths != max_nodes + 1).any():
        out.append(Problem(unit=None, what=f"{META_FILE}: graph.max_nodes is {max_nodes}, the units' partial statistics were "
                                 f"made with {int(lengths[0]) - 1}", file=META_FILE))
    elif biggest > max_nodes:
        out.append(Problem(unit=None, what=f"{META_FILE}: graph.max_nodes is {max_nodes}, a unit holds a graph of {biggest} "
                                 "nodes", file=META_FILE))
    from gtg_data.store.format.changes import list_changes

    if meta.finalized is not None and not list_changes(store.fs):  # counts are as of the last finalize
        status = table.column("status").to_numpy(zero_copy_only=False)
        want = {"units_committed": len(committed), "units_failed": int((status == "failed").sum()),
                "graphs": int(pc.sum(committed.column("num_graphs")).as_py() or 0),
                "nodes": int(pc.sum(committed.column("num_nodes")).as_py() or 0)}
        if {k_: int(v) for k_, v in meta.counts.items()} != want:
            out.append(Problem(unit=None, what=f"{META_FILE}: counts {meta.counts} differ from the catalogue's {want}",
                               file=META_FILE))
        classes = {name: int(pc.sum(committed.column(name)).as_py() or 0) for name in CLASS_NAMES.values()}
        if {k_: int(v) for k_, v in meta.class_counts.items()} != classes:
            out.append(Problem(unit=None, what=f"{META_FILE}: class_counts {meta.class_counts} differ from the catalogue's "
                                     f"{classes}", file=META_FILE))
    return out, k


def _catalog(store):
    from gtg_data.store.format.manifest import current_catalog

    table, _, _ = current_catalog(store.fs, columns=["num_nodes", "collision", "low_quality", "feasible", "nodes_histogram",
                                             "nodes_max"])
    return table


def derived_file_problems(store) -> list[Problem]:
    """manifest.parquet, stats.json and every column segment against gtg_meta.json `files` (format 2.2; files
    written before carry no record and are only parsed), and every segment parses."""
    from gtg_data.store.format.columns import list_segment_partitions
    from gtg_data.store.format.integrity import bytes_problem
    from gtg_data.store.format.layout import COMPACT_MANIFEST, segment_path

    out = []
    files = dict(store.meta.files)
    on_disk = {segment_path(*p) for p in list_segment_partitions(store.fs)}
    names = sorted(set(files) | on_disk)
    for rel in names:
        try:
            data = store.fs.read_bytes(rel)
        except FileNotFoundError:
            if rel == COMPACT_MANIFEST or rel.startswith("columns/"):
                out.append(Problem(unit=None, what=f"{rel} is missing (gtg_meta.json records it)", file=rel))
            continue
        expected = files.get(rel)  # None: written before format 2.2 (a full finalize or `repair` records it)
        problem = None if expected is None else bytes_problem(data, expected)
        if problem:
            out.append(Problem(unit=None, what=f"{rel}: {problem.replace('recorded', 'gtg_meta.json records')}", file=rel))
        elif rel.startswith("columns/"):
            from gtg_data.store.format.partials import parquet_table

            try:
                parquet_table(data, rel)
            except StoreError as exc:
                out.append(Problem(unit=None, what=str(exc), file=rel))
    return out


def verify_store(url: str, *, units=None, workers: int = 0, scheduler: str | None = None,
                 show_progress: bool | None = None, deep: bool = False) -> VerifyReport:
    """Verify the committed units (all, or the keys in `units`) through gtg_data.fanout.run_units: `workers`
    threads in this process (Blosc, crc32c and sha256 release the GIL; 0 = CPU cores), or the tasks of the
    `scheduler` named (a dask address, or "inline"); the first exception stops the check."""
    from gtg_data.errors import SchemaError
    from gtg_data.fanout import THREADS, run_units
    from gtg_data.store.format.layout import UnitSpec

    url = str(url)
    _store.cache_clear()
    t0 = perf_counter()
    try:
        store = _store(url)
    except SchemaError as exc:  # e.g. a truncated manifest.parquet: no unit can be listed, the file is named
        found = [Problem(unit=None, what=f"{exc} (`gtg-data repair` rebuilds it from the commit records)",
                         file=str(exc).split(":", 1)[0])]
        return VerifyReport(url=url, verdicts=[], store_problems=found, seconds=perf_counter() - t0)
    meta_found, k = meta_problems(store)
    committed = [u.key for u in store.units]
    if units:
        wanted = [UnitSpec.parse(u).key for u in units]
        missing = [k for k in wanted if k not in set(committed)]
        if missing:
            raise StoreError(f"{url}: unit(s) {missing[:5]} are not committed in this store")
        keys = wanted
    else:
        keys = committed
    # the one unit runner: threads of this process unless a scheduler is named; a unit's damage is its
    # verdict, an exception (a bug, an unreadable store) stops the check (policy "raise")
    outcomes = run_units(functools.partial(verify_unit, url, deep=deep, k=k), keys, workers=workers,
                         scheduler=scheduler or THREADS, on_error="raise", progress=show_progress, desc="verify",
                         unit="unit")
    verdicts: dict[str, UnitVerdict] = {o.result.key: o.result for o in outcomes}
    found = meta_found + store_problems(store, keys=keys if units else None) + derived_file_problems(store)
    return VerifyReport(url=url, verdicts=[verdicts[key] for key in keys], store_problems=found,
                        seconds=perf_counter() - t0)


def mark_damaged(url: str, report: VerifyReport) -> list[str]:
    """Record every damaged unit of `report` as a failed manifest entry (the lock is held meanwhile), so the
    next `gtg-data run` rebuilds exactly those; readers stop seeing them at once. Returns their keys."""
    from gtg_data.store.engine.writer import StoreWriter

    damaged = report.damaged
    if not damaged:
        return []
    writer = StoreWriter(url)
    with writer:
        for v in damaged:
            writer.write_failure(v.key, DAMAGED_PREFIX + "; ".join(p.line() for p in v.problems[:3]),
                                 traceback=None, keep_data=True)
        writer.finalize(show_progress=False)  # fold the failed records into manifest.parquet and stats.json
    return [v.key for v in damaged]
