"""`gtg-data train`: train the GtG 2.0 ensemble on a graph store (paper, sub:m5)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

DESCRIPTION = """Train the ensemble of GtG 2.0 scorers on a gtg-data store. Each member has its own seed and
scene-level fold (about 10 % of the training scenes held out, at least one; the folds rotate), is trained with
Adam and an MSE loss on the score, on rebalanced epoch sets redrawn every --resample-every epochs (all feasible
graphs + 50,000 collision + 50,000 low-quality), and keeps the checkpoint of lowest validation MSE: on every
graph of its held-out scenes (natural class mix, the default) or on a rebalanced draw of them (--select-on);
both validation MSEs are logged.
Writes DIR/member_<i>/{best.pt,last.pt,metrics.csv,loss_curve.png}, DIR/loss_curves.png and DIR/ensemble.json.
--resume continues an interrupted run from each member's last checkpoint (model, optimizer, sampler, epoch).
Under torchrun (`torchrun --nproc-per-node N -m gtg_data.cli.main train ...`) each member trains over the N
processes with DistributedDataParallel (--batch-size per process), the members one after another; rank 0
writes the files and prints the summary.
Progress: a bar per member on a terminal, else one line per epoch on stderr (train and validation MSE, best so
far). The summary on stdout is text; --json prints it as JSON instead."""


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train the GNN ensemble on a graph store", description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("store", help="graph store path or URL (written by `gtg-data run`)")
    p.add_argument("--out", type=Path, required=True, help="output folder of the training run")
    p.add_argument("--config", type=Path, help="TOML with a [train] table (and [train.loader], [train.model])")
    p.add_argument("--epochs", type=int, help="epochs per model (default 500, the paper's)")
    p.add_argument("--ensemble", type=int, help="number of models (default 5)")
    p.add_argument("--batch-size", type=int, help="graphs per batch (default 256)")
    p.add_argument("--lr", type=float, help="Adam learning rate (default 0.01)")
    p.add_argument("--resample-every", type=int, help="epochs between redraws of the epoch set (default 10)")
    p.add_argument("--num-collision", type=int, help="collision graphs per epoch set (default 50000)")
    p.add_argument("--num-low-quality", type=int, help="low-quality graphs per epoch set (default 50000)")
    p.add_argument("--scenes", help="train only on these scenes, e.g. '0-89' (default: every scene of the store)")
    p.add_argument("--inside-only", action="store_true", help="drop outside nodes (ablation: inside points only)")
    p.add_argument("--hidden", type=int, help="hidden width d_h (default 71: 0.11 M parameters per model)")
    p.add_argument("--seed", type=int, help="base seed (default 0)")
    p.add_argument("--workers", type=int, help="DataLoader worker processes (default 0)")
    p.add_argument("--parallel", type=int,
                   help="members trained at once, one process each pinned to its share of the cores (default 1)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), help="default auto: CUDA when present")
    p.add_argument("--dist-backend", choices=("auto", "gloo", "nccl"),
                   help="torch.distributed backend under torchrun (default auto: nccl on CUDA, else gloo)")
    p.add_argument("--select-on", choices=("natural", "rebalanced"),
                   help="validation set the best epoch is chosen on (default natural: every held-out graph)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoints")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (out, device, members...)")
    p.set_defaults(func=run)


def build_config(args):
    """TrainConfig from --config and the flags (flags win)."""
    from gtg_data.config import from_dict, load_toml, override
    from gtg_data.train import TrainConfig

    cfg = TrainConfig()
    if args.config:
        cfg = from_dict(TrainConfig, load_toml(args.config).get("train", {}), f"{args.config}[train]")
    return override(cfg, {
        "epochs": args.epochs, "ensemble": args.ensemble, "lr": args.lr, "seed": args.seed,
        "num_workers": args.workers, "device": args.device, "select_on": args.select_on,
        "parallel": args.parallel, "dist_backend": args.dist_backend,
        "loader.batch_size": args.batch_size, "loader.resample_every": args.resample_every,
        "loader.num_collision": args.num_collision, "loader.num_low_quality": args.num_low_quality,
        "loader.inside_only": True if args.inside_only else None, "model.hidden": args.hidden,
    })


def run(args) -> int:
    from gtg_data.ids import parse_ids
    from gtg_data.store import open_store
    from gtg_data.train import distributed, train_ensemble

    t0 = time.perf_counter()
    cfg = build_config(args)
    store = open_store(args.store)
    scenes = list(parse_ids(args.scenes, "--scenes")) if args.scenes else None
    info, owned = distributed.init_from_env(backend=cfg.dist_backend, device=cfg.device)  # torchrun: join its job
    try:
        man = train_ensemble(store, args.out, config=cfg, resume=args.resume, scenes=scenes)
    finally:
        if owned:
            distributed.shutdown()
    if not info.main:
        return 0
    rows = [{"member": m["index"], "val_scenes": m["val_scenes"], "best_epoch": m["best_epoch"],
             "best_val_mse": m["best_val_mse"]} for m in man["members"]]
    if args.json:
        print(json.dumps({"out": str(args.out), "device": man["device"], "world_size": man["world_size"],
                          "num_parameters_total": man["num_parameters_total"],
                          "members": rows}, indent=2))
    else:
        print(format_summary(man, args.out, time.perf_counter() - t0))
    return 0


def format_summary(man: dict, out, seconds: float) -> str:
    """A few lines for a person: what was trained on what, each member's best validation MSE, where it went."""
    from gtg_data.ids import format_ids

    members = man["members"]
    cfg = man.get("config", {})
    procs = f" x {man['world_size']} processes" if man.get("world_size", 1) > 1 else ""
    lines = [f"trained {len(members)} member(s) of {man['num_parameters_total'] // max(1, len(members)):,} "
             f"parameters for {cfg.get('epochs')} epoch(s) on {man['store']} ({man['store_num_graphs']:,} graphs, "
             f"scenes {format_ids(man['scenes'])}) on {man['device']}{procs} in {seconds:.1f} s",
             f"best validation MSE per member (on the {cfg.get('select_on', 'natural')} held-out set; "
             "lower is better, scores lie in -1..1):"]
    for m in members:
        mse = m["best_val_mse"]
        best = "none (no validation graph)" if mse is None or (isinstance(mse, float) and math.isnan(mse)) \
            else f"{mse:.4f} at epoch {m['best_epoch'] + 1}/{m['epochs_done']}"
        lines.append(f"  member {m['index']}: {best}  (validation scenes {format_ids(m['val_scenes'])})")
    lines.append(f"-> {out}: ensemble.json, loss_curves.png, member_<i>/{{best.pt,metrics.csv}}")
    lines.append(f"next: gtg-data predict --model {out} ...  (docs/training.md)")
    return "\n".join(lines)
