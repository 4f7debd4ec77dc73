"""Store bookkeeping at scale: finalize, open, info, sampler start-up and first batch on a store of many units.

Writes --units units of cheap synthetic graphs (no GPG: random CSR graphs of a few nodes) straight through
`StoreWriter.write_unit`, then measures wall time, peak RSS (VmHWM, reset before each step) and, on the
fsspec memory file system (stand-in for an object store), the requests by kind (GET, PUT, LIST, HEAD,
DELETE) of:

  finalize from scratch (every unit in the journal), finalize after touching --touch units (half rewritten,
  half relabelled), finalize with nothing touched, opening the store, `gtg-data info`, `gtg-data verify`
  on a sample (when the verb exists), sampler start-up (RebalancedSampler.from_store + GraphStream init:
  reads cls and score), the first batch.

Baselines in the same process, on the same store (what format 1.0 did): the full rebuild of the index
from every unit's columns (`baseline_finalize`), opening by listing and reading every manifest/<key>.json
(`baseline_open`), and reading cls/score unit by unit from the arrays (`baseline_columns`).

    python benchmarks/bench_scale.py [--units 10000] [--memory-units 1000] [--graphs-per-unit 40]
                                     [--touch 10] [--fs local,memory] [--out DIR] [--json results.json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path

import fsspec
import numpy as np
from fsspec.implementations.memory import MemoryFileSystem

from gtg_data.graphs import CSRGraphs
from gtg_data.grasp import GraspArray
from gtg_data.store import Store, StoreLayout, StoreWriter
from gtg_data.store.format.layout import UnitSpec
from gtg_data.store.format.manifest import read_manifest
from gtg_data.testing.graphs import as_unit

# ------------------------------------------------------------------ request counting memory file system
REQUESTS: Counter = Counter()


class CountingMemoryFS(MemoryFileSystem):
    """fsspec's memory file system that counts requests as an object store would bill them.

    GET: a read (cat_file, open for reading); PUT: a write; LIST: ls/find; HEAD: info/exists/isfile;
    DELETE: one per object removed. `info` of a file is answered without scanning every key (the stock
    memory fs checks for a directory first, in O(objects), which no object store does).
    """

    protocol = "countmem"

    def cat_file(self, path, start=None, end=None, **kwargs):
        REQUESTS["GET"] += 1
        return super().cat_file(path, start, end, **kwargs)

    def _open(self, path, mode="rb", **kwargs):
        REQUESTS["GET" if "r" in mode else "PUT"] += 1
        return super()._open(path, mode, **kwargs)

    def ls(self, path, detail=True, **kwargs):
        REQUESTS["LIST"] += 1
        return super().ls(path, detail, **kwargs)

    def find(self, path, *args, **kwargs):
        REQUESTS["LIST"] += 1
        return super().find(path, *args, **kwargs)

    def info(self, path, **kwargs):
        REQUESTS["HEAD"] += 1
        p = self._strip_protocol(path)
        if p in self.store:
            f = self.store[p]
            return {"name": p, "size": f.size, "type": "file", "created": getattr(f, "created", None)}
        return super().info(path, **kwargs)

    def isfile(self, path):
        REQUESTS["HEAD"] += 1
        return super().isfile(path)

    def rm_file(self, path):
        REQUESTS["DELETE"] += 1
        return super().rm_file(path)


fsspec.register_implementation("countmem", CountingMemoryFS, clobber=True)


# ------------------------------------------------------------------ measuring
def _reset_peak() -> None:
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS (Linux)


def _status_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def measure(results: dict, name: str, fn):
    """Run fn(); record wall seconds, peak RSS (MiB) and requests (memory fs) under results[name]."""
    REQUESTS.clear()
    _reset_peak()
    rss0 = _status_kib("VmRSS")
    t = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t
    results[name] = {"s": round(wall, 4), "peak_rss_mib": round(_status_kib("VmHWM") / 1024, 1),
                     "rss_before_mib": round(rss0 / 1024, 1)}
    if REQUESTS:
        results[name]["requests"] = dict(REQUESTS)
    return out


# ------------------------------------------------------------------ synthetic units
def cheap_unit(rng, n: int):
    """n random graphs of 2..12 nodes (cheap to write), labels and provenance."""
    sizes = rng.integers(2, 13, n)
    n_in = np.minimum(sizes, rng.integers(1, 7, n))
    ptr = np.concatenate([[0], np.cumsum(sizes)])
    m = int(ptr[-1])
    local = np.arange(m) - np.repeat(ptr[:-1], sizes)
    graphs = CSRGraphs(node_xyz=rng.normal(scale=0.03, size=(m, 3)).astype(np.float32),
                       node_region=(local >= np.repeat(n_in, sizes)).astype(np.uint8),
                       nbr=(local[:, None] + rng.integers(1, 6, (m, 5))) % np.repeat(sizes, sizes)[:, None], node_ptr=ptr, n_inside=n_in)
    score = rng.choice([-1.0, -0.5, 0.3, 0.8], n, p=[0.5, 0.2, 0.15, 0.15]).astype(np.float32)
    labels = {"score": score, "cls": np.where(score < -0.75, 0, np.where(score < -0.25, 1, 2)),
              "mu_min": rng.uniform(0.1, 1, n), "object_id": rng.integers(0, 88, n), "collision": score == -1,
              "empty": np.zeros(n, bool), "part": np.full(n, -1)}
    return GraspArray(rng.normal(size=(n, 17)).astype(np.float32)), {"source": rng.integers(0, 2, n)}, labels, graphs


def unit_specs(n_units: int) -> list[UnitSpec]:
    """n units laid out like GraspNet: scenes x 2 cameras x 256 frames (frames first), canonical order."""
    out = []
    for i in range(n_units):
        scene, rest = divmod(i, 512)
        camera, frame = divmod(rest, 256)
        out.append(UnitSpec(scene, ("kinect", "realsense")[camera], frame))
    return out


# ------------------------------------------------------------------ baselines (format 1.0 bookkeeping)
def baseline_finalize(store: Store) -> int:
    """Format 1.0's finalize: nine columns + node_ptr of every unit read and concatenated into one table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = []
    for u in store.units:
        c = store.read_columns(u.key, ["scene", "frame", "camera", "object_id", "cls", "score", "mu_min", "source",
                                       "n_inside"])
        ptr = store.node_ptr(u.key)
        parts.append(pa.table({**c, "node_start": ptr[:-1], "num_nodes": np.diff(ptr).astype(np.int16)}))
    buf = pa.BufferOutputStream()
    pq.write_table(pa.concat_tables(parts), buf, compression="zstd")
    return buf.getvalue().size


