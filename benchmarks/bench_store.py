"""Store write and read rates: write MB/s; random-batch reads as whole chunks in shuffled order vs per-graph slices; the unit write's array encoding against zarr's own write.

Writes --units units of --graphs-per-unit random graphs (~100k graphs by default, 40..140 nodes) into a
fresh local store, then reads (a) every storage chunk (Store.chunk_graphs rows) of every unit in a
shuffled order and (b) --slices random single graphs with one read_graphs call each (the naive random
access a loader must avoid). Prints figures and the ratio. The arrays of one unit are also encoded by the
writer's encoder (store/format/arrays.encode_arrays) and by zarr's own write into memory (the baseline, the
same files byte for byte), in the same process.

    python benchmarks/bench_store.py [--out /tmp/gtg_bench_store] [--units 50] [--graphs-per-unit 2000]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from gtg_data.cameras import CAMERAS
from gtg_data.store import Store, StoreWriter
from gtg_data.testing.graphs import as_unit, random_unit


def nbytes(grasps, labels, graphs) -> int:
    return (grasps.array.nbytes + sum(np.asarray(v).nbytes for v in labels.values()) + graphs.node_xyz.nbytes
            + graphs.node_region.nbytes + graphs.nbr.nbytes + graphs.node_ptr.nbytes + graphs.n_inside.nbytes)


def encode_vs_zarr(data, layout, repeats: int = 3) -> tuple[float, float]:
    """Best-of seconds to encode one unit's arrays with encode_arrays and with zarr's write into memory (checked equal)."""
    import zarr.storage

    from gtg_data.store.format.arrays import encode_arrays, write_arrays

    grasps, _, labels, g = data
    specs = [(f"u/graphs/{k}", getattr(g, k), layout.node_chunk, layout.node_shard) for k in ("node_xyz", "node_region", "nbr")]
    specs += [(f"u/graphs/{k}", getattr(g, k), layout.graph_chunk, layout.graph_shard) for k in ("node_ptr", "n_inside")]
    specs += [("u/candidates/grasp", grasps.array, layout.graph_chunk, layout.graph_shard)]
    specs += [(f"u/labels/{k}", np.asarray(v), layout.graph_chunk, layout.graph_shard) for k, v in labels.items()]
    t_enc, t_zarr = np.inf, np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        got = encode_arrays(specs, layout)
        t_enc = min(t_enc, time.perf_counter() - t0)
        ms = zarr.storage.MemoryStore()
        t0 = time.perf_counter()
        write_arrays(ms, specs, layout)
        t_zarr = min(t_zarr, time.perf_counter() - t0)
    ref = {k: v.to_bytes() for k, v in ms._store_dict.items() if k in got}
    if ref != got:
        raise SystemExit("encode_arrays and zarr's write differ")
    return t_enc, t_zarr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None, help="store folder (default: a temporary folder, removed afterwards)")
    ap.add_argument("--units", type=int, default=50)
    ap.add_argument("--graphs-per-unit", type=int, default=2000)
    ap.add_argument("--slices", type=int, default=1000, help="random single-graph reads for the baseline")
    ap.add_argument("--seed", type=int, default=0)
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()
    tmp = None
    if args.out is None:
        tmp = tempfile.mkdtemp(prefix="gtg_bench_store_")
        url = str(Path(tmp) / "store")
    else:
        url = args.out
        shutil.rmtree(url, ignore_errors=True)
    rng = np.random.default_rng(args.seed)
    try:
        w = StoreWriter(url)
        raw, t_write = 0, 0.0
        for i in range(args.units):
            data = random_unit(rng, args.graphs_per_unit, min_nodes=40)
            raw += nbytes(data[0], data[2], data[3])
            t0 = time.perf_counter()
            w.write_unit((i // 2, CAMERAS[i % 2], 0), **as_unit(data))
            t_write += time.perf_counter() - t0
        t_encode, t_zarr = encode_vs_zarr(random_unit(rng, args.graphs_per_unit, min_nodes=40), w.layout)
        print(f"unit write {t_write / args.units:.3f} s a unit; its arrays encoded {t_encode:.3f} s, zarr's own write "
              f"{t_zarr:.3f} s (same files; {t_zarr / t_encode:.1f}x)")
        t0 = time.perf_counter()
        w.finalize(show_progress=False)
        t_final = time.perf_counter() - t0
        s = Store(url)
        disk = s.size_bytes()
        print(f"store: {s.num_graphs:,} graphs in {len(s.units)} units, {s.meta.counts['nodes']:,} nodes; "
              f"raw {raw / 2**20:.1f} MiB, on disk {disk / 2**20:.1f} MiB (ratio {raw / disk:.2f})")
        print(f"write: {raw / 2**20 / t_write:8.1f} MB/s raw ({t_write:.2f} s, {args.units / t_write:.1f} units/s); "
              f"finalize {t_final:.2f} s")
        cg = s.chunk_graphs
        blocks = [(u.key, a, min(a + cg, u.num_graphs)) for u in s.units for a in range(0, u.num_graphs, cg)]
        order = rng.permutation(len(blocks))
        s = Store(url)  # cold caches
        t0 = time.perf_counter()
        n_read = 0
        for j in order:  # one read per storage chunk (block shuffle)
            key, a, b = blocks[j]
            n_read += s.read_graphs(key, a, b).num_graphs
            s.read_columns(key, ["score", "cls"], start=a, stop=b)
        t_chunks = time.perf_counter() - t0
        s = Store(url)
        gids = rng.integers(0, s.num_graphs, args.slices)
        t0 = time.perf_counter()
        for gid in gids:  # naive: one slice per graph
            u, row = s.locate(int(gid))
            s.read_graphs(u.key, row, row + 1)
            s.read_columns(u.key, ["score", "cls"], start=row, stop=row + 1)
        t_slices = time.perf_counter() - t0
        r_chunks, r_slices = n_read / t_chunks, args.slices / t_slices
        print(f"read, whole chunks of {cg} graphs in shuffled order: {r_chunks:10.0f} graphs/s ({len(blocks)} chunks)")
        print(f"read, one slice per random graph:                {r_slices:10.0f} graphs/s")
        print(f"chunk reads / per-graph reads: {r_chunks / r_slices:.0f}x")
        write_json(args.json, "store", {
            "graphs": s.num_graphs, "raw_mib": raw / 2**20, "disk_mib": disk / 2**20, "compression": raw / disk,
            "write_mb_s": raw / 2**20 / t_write, "finalize_s": t_final, "chunk_read_graphs_s": r_chunks,
            "slice_read_graphs_s": r_slices, "chunk_vs_slice": r_chunks / r_slices,
            "write_unit_s": t_write / args.units, "encode_unit_s": t_encode, "zarr_encode_unit_s": t_zarr,
            "encode_vs_zarr": t_zarr / t_encode},
            ("graphs", "raw_mib", "disk_mib", "compression", "write_mb_s", "finalize_s", "chunk_read_graphs_s",
             "slice_read_graphs_s", "chunk_vs_slice", "write_unit_s", "encode_unit_s", "zarr_encode_unit_s",
             "encode_vs_zarr"))
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
