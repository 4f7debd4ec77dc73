"""The demo's tiny train -> predict -> evaluate step on the demo store (`gtg-data demo`), as library calls.

The same functions the `train`, `predict` and `evaluate` verbs call, with the demo's small settings
(seconds, not the paper's hours). On synthetic data the AP is a smoke figure, not a GraspNet result.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True, kw_only=True)
class DemoTrainConfig:
    """The demo's tiny training -> prediction -> evaluation (seconds, not the paper's hours)."""

    epochs: int = 3  # demo: 3 epochs per model (paper: 500)
    ensemble: int = 2  # demo: 2 models (paper: 5)
    batch_size: int = 64  # graphs per batch (paper: 256; smaller for the tiny store)
    num_collision: int = 150  # collision graphs per epoch set (the demo store has ~550)
    num_low_quality: int = 40  # low-quality graphs per epoch set (the demo store has ~120)
    camera: str = "kinect"  # camera predicted and evaluated
    seed: int = 0


def train_predict_evaluate(cfg, out: str | Path, *, config: DemoTrainConfig | None = None,
                           show_progress: bool = True) -> dict:
    """Train a tiny ensemble on the store of pipeline config `cfg` (OUT/model, resumed when present), predict
    the recipe's frames of `config.camera` (OUT/dump) and evaluate them (OUT/eval_<camera>.json); `config`
    holds the demo's small settings (DemoTrainConfig() when None).

    Returns {"train": the ensemble.json dict, "predict": one dict per frame, "evaluate": the AP results}.
    """
    from gtg_data.config import override
    from gtg_data.evaluation import evaluate_dump
    from gtg_data.files import write_json
    from gtg_data.predict import PredictConfig, predict_frames, resolve_pipeline_config
    from gtg_data.store import open_store
    from gtg_data.train import TrainConfig, load_trained_ensemble, resolve_device, train_ensemble

    tc = config or DemoTrainConfig()
    out = Path(out)
    model, dump = out / "model", out / "dump"
    scenes, frames = list(cfg.load.scenes), list(cfg.load.frames)
    store = open_store(str(cfg.store))
    train_cfg = override(TrainConfig(), {
        "epochs": tc.epochs, "ensemble": tc.ensemble, "seed": tc.seed, "loader.batch_size": tc.batch_size,
        "loader.num_collision": tc.num_collision, "loader.num_low_quality": tc.num_low_quality,
    })
    ensemble_json = train_ensemble(store, model, config=train_cfg, resume=(model / "ensemble.json").exists(),
                              show_progress=show_progress)
    device = resolve_device(PredictConfig().device)
    ens = load_trained_ensemble(model, map_location=device).to(device)
    predicted = predict_frames(cfg.root, scenes, tc.camera, frames=frames, ensemble=ens,
                               pipeline_config=resolve_pipeline_config(store=store), dump=dump,
                               config=PredictConfig(seed=tc.seed, plot_top=0), device=device)
    res = evaluate_dump(dump, cfg.root, camera=tc.camera, scenes=scenes, frames=frames)
    write_json(out / f"eval_{tc.camera}.json", res, indent=1)
    return {"train": ensemble_json, "predict": predicted, "evaluate": res}
