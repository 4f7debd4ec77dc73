"""Model throughput against the machine's limit, measured in one process:

* float32 matmul roofline (GFLOP/s of torch.mm on square matrices): the machine's FLOP limit (NumPy's BLAS,
  which the flat form's matmuls use, measured beside it);
* ensemble scoring graphs/s of the 5 members, CSR graphs in, scores out (densifying included, as predict
  scores): the three forms of gtg_data.model.scorer (plain Ensemble per member; FusedEnsemble, BN folded
  and members stacked; FlatEnsemble, BN folded, aligned widths, compiled gather/pool kernels on the real
  nodes; NumPy, no torch) at several batch sizes (the flat form at its own, smaller ones), and the plan predict takes (choose_plan's first-use measurement, run here
  against a temporary cache); achieved GFLOP/s from the architecture's multiply-add count
  (GtGNet.matmul_flops) and the share of the roofline;
* training graphs/s of the dense gather GtGNet against the same architecture from PyG layers
  (SAGEConv(aggr="max") + global_max_pool) on the same batches and weights.

Usage: python benchmarks/bench_model.py [--batches 10] [--batch-size 256] [--json out/bench/model.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

KEYS = ("threads", "roofline_gflops", "flops_per_graph_5", "mean_nodes", "score_graphs_s_plain",
        "score_graphs_s_fused", "score_graphs_s_flat", "score_best_batch", "score_gflops_fused",
        "score_predict_form", "score_predict_batch", "score_graphs_s_predict", "score_gflops_predict",
        "score_roofline_share", "score_fused_vs_plain", "score_predict_vs_plain", "score_max_abs_diff",
        "roofline_gflops_numpy", "score_flat_by_batch", "score_flat_best_batch", "score_flat_roofline_share",
        "train_graphs_s_dense", "train_graphs_s_pyg", "train_dense_vs_pyg", "train_max_abs_diff")


def _timed(fn, reps: int) -> float:
    """Best seconds of `reps` calls after a warm-up (best: the least disturbed by other load)."""
    fn()
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def matmul_roofline(n: int = 1024, reps: int = 5) -> float:
    """GFLOP/s of a float32 n x n matmul (2 n^3 FLOPs), best of reps."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n ** 3 / _timed(lambda: torch.mm(a, b), reps) / 1e9