def baseline_open(url: str) -> int:
    from gtg_data.store.format.fs import StoreFS

    return len(read_manifest(StoreFS(url)))


def baseline_columns(store: Store) -> int:
    cls = np.concatenate([store.read_columns(u.key, ["cls"])["cls"] for u in store.units])
    score = np.concatenate([store.read_columns(u.key, ["score"])["score"] for u in store.units])
    return len(cls) + len(score)


def _write_slice(url: str, specs: list[UnitSpec], graphs_per_unit: int, seed: int) -> int:
    """One writer process: its own StoreWriter on the same store (as a dask task has), its own seeded rng."""
    rng = np.random.default_rng(seed)
    w = StoreWriter(url)
    for spec in specs:
        w.write_unit(spec, **as_unit(cheap_unit(rng, graphs_per_unit)))
    return len(specs)


def write_parallel(url: str, specs: list[UnitSpec], graphs_per_unit: int, seed: int, workers: int) -> None:
    """Write the units with `workers` processes, slices of 100 units each (seeded per slice)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    slices = [specs[i:i + 100] for i in range(0, len(specs), 100)]
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        done = 0
        for n in pool.map(_write_slice, [url] * len(slices), slices, [graphs_per_unit] * len(slices),
                          [seed * 1_000_003 + i for i in range(len(slices))]):
            done += n
            print(f"  written {done}/{len(specs)} units", file=sys.stderr, flush=True)


# ------------------------------------------------------------------ the catalogue pass alone, up to the full dataset
def bench_catalog(sizes: list[int], graphs_per_unit: int, seed: int, out_dir: str | None, touch: int) -> dict:
    """Finalize's streamed pass over manifest.parquet (merge + row_start + stats.json, `finalize.py`) on
    catalogues of N units, up to the 97,280 of GraspNet-1Billion without writing that many units: one real
    commit record (a unit written by StoreWriter) is cloned under N keys laid out like GraspNet. Measures the
    pass after `touch` touched units: wall seconds and peak RSS over the process (VmHWM reset before it)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from gtg_data.store.engine.index import StatsSum, stats_from_catalog
    from gtg_data.store.format.fs import StoreFS
    from gtg_data.store.format.manifest import (
        CatalogWriter,
        entries_table,
        iter_catalog,
        merge,
        merge_sorted,
        read_catalog,
        read_entry,
    )

    base = tempfile.mkdtemp(prefix="gtg_bench_catalog_", dir=out_dir)
    try:
        w = StoreWriter(str(Path(base) / "one.zarr"), layout=StoreLayout(graph_chunk=64, graph_shard=64 * 64),
                        graph_max_nodes=140)
        spec0 = unit_specs(1)[0]
        w.write_unit(spec0, **as_unit(cheap_unit(np.random.default_rng(seed), graphs_per_unit)))
        record = read_entry(w.fs, spec0.key)

        def rows(specs):
            return entries_table({**record, "key": s.key, "scene": s.scene, "camera": s.camera, "frame": s.frame}
                                 for s in specs)

        out = {}
        for n in sizes:
            fs = StoreFS(str(Path(base) / f"catalog{n}"))
            specs = unit_specs(n)
            with CatalogWriter(fs) as cat:
                for i in range(0, n, 1000):
                    cat.write(rows(specs[i:i + 1000]))
            picks = [specs[i] for i in np.linspace(0, n - 1, touch).astype(int)]

            def one_pass(fs=fs, picks=picks):
                total = StatsSum(140)
                with CatalogWriter(fs) as cat:
                    for chunk in merge_sorted(iter_catalog(fs, drop=[s.key for s in picks]), iter([rows(picks)])):
                        total.add(cat.write(chunk))
                return total.result()

            def whole_table(fs=fs, picks=picks):  # the baseline: the table handled whole (finalize before streaming)
                table = merge(read_catalog(fs), rows(picks), [s.key for s in picks])
                buf = pa.BufferOutputStream()
                pq.write_table(table, buf, compression="zstd")
                fs.write_bytes("manifest.parquet", buf.getvalue().to_pybytes())
                return stats_from_catalog(table, 140)

            res: dict = {}
            stats = measure(res, "pass", one_pass)
            assert stats["units"]["committed"] == n and measure(res, "whole", whole_table) == stats
            extra = {k: round(res[k]["peak_rss_mib"] - res[k]["rss_before_mib"], 1) for k in ("pass", "whole")}
            out[str(n)] = {**res["pass"], "extra_mib": extra["pass"], "baseline_whole_table_s": res["whole"]["s"],
                           "baseline_whole_table_extra_mib": extra["whole"],
                           "manifest_parquet_bytes": os.path.getsize(fs.path("manifest.parquet"))}
            print(f"  catalogue pass over {n} units: {out[str(n)]['s']:.2f} s, +{extra['pass']} MiB "
                  f"(whole-table baseline {res['whole']['s']:.2f} s, +{extra['whole']} MiB)", file=sys.stderr, flush=True)
        return out
    finally:
        shutil.rmtree(base, ignore_errors=True)


