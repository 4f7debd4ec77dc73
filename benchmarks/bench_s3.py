"""The store on a real S3 API (moto's server on 127.0.0.1, gtg_data.testing.s3): requests counted by the server.

Writes --units units of random graphs (--per-unit each) through `StoreWriter.write_unit` to an S3 store and
counts the server's requests by operation for: a unit write, the finalize from scratch, a finalize after
--touch units were rewritten, opening the store, the sampler's start-up; then the loader's first epoch
(GraphStream, round-cache build reading the store) from S3 against the same store on local disk, in the same
process (the baseline). Request counts do not depend on the machine; seconds do (moto is a Python server on
the same cores, so S3 times here are an upper bound of latency, not AWS's).

    python benchmarks/bench_s3.py [--units 12] [--per-unit 400] [--touch 10] [--json out/bench/s3.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gtg_data.testing.graphs import as_unit

sys.path.insert(0, str(Path(__file__).resolve().parent))

KEYS = ("units", "graphs", "requests_per_unit_write", "put_per_unit_write", "get_per_unit_write",
        "list_head_delete_per_unit_write", "requests_finalize_scratch", "requests_finalize_after_touch",
        "requests_open", "requests_sampler_startup", "s3_write_unit_s", "s3_finalize_after_touch_s",
        "s3_open_s", "s3_sampler_startup_s", "s3_first_epoch_graphs_s", "local_first_epoch_graphs_s",
        "s3_vs_local_first_epoch", "epoch_graphs")


def unit_data(rng, seed: int, n: int):
    """Random graphs (10..140 nodes, k 5) with identity grasps and drawn labels, as write_random_store makes."""
    from gtg_data.graphs import CSRGraphs
    from gtg_data.testing.graphs import labels_of_scores, random_csr, random_scores

    c = random_csr(n, seed, min_nodes=10, max_nodes=140)
    n_in = np.bincount(np.repeat(np.arange(n), np.diff(c.node_ptr)), weights=c.node_region == 0, minlength=n)
    eye = np.zeros((n, 17), np.float32)
    eye[:, 4], eye[:, 8], eye[:, 12] = 1, 1, 1
    return eye, None, labels_of_scores(random_scores(rng, n, feasible=0.05, low=0.25)), CSRGraphs(
        node_xyz=c.node_xyz, node_region=c.node_region, nbr=c.nbr, node_ptr=c.node_ptr, n_inside=n_in)


def write_store(url: str, units: int, per_unit: int, counted=None) -> tuple:
    """Write and finalize the store; returns (writer, per-unit request counters, finalize counter)."""
    from gtg_data.store import StoreWriter

    rng = np.random.default_rng(0)
    w = StoreWriter(url, source={"root": "", "kind": "synthetic"})
    w.acquire_lock(heartbeat=False)
    per_unit_counts, unit_s = [], []
    for s in range(units):
        data = unit_data(rng, s, per_unit)
        if counted:
            counted.reset_counts()
        t = time.perf_counter()
        w.write_unit((s, "kinect", 0), **as_unit(data))
        unit_s.append(time.perf_counter() - t)
        if counted:
            per_unit_counts.append(counted.counts)
    if counted:
        counted.reset_counts()
    w.finalize(show_progress=False)
    fin = counted.counts if counted else None
    return w, per_unit_counts, fin, unit_s


def touch(w, n: int, units: int, per_unit: int) -> None:
    """Rewrite the first n units (new graphs and labels), as a partial rebuild does."""
    rng = np.random.default_rng(1)
    for s in range(min(n, units)):
        w.write_unit((s, "kinect", 0), **as_unit(unit_data(rng, 1000 + s, per_unit)))


def first_epoch(store, batch_size: int) -> tuple[float, int]:
    import warnings

    from gtg_data.loader import GraphStream, LoaderConfig

    warnings.filterwarnings("ignore", message=".*fewer than the")  # every graph of a class is taken: intended
    stream = GraphStream(store, config=LoaderConfig(batch_size=batch_size, num_collision=20_000,
                                                    num_low_quality=20_000), seed=0)
    stream.set_epoch(0)
    n, t0 = 0, time.perf_counter()
    for b in stream:
        n += len(b["ids"])
    return n / (time.perf_counter() - t0), n


def main() -> None:
    from benchjson import add_json_arg, write_json

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--units", type=int, default=12, help="units written (default 12; >= --touch)")
    ap.add_argument("--per-unit", type=int, default=400, help="graphs per unit (default 400)")
    ap.add_argument("--touch", type=int, default=10, help="units rewritten before the incremental finalize")
    ap.add_argument("--batch-size", type=int, default=256)
    add_json_arg(ap)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from gtg_data.store import open_store
    from gtg_data.testing.s3 import S3Server

    srv = S3Server()
    os.environ.update(srv.env())
    bucket = srv.make_bucket("gtg-bench")
    url = f"s3://{bucket}/store.zarr"
    f: dict = {"units": args.units, "graphs": args.units * args.per_unit}

    w, per_unit, fin, unit_s = write_store(url, args.units, args.per_unit, counted=srv)
    total = sum(sum(c.values()) for c in per_unit) / len(per_unit)
    f["requests_per_unit_write"] = round(total, 1)
    f["put_per_unit_write"] = round(sum(c["PUT"] for c in per_unit) / len(per_unit), 1)
    f["get_per_unit_write"] = round(sum(c["GET"] for c in per_unit) / len(per_unit), 1)
    f["list_head_delete_per_unit_write"] = round(
        sum(c["LIST"] + c["HEAD"] + c["DELETE"] + c["DELETE_MANY"] for c in per_unit) / len(per_unit), 1)
    f["s3_write_unit_s"] = round(float(np.median(unit_s)), 3)
    f["requests_finalize_scratch"] = sum(fin.values())
    print(f"unit write: {total:.1f} requests ({dict(sum(per_unit[1:], per_unit[0]))} over {len(per_unit)} units), "
          f"median {f['s3_write_unit_s']} s; finalize from scratch: {dict(fin)}")

    touch(w, args.touch, args.units, args.per_unit)
    srv.reset_counts()
    t = time.perf_counter()
    w.finalize(show_progress=False)
    f["s3_finalize_after_touch_s"] = round(time.perf_counter() - t, 3)
    f["requests_finalize_after_touch"] = sum(srv.counts.values())
    print(f"finalize after {args.touch} touched units: {dict(srv.counts)}, {f['s3_finalize_after_touch_s']} s")
    w.release_lock()

    srv.reset_counts()
    t = time.perf_counter()
    store = open_store(url)
    f["s3_open_s"] = round(time.perf_counter() - t, 3)
    f["requests_open"] = sum(srv.counts.values())
    print(f"open: {dict(srv.counts)}, {f['s3_open_s']} s")

    from gtg_data.loader import LoaderConfig, RebalancedSampler

    srv.reset_counts()
    t = time.perf_counter()
    RebalancedSampler.from_store(store, config=LoaderConfig(num_collision=20_000, num_low_quality=20_000), seed=0)
    f["s3_sampler_startup_s"] = round(time.perf_counter() - t, 3)
    f["requests_sampler_startup"] = sum(srv.counts.values())
    print(f"sampler start-up: {dict(srv.counts)}, {f['s3_sampler_startup_s']} s")

    with tempfile.TemporaryDirectory() as d:
        local = str(Path(d) / "store.zarr")
        lw = write_store(local, args.units, args.per_unit)[0]
        touch(lw, args.touch, args.units, args.per_unit)  # the same content as the S3 store
        lw.finalize(show_progress=False)
        lw.release_lock()
        first_epoch(open_store(local), args.batch_size)  # warm-up: kernels loaded, page cache filled
        s3_rate, n = first_epoch(open_store(url), args.batch_size)
        local_rate, _ = first_epoch(open_store(local), args.batch_size)
    f.update(s3_first_epoch_graphs_s=round(s3_rate), local_first_epoch_graphs_s=round(local_rate),
             s3_vs_local_first_epoch=round(s3_rate / local_rate, 3), epoch_graphs=n)
    print(f"first epoch ({n} graphs): S3 {s3_rate:.0f} graphs/s, local disk {local_rate:.0f} graphs/s "
          f"(ratio {s3_rate / local_rate:.2f})")
    srv.stop()
    write_json(args.json, "s3", f, KEYS)


if __name__ == "__main__":
    main()