def numpy_roofline(n: int = 1024, reps: int = 5) -> float:
    """The same with np.matmul (NumPy's BLAS: what the flat form's matmuls run on)."""
    import numpy as np

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(n, n)).astype(np.float32), rng.normal(size=(n, n)).astype(np.float32)
    out = np.empty((n, n), np.float32)
    return 2 * n ** 3 / _timed(lambda: np.matmul(a, b, out=out), reps) / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch-size", type=int, default=256, help="training batch (graphs)")
    ap.add_argument("--batches", type=int, default=5, help="timed repetitions per measurement")
    ap.add_argument("--score-graphs", type=int, default=1024, help="graphs scored per timed run")
    ap.add_argument("--score-batches", type=int, nargs="*", default=[64, 256, 1024],
                    help="scoring batch sizes tried for the torch forms (the best is reported)")
    ap.add_argument("--flat-batches", type=int, nargs="*", default=[16, 32, 64, 128],
                    help="scoring batch sizes tried for the flat form")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--no-train", action="store_true", help="skip the training comparison with PyG")
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()
    if args.threads:
        from gtg_data.threads import set_threads

        set_threads(args.threads)  # numba, NumPy's BLAS and torch alike
    from gtg_data.loader import densify, to_torch
    from gtg_data.model import Ensemble, GtGNet
    from gtg_data.model import scorer as scorer_mod
    from gtg_data.model.scorer import GraphScorer, ScoringPlan
    from gtg_data.testing.graphs import random_csr

    fig = {"threads": torch.get_num_threads()}
    print(f"{os.cpu_count()} CPUs, {fig['threads']} torch threads, load average {os.getloadavg()[0]:.1f} "
          "(figures taken under this load)")
    fig["roofline_gflops"] = roof = matmul_roofline(reps=args.batches)
    fig["roofline_gflops_numpy"] = numpy_roofline(reps=args.batches)
    print(f"float32 matmul roofline (1024^3): {roof:.1f} GFLOP/s (torch; NumPy's BLAS {fig['roofline_gflops_numpy']:.1f})")

    torch.manual_seed(0)
    models = [GtGNet() for _ in range(5)]
    for m in models:  # realistic BatchNorm statistics: one training-mode pass
        b = to_torch(densify(random_csr(64, seed=3, min_nodes=100, max_nodes=140), max_nodes=140))
        with torch.no_grad():
            m.train()(b["x"], b["nbr"], b["mask"])
    ens = Ensemble(models).eval()
    csr = random_csr(args.score_graphs, seed=1, min_nodes=100, max_nodes=140)
    n = args.score_graphs
    fig["mean_nodes"] = float(csr.num_nodes.mean())
    flops = sum(models[0].matmul_flops(int(c)) for c in csr.num_nodes) * 5 / n
    fig["flops_per_graph_5"] = flops

    def rate(scorer) -> float:
        return n / _timed(lambda: scorer.score(csr), max(1, args.batches // 2))

    ref = GraphScorer(ens, device="cpu", plan=ScoringPlan(form="plain", batch_size=256)).score(csr.slice(0, 256))
    diff = 0.0
    print(f"ensemble scoring, 5 members, {n} graphs of 100-140 nodes ({flops / 1e6:.1f} MFLOP per graph), "
          "graphs/s (CSR in, scores out):")
    best = {f: (0.0, None) for f in scorer_mod.FORMS}
    from gtg_data.model.flat import FlatEnsemble

    flat = FlatEnsemble(ens)  # the torch-free form, built once as a Predictor builds it from the run's export
    fig["score_flat_by_batch"] = {}
    for bs in args.flat_batches:
        sc = GraphScorer(flat, device="cpu", plan=ScoringPlan(form="flat", batch_size=bs))
        diff = max(diff, float(abs(sc.score(csr.slice(0, 256)) - ref).max()))
        fig["score_flat_by_batch"][bs] = r = rate(sc)
        if r > best["flat"][0]:
            best["flat"] = (r, bs)
        print(f"  flat, batch {bs:4d}: {r:6.0f} graphs/s = {r * flops / 1e9:.1f} GFLOP/s = "
              f"{100 * r * flops / 1e9 / roof:.0f} % of the roofline")
    fig["score_flat_best_batch"] = best["flat"][1]
    fig["score_flat_roofline_share"] = best["flat"][0] * flops / 1e9 / roof
    for bs in args.score_batches:
        row = {}
        for form in ("plain", "fused"):
            sc = GraphScorer(ens, device="cpu", plan=ScoringPlan(form=form, batch_size=bs))
            diff = max(diff, float(abs(sc.score(csr.slice(0, 256)) - ref).max()))
            row[form] = r = rate(sc)
            if r > best[form][0]:
                best[form] = (r, bs)
        print(f"  batch {bs:5d}: " + ", ".join(f"{f} {r:6.0f}" for f, r in row.items())
              + f"  (best {max(row.values()) * flops / 1e9:.1f} GFLOP/s)")
    fig["score_max_abs_diff"] = diff
    fig["score_graphs_s_plain"], fig["score_graphs_s_fused"] = best["plain"][0], best["fused"][0]
    fig["score_graphs_s_flat"], fig["score_best_batch"] = best["flat"][0], best["fused"][1]
    fig["score_gflops_fused"] = best["fused"][0] * flops / 1e9
    fig["score_fused_vs_plain"] = best["fused"][0] / best["plain"][0]
    # the path predict takes: the plan choose_plan measures at first use (here against a temporary cache)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.pop("GTG_DATA_SCORING", None)
        os.environ["GTG_DATA_SCORING_CACHE"] = str(Path(tmp) / "scoring.json")
        t0 = time.perf_counter()
        plan = scorer_mod.choose_plan(ens, "cpu")
        t_plan = time.perf_counter() - t0
    fig["score_predict_form"], fig["score_predict_batch"] = plan.form, plan.batch_size
    fig["score_graphs_s_predict"] = r = rate(GraphScorer(ens, device="cpu", plan=plan))
    fig["score_gflops_predict"] = r * flops / 1e9
    fig["score_roofline_share"] = fig["score_gflops_predict"] / roof
    fig["score_predict_vs_plain"] = r / best["plain"][0]
    print(f"  predict's plan: {plan.form} at batch {plan.batch_size} (measured in {t_plan:.1f} s at first use): "
          f"{r:.0f} graphs/s = {fig['score_gflops_predict']:.1f} GFLOP/s = {100 * fig['score_roofline_share']:.0f} % "
          f"of the roofline (target >= 60 %); {fig['score_predict_vs_plain']:.2f}x the best plain; "
          f"fused {fig['score_fused_vs_plain']:.2f}x plain; max |diff| {diff:.1e}")

    if not args.no_train:
        try:
            from gtg_data.loader import to_pyg_batch
            from gtg_data.model.pyg import PygGtGNet
        except ImportError:
            print("training comparison skipped: torch_geometric is not installed")
        else:
            _train(args, fig, random_csr, densify, to_torch, to_pyg_batch, GtGNet, PygGtGNet)
    write_json(args.json, "model", fig, KEYS)


def _train(args, fig, random_csr, densify, to_torch, to_pyg_batch, GtGNet, PygGtGNet) -> None:
    torch.manual_seed(0)
    b = to_torch(densify(random_csr(args.batch_size, seed=0, min_nodes=100, max_nodes=140), max_nodes=140))
    y = torch.rand(args.batch_size)
    pb = to_pyg_batch(b)
    dense = GtGNet()
    ref = PygGtGNet(dense)
    opt = torch.optim.Adam(dense.parameters(), lr=0.01)
    x, nbr, mask = b["x"], b["nbr"], b["mask"]

    def step_dense():
        opt.zero_grad()
        torch.nn.functional.mse_loss(dense(x, nbr, mask), y).backward()
        opt.step()

    def step_pyg():
        opt.zero_grad()
        torch.nn.functional.mse_loss(ref(pb.x, pb.edge_index, pb.batch, args.batch_size), y).backward()
        opt.step()

    with torch.no_grad():
        dense.eval()
        fig["train_max_abs_diff"] = (dense(x, nbr, mask) - ref(pb.x, pb.edge_index, pb.batch, args.batch_size)
                                     ).abs().max().item()
        dense.train()
    t_dense = _timed(step_dense, args.batches)
    t_pyg = _timed(step_pyg, args.batches)
    fig["train_graphs_s_dense"] = args.batch_size / t_dense
    fig["train_graphs_s_pyg"] = args.batch_size / t_pyg
    fig["train_dense_vs_pyg"] = t_pyg / t_dense
    print(f"training step, batch {args.batch_size} graphs of 100-140 nodes (outputs max |diff| "
          f"{fig['train_max_abs_diff']:.1e}):")
    print(f"  dense gather GtGNet : {fig['train_graphs_s_dense']:10,.0f} graphs/s")
    print(f"  PyG SAGEConv model  : {fig['train_graphs_s_pyg']:10,.0f} graphs/s")
    print(f"  ratio dense / PyG   : {fig['train_dense_vs_pyg']:10.2f}x (target >= 3x)")


if __name__ == "__main__":
    main()