# ------------------------------------------------------------------ one file system
def run_one(url: str, n_units: int, graphs_per_unit: int, touch: int, seed: int, do_baselines: bool,
            write_workers: int = 1) -> dict:
    from gtg_data.cli.main import main as cli
    from gtg_data.loader import GraphStream, LoaderConfig, RebalancedSampler

    res: dict = {"url_kind": url.split("://")[0] if "://" in url else "local", "units": n_units,
                 "graphs_per_unit": graphs_per_unit}
    rng = np.random.default_rng(seed)
    specs = unit_specs(n_units)
    w = StoreWriter(url, layout=StoreLayout(graph_chunk=64, graph_shard=64 * 64), graph_max_nodes=140)
    REQUESTS.clear()
    t = time.perf_counter()
    if write_workers > 1 and "://" not in url:  # the setup only: several processes write disjoint units
        write_parallel(url, specs, graphs_per_unit, seed, write_workers)
    else:
        for spec in specs:
            w.write_unit(spec, **as_unit(cheap_unit(rng, graphs_per_unit)))
    res["write"] = {"s": round(time.perf_counter() - t, 2), "units_per_s": round(n_units / (time.perf_counter() - t), 1),
                    "workers": write_workers if "://" not in url else 1}
    if REQUESTS:
        res["write"]["requests_per_unit"] = {k: round(v / n_units, 1) for k, v in REQUESTS.items()}

    measure(res, "finalize_scratch", lambda: w.finalize(show_progress=False))
    res["finalize_scratch"]["detail"] = dict(w.last_finalize)
    n_graphs = n_units * graphs_per_unit
    res["bookkeeping_bytes"] = {name: w.fs.size_bytes(rel) for name, rel in (
        ("manifest_records", "manifest"), ("manifest.parquet", "manifest.parquet"), ("index_parts", "index"),
        ("column_segments", "columns"), ("stats.json", "stats.json"))}
    # the unit arrays by their commit records' stored_bytes (measured at each commit): walking ~30 files per unit
    # would take longer than every measured step together
    res["bookkeeping_bytes"]["unit_arrays"] = Store(url).stored_bytes
    res["bookkeeping_bytes_per_unit"] = {k: round(v / n_units, 1) for k, v in res["bookkeeping_bytes"].items()}
    res["bookkeeping_bytes_per_graph"] = {k: round(v / n_graphs, 2) for k, v in res["bookkeeping_bytes"].items()}
    # touch: half rewritten, half relabelled, spread over the store
    picks = [specs[i] for i in np.linspace(0, n_units - 1, touch).astype(int)]

    def do_touch():
        for i, spec in enumerate(picks):
            if i % 2 == 0:
                w.write_unit(spec, **as_unit(cheap_unit(rng, graphs_per_unit)))
            else:
                labels = cheap_unit(rng, graphs_per_unit)[2]
                w.write_labels(spec, labels)

    measure(res, f"touch_{touch}_units", do_touch)
    measure(res, f"finalize_after_{touch}", lambda: w.finalize(show_progress=False))
    res[f"finalize_after_{touch}"]["detail"] = dict(w.last_finalize)
    measure(res, "finalize_nothing_changed", lambda: w.finalize(show_progress=False))
    store = measure(res, "open", lambda: Store(url))
    res["graphs"] = store.num_graphs

    def info():
        with contextlib.redirect_stdout(io.StringIO()):
            return cli(["info", url])

    measure(res, "info", info)
    try:
        import gtg_data.cli.verify  # noqa: F401  (issue 12's verb, when present)

        def verify():
            keys = ",".join(u.key for u in store.units[:: max(1, len(store.units) // 20)])
            with contextlib.redirect_stdout(io.StringIO()):
                return cli(["verify", url, "--units", keys])

        measure(res, "verify_sample_20_units", verify)
    except ImportError:
        res["verify_sample_20_units"] = "gtg-data verify not available in this checkout"
    cfg = LoaderConfig(round_cache=False, num_collision=2000, num_low_quality=2000)
    sampler = measure(res, "sampler_startup", lambda: RebalancedSampler.from_store(store, config=cfg, seed=0))
    stream = measure(res, "loader_startup", lambda: GraphStream(store, sampler=sampler, config=cfg))
    stream.set_epoch(0)
    measure(res, "first_batch", lambda: next(iter(stream)))
    if do_baselines:
        measure(res, "baseline_open", lambda: baseline_open(url))
        measure(res, "baseline_columns", lambda: baseline_columns(Store(url)))
        measure(res, "baseline_finalize", lambda: baseline_finalize(Store(url)))
    return res


def main() -> None:
    from benchjson import add_json_arg, write_json

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--units", type=int, default=10_000, help="units of the local-disk store")
    ap.add_argument("--memory-units", type=int, default=1_000,
                    help="units of the memory-fs store (fsspec's memory fs lists in O(objects), so keep it smaller)")
    ap.add_argument("--graphs-per-unit", type=int, default=40)
    ap.add_argument("--touch", type=int, default=10, help="units rewritten/relabelled before the incremental finalize")
    ap.add_argument("--fs", default="local,memory", help="comma separated: local, memory (empty: only the catalogue pass)")
    ap.add_argument("--no-baselines", action="store_true", help="skip the format-1.0 baselines")
    ap.add_argument("--out", default=None, help="folder (created) that holds the local store's temporary folder (default: the system's)")
    ap.add_argument("--keep", action="store_true", help="keep the local store after the run (its path is printed)")
    add_json_arg(ap)
    ap.add_argument("--detail-json", type=Path, default=None, help="also write every nested figure here as JSON")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--catalog-units", default="1000,10000,97280",
                    help="comma separated unit counts of the catalogue-only pass (finalize's merge of manifest.parquet "
                         "and stats.json on cloned records; 97280 = GraspNet-1Billion); empty to skip")
    ap.add_argument("--write-workers", type=int, default=os.cpu_count() or 1,
                    help="processes writing the local store (setup only; the measured steps run in this process)")
    args = ap.parse_args()
    results = {"argv": sys.argv[1:]}
    for kind in filter(None, args.fs.split(",")):
        if kind == "local":
            if args.out:
                os.makedirs(args.out, exist_ok=True)
            tmp = tempfile.mkdtemp(prefix="gtg_bench_scale_", dir=args.out)
            try:
                results["local"] = run_one(str(Path(tmp) / "store.zarr"), args.units, args.graphs_per_unit,
                                           args.touch, args.seed, not args.no_baselines, args.write_workers)
            finally:
                if args.keep:
                    print(f"kept the local store: {Path(tmp) / 'store.zarr'}", file=sys.stderr)
                else:
                    shutil.rmtree(tmp, ignore_errors=True)
        elif kind == "memory":
            url = f"countmem://gtg-bench-{uuid.uuid4().hex[:8]}/store.zarr"
            results["memory"] = run_one(url, args.memory_units, args.graphs_per_unit, args.touch, args.seed,
                                        not args.no_baselines)
        else:
            raise SystemExit(f"--fs: unknown file system {kind!r} (local, memory)")
        print(json.dumps({kind: results[kind]}, indent=1), flush=True)
    if args.catalog_units:
        sizes = [int(v) for v in args.catalog_units.split(",") if v]
        results["catalog"] = bench_catalog(sizes, args.graphs_per_unit, args.seed, args.out, args.touch)
        print(json.dumps({"catalog": results["catalog"]}, indent=1), flush=True)
    if args.detail_json:
        args.detail_json.write_text(json.dumps(results, indent=1))
    write_json(args.json, "scale", flat_figures(results, args.touch), JSON_KEYS)


STEPS = ("finalize_scratch", "finalize_after_touch", "finalize_nothing_changed", "open", "info",
         "verify_sample_20_units", "sampler_startup", "loader_startup", "first_batch", "baseline_finalize")
JSON_KEYS = tuple(f"{fs}_{k}" for fs in ("local", "memory") for k in (
    "units", "graphs", *(f"{step}_s" for step in STEPS), "peak_rss_mib",
    "finalize_after_touch_requests", "open_requests", "sampler_startup_requests")) + tuple(
    f"catalog_{n}_{k}" for n in (1000, 10000, 97280)
    for k in ("pass_s", "extra_mib", "baseline_whole_table_s", "baseline_whole_table_extra_mib"))


def flat_figures(results: dict, touch: int) -> dict:
    """The fixed-key figures of docs/benchmarks.md from the nested results (steps not run stay null)."""
    out = {}
    for fs in ("local", "memory"):
        r = results.get(fs)
        if not r:
            continue
        r = {("finalize_after_touch" if k == f"finalize_after_{touch}" else k): v for k, v in r.items()}
        out[f"{fs}_units"], out[f"{fs}_graphs"] = r.get("units"), r.get("graphs")
        for step in STEPS:
            if isinstance(r.get(step), dict):
                out[f"{fs}_{step}_s"] = r[step]["s"]
        out[f"{fs}_peak_rss_mib"] = max((v["peak_rss_mib"] for v in r.values()
                                         if isinstance(v, dict) and "peak_rss_mib" in v), default=None)
        for step in ("finalize_after_touch", "open", "sampler_startup"):
            req = r.get(step, {}).get("requests") if isinstance(r.get(step), dict) else None
            if req:
                out[f"{fs}_{step}_requests"] = sum(req.values())
    for n, r in results.get("catalog", {}).items():
        if f"catalog_{n}_pass_s" in JSON_KEYS:
            out[f"catalog_{n}_pass_s"], out[f"catalog_{n}_extra_mib"] = r["s"], r["extra_mib"]
            out[f"catalog_{n}_baseline_whole_table_s"] = r["baseline_whole_table_s"]
            out[f"catalog_{n}_baseline_whole_table_extra_mib"] = r["baseline_whole_table_extra_mib"]
    return out


if __name__ == "__main__":
    main()
