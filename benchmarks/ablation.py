"""The paper's ablation (tab:ablation_studies) as evidence: inside-only vs inside + outside vs ensemble, over seeds.

Synthesizes a root (procedural objects, or real meshes with --objects DIR), builds its graph store with the
dataset pipeline, then for each seed trains the three variants (gtg_data.ablate.run_ablation: training
scenes split into folds with a held-out validation scene per member; each member keeps its best validation
epoch) and scores held-out test scenes with the GraspNet AP protocol. Prints and writes the table of
AP, AP0.8, AP0.4 (mean +- standard deviation over seeds) and the ordering check against the paper
(45.29 -> 48.57 -> 53.69 on GraspNet-1Billion RealSense). These are SYNTHETIC-data figures.

  python benchmarks/ablation.py --out out/ablation                    # CPU size (target < 1 h on 2 quiet cores)
  python benchmarks/ablation.py --out out/ablation --full --device cuda   # GPU size
  python benchmarks/ablation.py --out out/ablation --objects my_meshes/   # real meshes
  python benchmarks/ablation.py --out out/abl_smoke --smoke           # a minutes-long check of the script

Resumable: the root, the store and finished training runs in --out are reused.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

PAPER = {"inside_only": 45.29, "inside_outside": 48.57, "ensemble": 53.69}  # tab:ablation_studies, AP %
# name: (train+val scenes, test scenes, frames per scene, GPG samples, epochs, ensemble size, hidden width)
SIZES = {
    "smoke": dict(train=3, test=1, frames=1, samples=60, epochs=3, ensemble=2, hidden=16, batch=64, per_class=500),
    "cpu": dict(train=8, test=2, frames=2, samples=200, epochs=12, ensemble=3, hidden=71, batch=256, per_class=1000),
    "full": dict(train=60, test=10, frames=8, samples=1000, epochs=300, ensemble=5, hidden=71, batch=256,
                 per_class=50000),
}


def build(out: Path, size: dict, objects, seed: int) -> tuple[Path, str]:
    """Synthesize the root and build its store (both reused when present)."""
    from gtg_data.pipeline import config_from_recipe_dict, run_pipeline
    from gtg_data.synth import synthesize

    root, store = out / "root", out / "store.zarr"
    n = size["train"] + size["test"]
    if not (root / "scenes" / f"scene_{n - 1:04d}").is_dir():
        have = len(list((root / "scenes").glob("scene_*"))) if (root / "scenes").is_dir() else 0
        synthesize(root, num_scenes=n - have, first_scene=have, frames=size["frames"], seed=seed,
                   cameras=("realsense",), objects_dir=objects, noise=True)
    cfg = config_from_recipe_dict({
        "root": str(root), "store": str(store),
        "candidates": {"gpg": {"num_samples": size["samples"]}},
        "load": {"scenes": f"0-{n - 1}", "cameras": ["realsense"], "frames": f"0-{size['frames'] - 1}"},
        "run": {"workers": os.cpu_count() or 1},
    }, "benchmarks/ablation.py")
    summary = run_pipeline(cfg, show_progress=True)
    if not summary.ok:
        raise SystemExit(f"store build had failed units: {summary}")
    return root, str(store)


def aggregate(results: list[dict]) -> list[dict]:
    """Per variant: mean and sample standard deviation of AP, AP0.8, AP0.4 over the seeds."""
    rows = []
    for i, first in enumerate(results[0]["rows"]):
        vals = {k: np.array([r["rows"][i][k] for r in results]) for k in ("ap", "ap_0.8", "ap_0.4")}
        rows.append({"variant": first["variant"], "configuration": first["configuration"], "seeds": len(results),
                     **{k: float(v.mean()) for k, v in vals.items()},
                     **{f"{k}_std": float(v.std(ddof=1)) if len(v) > 1 else 0.0 for k, v in vals.items()},
                     "per_seed_ap": [float(x) for x in vals["ap"]]})
    return rows


def table(rows: list[dict], note: str) -> str:
    lines = ["| Configuration | AP | AP0.8 | AP0.4 | paper AP |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['configuration']} | {r['ap']:.2f} ± {r['ap_std']:.2f} | {r['ap_0.8']:.2f} ± "
                     f"{r['ap_0.8_std']:.2f} | {r['ap_0.4']:.2f} ± {r['ap_0.4_std']:.2f} | {PAPER[r['variant']]:.2f} |")
    order = [r["variant"] for r in sorted(rows, key=lambda r: r["ap"])]
    same = order == ["inside_only", "inside_outside", "ensemble"]
    lines.append("")
    lines.append(f"Ordering by mean AP: {' < '.join(order)} — "
                 f"{'the same as' if same else 'NOT the same as'} the paper's (inside-only < inside+outside < "
                 f"ensemble). {note}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--objects", type=Path, help="real object meshes for the synthesizer (default: procedural)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--full", action="store_true", help="GPU size (60+10 scenes, 300 epochs, 5 models)")
    g.add_argument("--smoke", action="store_true", help="minutes-long check of the script (meaningless figures)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds (default 3)")
    p.add_argument("--epochs", type=int, help="override the size's epochs")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    p.add_argument("--data-seed", type=int, default=0, help="synthesizer seed (default 0)")
    args = p.parse_args(argv)

    from gtg_data.ablate import AblationConfig, run_ablation
    from gtg_data.loader import LoaderConfig
    from gtg_data.model import GtGNetConfig
    from gtg_data.store import open_store
    from gtg_data.train import TrainConfig

    name = "full" if args.full else "smoke" if args.smoke else "cpu"
    size = dict(SIZES[name])
    if args.epochs:
        size["epochs"] = args.epochs
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    root, url = build(args.out, size, args.objects, args.data_seed)
    t_build = time.perf_counter() - t0
    store = open_store(url)
    n = size["train"] + size["test"]
    test = tuple(range(size["train"], n))
    results = []
    for k in range(args.seeds):
        tc = TrainConfig(epochs=size["epochs"], ensemble=size["ensemble"], device=args.device, seed=1000 * k,
                         loader=LoaderConfig(batch_size=size["batch"], num_collision=size["per_class"],
                                             num_low_quality=size["per_class"]),
                         model=GtGNetConfig(hidden=size["hidden"]))
        cfg = AblationConfig(camera="realsense", test_scenes=test, frame_step=1, train=tc)
        res = run_ablation(store, root, args.out / f"seed_{k}", config=cfg, resume=True)
        results.append(res)
        print(f"seed {k}: " + ", ".join(f"{r['variant']} AP {r['ap']:.2f}" for r in res["rows"]), flush=True)
    rows = aggregate(results)
    objs = f"real meshes from {args.objects.name}" if args.objects else "procedural objects"
    note = (f"Synthetic data ({objs}; {size['train']} training + {size['test']} test scenes x {size['frames']} "
            f"RealSense frames, {size['epochs']} epochs, ensemble of {size['ensemble']}, {args.seeds} seeds); "
            "not GraspNet-1Billion figures.")
    text = table(rows, note)
    elapsed = time.perf_counter() - t0
    doc = {"size": name, "config": size, "objects": str(args.objects) if args.objects else None,
           "seeds": args.seeds, "rows": rows, "paper_ap": PAPER, "seconds_total": elapsed,
           "seconds_build": t_build, "command": " ".join(["python", "benchmarks/ablation.py", *sys.argv[1:]])}
    (args.out / "ablation_summary.json").write_text(json.dumps(doc, indent=2))
    (args.out / "ablation_table.md").write_text(text + "\n")
    print(text)
    print(f"total {elapsed / 60:.1f} min (store build {t_build / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
