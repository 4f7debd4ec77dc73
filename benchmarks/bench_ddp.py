"""Training graphs/s of one member on 1 process against 2 processes (torchrun, DistributedDataParallel,
gloo on CPU), on the same zarr store and settings in the same run, through the real command line:

* 1 process: `gtg-data train STORE ...` with all the cores as torch threads, and again with half of them
  (the share of one rank below);
* 2 processes: `torchrun --standalone --nproc-per-node 2 -m gtg_data.cli.main train STORE ...`, each rank with
  half the cores; --batch-size is per rank, so a step there takes twice the graphs.

Rates come from the runs' metrics.csv: training graphs / training seconds (`train_seconds`, the training
pass without validation) over the epochs after the first (the first also builds the round cache and warms
up), and whole epochs with validation. On a shared machine the ratio is the figure to compare.

Usage: python benchmarks/bench_ddp.py [--units 6 --per-unit 800 --epochs 3 --batch-size 256] [--json PATH]
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parents[1]

# suffix _1: 1 process with every core; _1_half: 1 process with half the cores (one rank's share); _2: 2 ranks
RUNS = ("1", "1_half", "2")
KEYS = ("graphs", "epoch_graphs", "epochs_timed", "batch_size_per_rank", "threads_1_process",
        "threads_per_rank_2", *(f"{k}_{r}" for k in ("train_graphs_s", "epoch_graphs_s", "wall_s", "best_val_mse")
                                for r in RUNS),
        "speedup_2_vs_1", "speedup_2_vs_1_half", "efficiency_2")


def _rates(metrics: Path) -> tuple[float, float, int, float]:
    """(training graphs/s, whole-epoch graphs/s, graphs per epoch, best val MSE) over epochs 1.."""
    with open(metrics, newline="") as fh:
        rows = list(csv.DictReader(fh))
    timed = rows[1:] or rows
    g = sum(int(r["train_graphs"]) for r in timed)
    return (g / sum(float(r["train_seconds"]) for r in timed), g / sum(float(r["seconds"]) for r in timed),
            int(rows[-1]["train_graphs"]), min(float(r["val_mse"]) for r in rows))


def _train(world: int, store: Path, out: Path, threads: int, args) -> float:
    """Wall seconds of one `gtg-data train` of one member on `world` processes."""
    launcher = ([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(world)]
                if world > 1 else [sys.executable])
    cmd = launcher + ["-m", "gtg_data.cli.main", "train", str(store), "--out", str(out), "--epochs",
                      str(args.epochs), "--ensemble", "1", "--batch-size", str(args.batch_size), "--hidden",
                      str(args.hidden), "--num-collision", str(10 ** 9), "--num-low-quality", str(10 ** 9),
                      "--resample-every", str(args.epochs), "--device", "cpu", "--dist-backend", "gloo"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stderr[-4000:]}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--units", type=int, default=6, help="store units (scenes); one is held out for validation")
    ap.add_argument("--per-unit", type=int, default=400, help="graphs per unit")
    ap.add_argument("--epochs", type=int, default=3, help="epochs per run (the first is not timed)")
    ap.add_argument("--batch-size", type=int, default=256, help="graphs per batch and rank")
    ap.add_argument("--hidden", type=int, default=71, help="hidden width d_h (71: the paper's model)")
    ap.add_argument("--threads", type=int, default=0, help="cores in all (0: this process's CPU affinity)")
    ap.add_argument("--out", type=Path, help="work folder (default: a temporary one)")
    from benchjson import add_json_arg, write_json

    add_json_arg(ap)
    args = ap.parse_args()
    if args.epochs < 2:
        ap.error("--epochs must be >= 2 (the first epoch is not timed)")
    cores = args.threads or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count())
    from gtg_data.testing.graphs import write_random_store

    with tempfile.TemporaryDirectory(prefix="gtg-bench-ddp-") as tmp:
        work = args.out or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        store = work / "store.zarr"
        if not store.exists():
            write_random_store(store, units=args.units, per_unit=args.per_unit, seed=0)
        print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (figures taken under this load); "
              f"store {args.units} x {args.per_unit} graphs, {args.epochs} epochs, batch {args.batch_size}/rank")
        fig = {"graphs": args.units * args.per_unit, "epochs_timed": args.epochs - 1,
               "batch_size_per_rank": args.batch_size, "threads_1_process": cores,
               "threads_per_rank_2": max(1, cores // 2)}
        half = max(1, cores // 2)
        for run, world, threads in (("1", 1, cores), ("1_half", 1, half), ("2", 2, half)):
            out = work / f"run_{run}"
            if out.exists():
                import shutil

                shutil.rmtree(out)
            wall = _train(world, store, out, threads, args)
            rate, epoch_rate, n, best = _rates(out / "member_0" / "metrics.csv")
            fig.update({f"train_graphs_s_{run}": rate, f"epoch_graphs_s_{run}": epoch_rate,
                        f"wall_s_{run}": wall, f"best_val_mse_{run}": best, "epoch_graphs": n})
            print(f"{world} process(es) x {threads} thread(s): training {rate:,.0f} graphs/s, whole epochs "
                  f"{epoch_rate:,.0f} graphs/s ({n} graphs an epoch), command {wall:.1f} s, best val MSE {best:.4f}")
        fig["speedup_2_vs_1"] = fig["train_graphs_s_2"] / fig["train_graphs_s_1"]
        fig["speedup_2_vs_1_half"] = fig["train_graphs_s_2"] / fig["train_graphs_s_1_half"]
        fig["efficiency_2"] = fig["speedup_2_vs_1_half"] / 2  # 2 ranks against twice one rank's share alone
        print(f"2 processes vs 1 with every core: {fig['speedup_2_vs_1']:.2f}x training graphs/s; vs 1 with "
              f"{half} thread(s): {fig['speedup_2_vs_1_half']:.2f}x (efficiency {fig['efficiency_2']:.2f}); "
              f"load average now {os.getloadavg()[0]:.1f}")
    write_json(args.json, "ddp", fig, KEYS)


if __name__ == "__main__":
    main()
