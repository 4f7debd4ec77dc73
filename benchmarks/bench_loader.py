"""Loader throughput: rebalanced dense training batches streamed from a zarr store of >= 500,000 graphs,
against a PyG DataLoader over the same graphs held in memory as Data objects (a subset, rate extrapolated).

Prints graphs/s of both (the first epoch with the default readers and with one), their ratio, and peak memory while streaming (tracemalloc of Python allocations
and the process's max RSS); then the first-epoch cost of the loader's checksum check (on against off, same
process, alternating runs) and the throughput of `gtg-data verify` over the store. Usage: python benchmarks/bench_loader.py [--graphs 500000] [--epochs 1]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

KEYS = ("graphs", "epoch_graphs", "first_epoch_graphs_s", "cached_epoch_graphs_s", "round_graphs_s",
        "pyg_graphs_s", "vs_pyg", "peak_alloc_mib", "store_mib", "kernel_load_s", "read_threads",
        "first_epoch_1_reader_graphs_s")

def bench_stream(store, cfg, epochs: int, trace: bool = False) -> tuple[list[float], int, float]:
    """graphs/s of each epoch (epoch 0 builds the round cache from the store, later epochs of the round read
    the cache), graphs per epoch, peak traced Python allocations (MiB; 0 unless `trace`). tracemalloc hooks
    every allocation and slows the round-cache build ~2x, so timed runs are untraced and the peak comes
    from a separate traced run."""
    from gtg_data.loader import GraphStream

    stream = GraphStream(store, config=cfg, seed=0)
    rates, n = [], 0
    if trace:
        tracemalloc.start()
    for e in range(epochs):
        stream.set_epoch(e)
        n, t0 = 0, time.perf_counter()
        for b in stream:
            n += len(b["ids"])
        rates.append(n / (time.perf_counter() - t0))
    peak = 0
    if trace:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return rates, n, peak / 2**20


def bench_checksums(path: Path, cfg, repeats: int) -> tuple[list[float], list[float]]:
    """First-epoch graphs/s (the round-cache build reads every needed store block) with the loader's checksum
    check on and off, alternating runs on freshly opened stores (page cache warm for both)."""
    import dataclasses

    from gtg_data.store import open_store

    on, off = [], []
    for _ in range(repeats):
        for flag, out in ((True, on), (False, off)):
            rates, _, _ = bench_stream(open_store(str(path)), dataclasses.replace(cfg, verify_checksums=flag), 1)
            out.append(rates[0])
    return on, off


def bench_crc(path: Path) -> float:
    """Seconds to read and crc32c every file the manifest lists (the loader's extra work, isolated)."""
    from gtg_data.store import open_store
    from gtg_data.store.format.integrity import crc32c_hex

    store = open_store(str(path))
    t0 = time.perf_counter()
    for key, entry in store.manifest().items():
        for rel in entry.get("files") or {}:
            crc32c_hex(store.fs.read_bytes(f"units/{key}/{rel}"))
    return time.perf_counter() - t0


def bench_verify(path: Path, workers: int, deep: bool = False) -> tuple[float, float]:
    """`gtg-data verify [--deep]` of the whole store: MB/s of store bytes checked, seconds."""
    from gtg_data.store.tools.verify import verify_store

    report = verify_store(str(path), workers=workers, show_progress=False, deep=deep)
    assert report.ok, [p.line() for v in report.damaged for p in v.problems][:3]
    return report.mb_per_s, report.seconds


def bench_pyg(store, n_graphs: int, batch_size: int) -> float:
    """PyG DataLoader (shuffle) over in-memory Data objects of the first n_graphs graphs; graphs/s of batching."""
    from torch_geometric.data import Data
    from torch_geometric.loader import DataLoader

    csr = store.read_rows(0, n_graphs)
    y = store.column("score")[:n_graphs]
    ptr = csr.node_ptr
    data = []
    for i in range(n_graphs):  # building the baseline's Data list (not timed)
        a, b = ptr[i], ptr[i + 1]
        n = b - a
        x = np.zeros((n, 5), np.float32)
        x[:, :3] = csr.node_xyz[a:b]
        x[:, 3] = csr.node_region[a:b] == 0
        x[:, 4] = csr.node_region[a:b] != 0
        nb = csr.nbr[a:b].astype(np.int64)
        ei = np.stack([nb.reshape(-1), np.repeat(np.arange(n), nb.shape[1])])
        data.append(Data(x=torch.from_numpy(x), edge_index=torch.from_numpy(ei), y=torch.tensor([y[i]])))
    loader = DataLoader(data, batch_size=batch_size, shuffle=True)
    t0 = time.perf_counter()
    seen = sum(b.num_graphs for b in loader)
    return seen / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--graphs", type=int, default=500_000, help="graphs in the benchmark store (default 500000)")
    ap.add_argument("--per-unit", type=int, default=5_000, help="graphs per unit (default 5000)")
    ap.add_argument("--pyg-graphs", type=int, default=20_000, help="Data objects of the PyG baseline (default 20000)")
    ap.add_argument("--epochs", type=int, default=3, help="epochs streamed (one redraw round; default 3)")
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--checksum-repeats", type=int, default=3,
                    help="alternating first-epoch runs with the checksum check on/off (default 3 each)")
    ap.add_argument("--verify-workers", type=int, default=2, help="threads of the verify measurement (default 2)")
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()
    torch.set_num_threads(1)
    import dataclasses

    from gtg_data.loader import LoaderConfig
    from gtg_data.store import open_store
    from gtg_data.testing.graphs import write_random_store

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        # ~5 % feasible, 25 % low quality, 70 % collision: a strongly imbalanced store
        store = write_random_store(Path(d) / "bench.zarr", units=-(-args.graphs // args.per_unit),
                                   per_unit=args.per_unit, feasible=0.05, low=0.25, finalize=True)
        print(f"store: {store.num_graphs} graphs, {store.size_bytes() / 2**20:.0f} MiB on disk, "
              f"chunk_graphs {store.chunk_graphs}, written in {time.perf_counter() - t0:.1f} s")
        cfg = LoaderConfig(batch_size=args.batch_size)
        t0 = time.perf_counter()
        from gtg_data.loader.stream import _load_kernels

        _load_kernels(5)  # what the first GraphStream of a process pays at construction (numba's cache)
        kernel_load = time.perf_counter() - t0
        print(f"batch kernels loaded in {kernel_load:.2f} s (once a process, at the first stream's construction)")
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        from gtg_data.loader.cache import auto_read_threads

        threads = cfg.read_threads or auto_read_threads(store)
        rates, n, _ = bench_stream(store, cfg, args.epochs)
        rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        _, _, peak = bench_stream(store, cfg, min(2, args.epochs), trace=True)  # memory only (tracing is slow)
        rate = float(np.mean(rates[1:])) if len(rates) > 1 else rates[0]
        print(f"GraphStream (zarr, rebalanced set of {n} graphs per epoch, dense batches of {args.batch_size}):")
        print(f"  epoch 0 (reads the store, builds the round cache, {threads} readers): {rates[0]:,.0f} graphs/s")
        one, _, _ = bench_stream(open_store(str(Path(d) / "bench.zarr")), dataclasses.replace(cfg, read_threads=1), 1)
        print(f"  epoch 0 with 1 reader (same process, freshly opened store): {one[0]:,.0f} graphs/s")
        if len(rates) > 1:
            print(f"  epochs 1..{len(rates) - 1} of the round (cache):      {rate:,.0f} graphs/s")
        print(f"  mean over the {len(rates)}-epoch run: {len(rates) / sum(1 / r for r in rates):,.0f} graphs/s; "
              f"a full {cfg.resample_every}-epoch round: "
              f"{cfg.resample_every / (1 / rates[0] + (cfg.resample_every - 1) / rate):,.0f} graphs/s")
        print(f"  peak Python allocations while streaming: {peak:.0f} MiB; max RSS {rss0:.0f} -> {rss1:.0f} MiB")
        if args.checksum_repeats:
            on, off = bench_checksums(Path(d) / "bench.zarr", cfg, args.checksum_repeats)
            print(f"first epoch with the loader's checksum check: {np.median(on):,.0f} graphs/s, without: "
                  f"{np.median(off):,.0f} graphs/s (medians of {len(on)}); overhead "
                  f"{100 * (1 - np.median(on) / np.median(off)):.1f} % (target <= 10 %)")
            crc_s = bench_crc(Path(d) / "bench.zarr")
            epoch_s = n / np.median(off)
            print(f"  isolated: reading + crc32c of every store file takes {crc_s:.2f} s = "
                  f"{100 * crc_s / epoch_s:.1f} % of a {epoch_s:.1f} s first epoch (an upper bound: the loader "
                  "checks the bytes it reads anyway)")
        for deep in (False, True):
            mbs, secs = bench_verify(Path(d) / "bench.zarr", args.verify_workers, deep)
            print(f"gtg-data verify{' --deep' if deep else ''} of the whole store ({args.verify_workers} threads): "
                  f"{mbs:.1f} MB/s of store files, {secs:.1f} s")
        pyg = bench_pyg(store, min(args.pyg_graphs, store.num_graphs), args.batch_size)
        print(f"PyG DataLoader over {min(args.pyg_graphs, store.num_graphs)} in-memory Data objects: {pyg:,.0f} graphs/s "
              "(rate extrapolates to any size; the Data list itself needs all graphs in memory)")
        print(f"ratio GraphStream / PyG DataLoader: {rate / pyg:.2f}x (target: >= 100,000 graphs/s streamed)")
        write_json(args.json, "loader", {
            "graphs": store.num_graphs, "epoch_graphs": n, "first_epoch_graphs_s": rates[0],
            "cached_epoch_graphs_s": rate if len(rates) > 1 else None,
            "round_graphs_s": cfg.resample_every / (1 / rates[0] + (cfg.resample_every - 1) / rate),
            "pyg_graphs_s": pyg, "vs_pyg": rate / pyg, "peak_alloc_mib": peak,
            "store_mib": store.size_bytes() / 2**20, "kernel_load_s": kernel_load, "read_threads": threads,
            "first_epoch_1_reader_graphs_s": one[0]}, KEYS)


if __name__ == "__main__":
    main()
