"""Ablation study (paper, subsub:ablation, tab:ablation_studies) on a held-out split of a (synthetic) store.

Three configurations, scored with the GraspNet AP protocol (gtg_data.evaluation) on held-out scenes:
(i) inside points only: one model trained and run with the outside nodes dropped (kNN rebuilt inside);
(ii) inside + outside points: one model (member 0 of the ensemble, trained on the same fold as (i));
(iii) the ensemble of all members. On synthetic data these figures are not GraspNet-1Billion results.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gtg_data.config import override, to_dict
from gtg_data.files import write_json
from gtg_data.formats import ABLATION
from gtg_data.train.config import TrainConfig

log = logging.getLogger(__name__)

VARIANTS = (("inside_only", "Inside Points Only"), ("inside_outside", "Inside & Outside Points"),
            ("ensemble", "Ensemble of {n} Models"))


@dataclass(frozen=True, kw_only=True)
class AblationConfig:
    """Split and evaluation settings of the ablation; training uses `train` (paper's defaults)."""

    camera: str = "realsense"  # paper: RealSense split
    test_fraction: float = 0.1  # share of the store's scenes held out for testing (at least one)
    test_scenes: tuple = ()  # explicit held-out scenes (overrides test_fraction)
    frame_step: int = 10  # frames with id % step == 0 (paper: annotation ids 0..255 in steps of 10)
    eval_workers: int = 1  # evaluation processes
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self):
        if not 0 < self.test_fraction < 1:
            raise ValueError(f"AblationConfig.test_fraction must be in (0, 1), got {self.test_fraction}")
        if self.frame_step < 1 or self.eval_workers < 1:
            raise ValueError("AblationConfig.frame_step and eval_workers must be >= 1")
        object.__setattr__(self, "test_scenes", tuple(int(s) for s in self.test_scenes))


def split_scenes(scenes, config: AblationConfig) -> tuple[list[int], list[int]]:
    """(train scenes, test scenes): the last ceil-rounded test_fraction of the sorted scenes, or the given ones."""
    scenes = sorted(int(s) for s in np.unique(np.asarray(list(scenes))))
    if config.test_scenes:
        test = sorted(set(config.test_scenes))
        missing = sorted(set(test) - set(scenes))
        if missing:
            raise ValueError(f"test scenes {missing} are not in the store (scenes {scenes})")
    else:
        n_test = max(1, int(round(config.test_fraction * len(scenes))))
        test = scenes[-n_test:]
    train = [s for s in scenes if s not in set(test)]
    if len(train) < 2:
        raise ValueError(f"the ablation needs at least 2 training scenes besides the test scenes {test}; the store "
                         f"has scenes {scenes}")
    return train, test


def _frames(root, scenes, camera, step) -> list[int]:
    from gtg_data.graspnet import GraspNetRoot

    groot = GraspNetRoot(root)
    common = None
    for s in scenes:
        ids = set(groot.scene(s).camera(camera).frame_ids)
        common = ids if common is None else common & ids
    frames = sorted(f for f in (common or ()) if f % step == 0)
    if not frames:
        raise ValueError(f"no frame with id % {step} == 0 common to scenes {scenes} ({camera}) in {root}")
    return frames


def run_ablation(store, root, out, *, config: AblationConfig | None = None, resume: bool = False,
                 show_progress: bool = True) -> dict:
    """Train the variants on the training scenes, predict + evaluate the test scenes; returns the result dict."""
    from gtg_data.evaluation import evaluate_dump
    from gtg_data.model import Ensemble
    from gtg_data.predict import PredictConfig, predict_frames, resolve_pipeline_config
    from gtg_data.train import load_trained_ensemble, train_ensemble

    config = config or AblationConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    train_scenes, test_scenes = split_scenes(store.column("scene"), config)
    frames = _frames(root, test_scenes, config.camera, config.frame_step)
    tc = config.train
    log.info("ablation: training scenes %s, test scenes %s, %s frames %s", train_scenes, test_scenes,
             config.camera, frames)
    train_ensemble(store, out / "ensemble", config=tc, resume=resume, scenes=train_scenes, show_progress=show_progress)
    inside_cfg = override(tc, {"ensemble": 1, "loader.inside_only": True})
    train_ensemble(store, out / "inside_only", config=inside_cfg, resume=resume, scenes=train_scenes,
                   show_progress=show_progress)
    ens = load_trained_ensemble(out / "ensemble")
    models = {"inside_only": (load_trained_ensemble(out / "inside_only"), True),
              "inside_outside": (Ensemble([ens.models[0]]).eval(), False),
              "ensemble": (ens, False)}
    pcfg = resolve_pipeline_config(store=store)
    rows = []
    for key, label in VARIANTS:
        model, inside_only = models[key]
        dump = out / "dumps" / key
        predict_frames(root, test_scenes, config.camera, frames=frames, ensemble=model, pipeline_config=pcfg,
                       dump=dump, config=PredictConfig(inside_only=inside_only, plot_top=0))
        res = evaluate_dump(dump, root, camera=config.camera, scenes=test_scenes, frames=frames,
                            workers=config.eval_workers)
        ov = res["overall"]
        rows.append({"variant": key, "configuration": label.format(n=len(ens.models)),
                     "ap": 100 * ov["ap"], "ap_0.8": 100 * ov["ap_0.8"], "ap_0.4": 100 * ov["ap_0.4"],
                     "num_models": len(model.models), "frames": len(res["frames"])})
        write_json(out / f"eval_{key}.json", res, indent=1, default=float)
    result = {"format": ABLATION.name, "version": ABLATION.version, "synthetic_note":
              "figures of this store's held-out scenes (synthetic data unless the store was built from "
              "GraspNet-1Billion); not comparable with the paper's tab:ablation_studies",
              "store": str(store.url), "root": str(root), "camera": config.camera,
              "train_scenes": train_scenes, "test_scenes": test_scenes, "frames": frames,
              "config": to_dict(config), "rows": rows}
    write_json(out / "ablation.json", result, indent=2, default=float)
    return result


def format_table(result: dict) -> str:
    """The ablation rows as a text table (APs in %)."""
    lines = [f"{'Configuration':<28} {'AP':>7} {'AP0.8':>7} {'AP0.4':>7}", "-" * 52]
    for r in result["rows"]:
        lines.append(f"{r['configuration']:<28} {r['ap']:7.2f} {r['ap_0.8']:7.2f} {r['ap_0.4']:7.2f}")
    lines.append(f"({result['camera']}, test scenes {result['test_scenes']}, frames {result['frames']}; "
                 "synthetic-data figures, not GraspNet-1Billion results)")
    return "\n".join(lines)
