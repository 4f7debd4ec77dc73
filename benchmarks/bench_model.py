"""Model throughput: training graphs/s of the dense gather GtGNet against the same architecture built from
PyG layers (SAGEConv(aggr="max") + global_max_pool) on the same batches and weights, and ensemble scoring
graphs/s (5 members, eval mode). Usage: python benchmarks/bench_model.py [--batches 20] [--batch-size 256]
"""

from __future__ import annotations

import argparse
import time

import torch


def _timed(fn, reps: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--batches", type=int, default=10, help="timed training steps per implementation")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    from gtg_data.loader import densify, to_pyg_batch, to_torch
    from gtg_data.model import Ensemble, GtGNet
    from gtg_data.model.pyg import PygGtGNet
    from gtg_data.testing.graphs import random_csr

    dev = torch.device(args.device)
    torch.manual_seed(0)
    b = to_torch(densify(random_csr(args.batch_size, seed=0, min_nodes=100, max_nodes=140), 140))
    y = torch.rand(args.batch_size)
    pb = to_pyg_batch(b)
    dense = GtGNet().to(dev)
    ref = PygGtGNet(dense).to(dev)
    opt = torch.optim.Adam(dense.parameters(), lr=0.01)
    x, nbr, mask, yy = b["x"].to(dev), b["nbr"].to(dev), b["mask"].to(dev), y.to(dev)
    px, pei, pbatch = pb.x.to(dev), pb.edge_index.to(dev), pb.batch.to(dev)

    def step_dense():
        opt.zero_grad()
        torch.nn.functional.mse_loss(dense(x, nbr, mask), yy).backward()
        opt.step()

    def step_pyg():
        opt.zero_grad()
        torch.nn.functional.mse_loss(ref(px, pei, pbatch, args.batch_size), yy).backward()
        opt.step()

    with torch.no_grad():
        dense.eval()
        diff = (dense(x, nbr, mask) - ref(px, pei, pbatch, args.batch_size)).abs().max().item()
        dense.train()
    t_dense = _timed(step_dense, args.batches)
    t_pyg = _timed(step_pyg, args.batches)
    print(f"parameters per model: {dense.num_parameters():,} (ensemble of 5: {5 * dense.num_parameters():,})")
    print(f"outputs dense vs PyG: max |diff| = {diff:.2e}")
    print(f"training, batch {args.batch_size} graphs of 100-140 nodes, {torch.get_num_threads()} thread(s), {dev}:")
    print(f"  dense gather GtGNet : {args.batch_size / t_dense:10,.0f} graphs/s")
    print(f"  PyG SAGEConv model  : {args.batch_size / t_pyg:10,.0f} graphs/s")
    print(f"  ratio dense / PyG   : {t_pyg / t_dense:10.2f}x (target >= 2x)")
    ens = Ensemble([GtGNet() for _ in range(5)]).to(dev).eval()
    big = to_torch(densify(random_csr(2048, seed=1, min_nodes=100, max_nodes=140), 140))
    bx, bn, bm = big["x"].to(dev), big["nbr"].to(dev), big["mask"].to(dev)

    def score():
        with torch.no_grad():
            ens(bx, bn, bm)

    t_score = _timed(score, max(1, args.batches // 4))
    print(f"ensemble scoring (5 models, batch 2048): {2048 / t_score:,.0f} graphs/s")


if __name__ == "__main__":
    main()
