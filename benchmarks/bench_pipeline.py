"""Benchmark of the dataset pipeline (docs/pipeline.md, "Performance").

Prints:
  1. whole-pipeline units per minute with 1 and 2 LocalCluster workers on a synthesized root (real stages),
     and the parallel efficiency (rate with 2 workers / (2 x rate with 1));
  2. graphs built per second by the graph stage (gtg_data.graphs.build_graphs) against the graphs package's
     per-candidate reference loop (build_graphs_reference), on the same frame and candidates;
  3. store write throughput (MB/s of array bytes through StoreWriter.write_unit, and on disk);
  4. random-batch read rate from the store: whole chunk-aligned blocks in random order (the loader's access
     pattern) against one read per graph in random order (the plain baseline);
  5. the paper recipe (pipelines/graspnet-gtg2.toml) on 1 worker: worker seconds a unit, stage by stage (the
     run's own "worker seconds per stage" line divided by its units), on 2 synthesized Kinect units (the
     issue's protocol: one scene's models loaded once for 2 units) and on 8 (a scene's models shared by 8
     units, nearer a GraspNet run), with the worker's start-up (imports, compiled kernels) beside them.

Usage: python benchmarks/bench_pipeline.py [--scenes 2] [--samples 60] [--quick]
The machine load is printed too: on a shared machine the figures move with it.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchjson import add_json_arg, write_json  # noqa: E402

KEYS = ("units_per_min_1_worker", "units_per_min_2_workers", "efficiency_2_workers", "graphs_s_batched",
        "graphs_s_loop", "graphs_speedup", "store_write_mb_s", "store_block_read_graphs_s",
        "store_single_read_graphs_s", "recipe_cluster_start_s",
        *(f"recipe_{n}_units_{what}" for n in (2, 8) for what in
          ("graphs", "worker_s_per_unit", "load_s_per_unit", "candidates_s_per_unit", "labels_s_per_unit",
           "graphs_s_per_unit", "write_s_per_unit")))
RECIPE_STAGES = ("load", "candidates", "labels", "graphs", "write")
FIG: dict = {}  # figures of this run, filled by the bench_* functions


def _tiny_cfg(root: Path, store: Path, scenes: int, samples: int, workers: int):
    from gtg_data.pipeline import config_from_recipe_dict

    return config_from_recipe_dict({
        "name": "bench", "root": str(root), "store": str(store),
        "load": {"scenes": f"0-{scenes - 1}", "cameras": ["kinect", "realsense"], "frames": "0"},
        "candidates": {"gpg": {"num_samples": samples}},
        "run": {"workers": workers, "retries": 0},
    })


def bench_pipeline(tmp: Path, scenes: int, samples: int) -> None:
    from gtg_data.pipeline import run_pipeline
    from gtg_data.synth import synthesize

    root = tmp / "graspnet"
    synthesize(root, num_scenes=scenes, frames=1, seed=0)
    rates = {}
    for workers in (1, 2):
        cfg = _tiny_cfg(root, tmp / f"store_w{workers}.zarr", scenes, samples, workers)
        s = run_pipeline(cfg, show_progress=False)
        assert s.ok, s.format()
        units_s = s.phases["units"]
        rates[workers] = 60.0 * len(s.reports) / units_s
        print(f"pipeline  {workers} worker(s): {len(s.reports)} units, {sum(r.num_graphs for r in s.reports)} graphs, "
              f"{units_s:.1f} s of unit work ({rates[workers]:.1f} units/min; wall incl. cluster start/stop "
              f"{s.wall_s:.1f} s)")
        secs = s.stage_seconds()
        total = sum(secs.values()) or 1.0
        print("          stage share: " + ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in secs.items()))
    eff = rates[2] / (2 * rates[1])
    FIG.update(units_per_min_1_worker=rates[1], units_per_min_2_workers=rates[2], efficiency_2_workers=eff)
    print(f"pipeline  parallel efficiency with 2 workers: {eff:.2f} (speed-up {rates[2] / rates[1]:.2f}x)")
    return root


def bench_graphs(root: Path, samples: int, quick: bool) -> None:
    from gtg_data.graphs import build_graphs, build_graphs_reference
    from gtg_data.pipeline import Unit, unit_seed
    from gtg_data.pipeline import stages as st

    cfg = _tiny_cfg(root, root / "unused", 1, max(samples, 100), 1)
    frame = st.load_frame(str(root), 0, "kinect", 0)
    cands = st.make_candidates(frame, cfg, unit_seed(0, Unit(0, "kinect", 0)))
    points = st.scene_points(frame, cfg)
    grasps = cands.grasps
    n_ref = min(len(grasps), 40 if quick else 120)
    t = time.perf_counter()
    fast = build_graphs(points, grasps, config=cfg.graph)
    t_fast = time.perf_counter() - t
    sub = type(grasps)(grasps.array[:n_ref])
    t = time.perf_counter()
    ref = build_graphs_reference(points, sub, config=cfg.graph)
    t_ref = time.perf_counter() - t
    assert np.array_equal(np.diff(fast.node_ptr)[:n_ref], np.diff(ref.node_ptr)), "batched != reference node counts"
    r_fast, r_ref = len(grasps) / t_fast, n_ref / t_ref
    FIG.update(graphs_s_batched=r_fast, graphs_s_loop=r_ref, graphs_speedup=r_fast / r_ref)
    print(f"graphs    batched build_graphs: {len(grasps)} graphs from {len(points)} points in {t_fast:.2f} s "
          f"= {r_fast:,.0f} graphs/s")
    print(f"graphs    per-candidate loop (build_graphs_reference, {n_ref} graphs): {r_ref:,.0f} graphs/s "
          f"-> ratio {r_fast / r_ref:.1f}x")


def _random_unit(rng, n: int, k: int = 5):
    from gtg_data.candidates.candidate_set import PROVENANCE_DTYPES, CandidateSet
    from gtg_data.graphs.csr import CSRGraphs
    from gtg_data.grasp import GraspArray
    from gtg_data.labels import LabelResult

    counts = rng.integers(100, 141, n)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    m = int(ptr[-1])
    owner = np.repeat(np.arange(n), counts)
    local = np.arange(m) - ptr[owner]
    nbr = ((local[:, None] + rng.integers(1, 100, (m, k))) % counts[owner][:, None]).astype(np.uint8)
    graphs = CSRGraphs(node_xyz=rng.normal(0, 0.03, (m, 3)).astype(np.float32), node_region=(local >= 70).astype(np.uint8), nbr=nbr, node_ptr=ptr,
                       n_inside=np.minimum(counts, 70).astype(np.int16))
    rot = np.broadcast_to(np.eye(3), (n, 3, 3))
    g = GraspArray.from_components(rotations=rot, translations=rng.normal(size=(n, 3)), widths=np.full(n, 0.08))
    cands = CandidateSet(g, {k_: np.zeros(n, dt) for k_, dt in PROVENANCE_DTYPES.items()})
    cls = rng.integers(0, 3, n).astype(np.int8)
    labels = LabelResult(score=rng.uniform(-1, 1, n).astype(np.float32), cls=cls, mu_min=np.ones(n, np.float32),
                         collision=cls == 0, empty=np.zeros(n, bool), object_id=np.zeros(n, np.int32),
                         part=np.full(n, -1, np.int8))
    nbytes = sum(a.nbytes for a in (graphs.node_xyz, graphs.node_region, graphs.nbr, graphs.node_ptr, graphs.n_inside))
    return cands, labels, graphs, nbytes


def bench_store(tmp: Path, quick: bool) -> None:
    from gtg_data.store import StoreWriter, open_store

    rng = np.random.default_rng(0)
    n_units, per_unit = (2, 4000) if quick else (4, 10000)
    url = tmp / "bench_store.zarr"
    w = StoreWriter(url)
    total_bytes, t_write = 0, 0.0
    for i in range(n_units):
        cands, labels, graphs, nbytes = _random_unit(rng, per_unit)
        t = time.perf_counter()
        w.write_unit((i, "kinect", 0), grasps=cands, provenance=None, labels=labels, graphs=graphs)
        t_write += time.perf_counter() - t
        total_bytes += nbytes + cands.grasps.array.nbytes
    w.finalize(show_progress=False)
    disk = sum(f.stat().st_size for f in url.rglob("*") if f.is_file())
    print(f"store     write: {n_units * per_unit} graphs, {total_bytes / 1e6:.0f} MB of arrays in {t_write:.2f} s "
          f"= {total_bytes / 1e6 / t_write:.0f} MB/s ({disk / 1e6:.0f} MB on disk, "
          f"{disk / 1e6 / t_write:.0f} MB/s written)")

    store = open_store(url)
    n = store.num_graphs
    block = store.chunk_graphs
    starts = np.arange(0, n, block)
    rng.shuffle(starts)
    t = time.perf_counter()
    got = 0
    for a in starts:
        got += store.read_rows(int(a), int(min(a + block, n))).num_graphs
    t_blocks = time.perf_counter() - t
    ids = rng.choice(n, 200 if quick else 500, replace=False)
    t = time.perf_counter()
    for i in ids:
        store.read_rows(int(i), int(i) + 1)
    t_single = time.perf_counter() - t
    r_blocks, r_single = got / t_blocks, len(ids) / t_single
    FIG.update(store_write_mb_s=total_bytes / 1e6 / t_write, store_block_read_graphs_s=r_blocks,
               store_single_read_graphs_s=r_single)
    print(f"store     random chunk-aligned blocks of {block}: {r_blocks:,.0f} graphs/s; "
          f"one graph per read (baseline): {r_single:,.0f} graphs/s -> ratio {r_blocks / r_single:.0f}x")


def bench_recipe(tmp: Path, frames: int) -> None:
    """`gtg-data run pipelines/graspnet-gtg2.toml --workers 1 --scenes 0 --cameras kinect --frames 0-N` on a
    root from `gtg-data synth --scenes 1 --frames N+1 --cameras kinect --seed 0`."""
    from gtg_data.pipeline import run_pipeline
    from gtg_data.pipeline.config import load_recipe, with_overrides
    from gtg_data.synth import synthesize

    root = tmp / f"recipe_root_{frames}"
    synthesize(root, num_scenes=1, frames=frames, seed=0, cameras=("kinect",))
    recipe = Path(__file__).resolve().parents[1] / "pipelines" / "graspnet-gtg2.toml"
    cfg = with_overrides(load_recipe(recipe), root=root, store=tmp / f"recipe_store_{frames}.zarr", scenes="0",
                         cameras=["kinect"], frames=f"0-{frames - 1}", workers=1)
    s = run_pipeline(cfg, show_progress=False)
    assert s.ok and len(s.reports) == frames, s.format()
    secs = s.stage_seconds()
    per_unit = {k: secs.get(k, 0.0) / frames for k in RECIPE_STAGES}
    total = sum(per_unit.values())
    FIG[f"recipe_{frames}_units_graphs"] = sum(r.num_graphs for r in s.reports)
    FIG[f"recipe_{frames}_units_worker_s_per_unit"] = total
    FIG.update({f"recipe_{frames}_units_{k}_s_per_unit": v for k, v in per_unit.items()})
    FIG.setdefault("recipe_cluster_start_s", s.phases.get("cluster start"))
    print(f"recipe    {frames} units ({FIG[f'recipe_{frames}_units_graphs']} graphs), 1 worker: {total:.2f} worker s a "
          f"unit (" + ", ".join(f"{k} {v:.2f}" for k, v in per_unit.items()) + f"); cluster start "
          f"{s.phases.get('cluster start', 0):.1f} s (the worker's imports and compiled kernels, once)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=3, help="synthetic scenes (x 2 cameras = units)")
    p.add_argument("--samples", type=int, default=60, help="GPG samples per cloud")
    p.add_argument("--quick", action="store_true", help="smaller store and reference runs")
    p.add_argument("--recipe-units", type=int, nargs="*", default=[2, 8], choices=[2, 8],
                   help="unit counts of the paper-recipe runs (section 5; none: skip them)")
    add_json_arg(p)
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        root = bench_pipeline(tmp, args.scenes, args.samples)
        bench_graphs(root, args.samples, args.quick)
        bench_store(tmp, args.quick)
        for frames in args.recipe_units:
            bench_recipe(tmp, frames)
    write_json(args.json, "pipeline", FIG, KEYS)


if __name__ == "__main__":
    main()
