"""Predict many frames of a dataset root into one dump folder, and resolve the recipe/ensemble to use."""

from __future__ import annotations

import logging
import warnings

import numpy as np

from gtg_data.predict.config import PredictConfig
from gtg_data.predict.infer import graph_scorer, plot_top_grasps, predict_frame, write_dump

log = logging.getLogger(__name__)


def resolve_pipeline_config(recipe=None, *, ensemble_json: dict | None = None, store=None):
    """PipelineConfig for inference: an explicit recipe, else the store's recorded recipe, else the defaults."""
    from gtg_data.pipeline import PipelineConfig, config_from_recipe_dict, load_recipe

    if recipe:
        return load_recipe(recipe)
    if store is not None and store.meta.pipeline_config:
        return config_from_recipe_dict(store.meta.pipeline_config, f"{store.url} metadata")
    if ensemble_json and ensemble_json.get("pipeline_config"):
        return config_from_recipe_dict(ensemble_json["pipeline_config"], f"{ensemble_json.get('_dir')}/ensemble.json")
    log.info("no recipe recorded: using the default pipeline configuration for candidates and graphs")
    return PipelineConfig()


def predict_frames(root, scenes, camera: str, *, frames=None, ensemble, pipeline_config, dump,
                   config: PredictConfig = PredictConfig(), device=None) -> list[dict]:
    """Predict every (scene, frame) of a GraspNet root into DUMP/scene_XXXX/<camera>/NNNN.npy, with the PNG of
    its top config.plot_top grasps beside it (NNNN.png; none when plot_top is 0).

    `frames` None means every frame on disk of each scene. Returns one summary dict per frame.
    """
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.progress import progress

    groot = GraspNetRoot(root)
    jobs = []
    for sid in scenes:
        cam = groot.scene(int(sid)).camera(camera)
        ids = cam.frame_ids if frames is None else list(frames)
        missing = sorted(set(ids) - set(cam.frame_ids))
        if missing:
            raise ValueError(f"scene {sid} {camera}: frame(s) {missing} not in {root}")
        jobs += [(int(sid), int(f)) for f in ids]
    scorer = graph_scorer(ensemble, config, device=device)  # prepared once for every frame
    out = []
    for sid, fid in progress(jobs, total=len(jobs), desc="predict", unit="frame"):
        frame = groot.scene(sid).camera(camera).frame(fid)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            grasps, points = predict_frame(frame, scorer, pipeline_config, config=config)
        for w in caught:
            log.warning("scene %d %s frame %d: %s", sid, camera, fid, w.message)
        path = write_dump(dump, grasps, scene=sid, camera=camera, frame=fid)
        if config.plot_top:
            plot_top_grasps(path.with_suffix(".png"), points, grasps, top=config.plot_top,
                            title=f"top grasps, {frame.description}", rgb=frame.rgb, K=frame.intrinsics)
        out.append({"scene": sid, "camera": camera, "frame": fid, "num_grasps": len(grasps), "path": str(path),
                    "top_score": float(grasps.scores[0]) if len(grasps) else float(np.nan)})
    return out
