"""One task of the mismatch analysis: a (scene, camera, frames) unit, streamed object by object.

Pass 1 reads each object's scores and scene collision mask to count valid / invalid entries and
allocates the scene's sample; pass 2 reads one object at a time again (points, offsets, scores,
mask), draws its entries, expands them, relabels them per frame in chunks and appends the rows to
the task's Parquet part file. At most one object's dense arrays are in memory at once.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gtg_data.analysis.agreement import AGREEMENT_NAMES, classify_rows
from gtg_data.analysis.config import MismatchConfig
from gtg_data.analysis.expand import check_geometry_shapes, check_score_shapes, expand_entries
from gtg_data.analysis.sampling import allocate, draw_entries, scene_rng, stratum_counts
from gtg_data.analysis.stats import NO_PART, MismatchStats, original_score
from gtg_data.analysis.table import PartWriter, part_path
from gtg_data.errors import GraspNetFormatError
from gtg_data.grasp import GraspArray

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class MismatchTask:
    """Everything a worker needs for one unit (small and picklable)."""

    root: str
    scene: int
    camera: str
    frames: tuple[int, ...]
    gripper: object  # the labels.Gripper, loaded once by the driver (label_config.gripper names it)
    parts_dir: str
    config: MismatchConfig = field(default_factory=MismatchConfig)
    label_config: object = None  # gtg_data.labels.LabelConfig; None = its defaults

    @property
    def key(self) -> str:
        return f"mismatch-{self.scene:04d}-{self.camera}-{self.frames[0]:04d}-{self.frames[-1]:04d}"


def label_paths(root_path: Path, scene_id: int, object_id: int) -> tuple[Path, Path]:
    """grasp_label/XXX_labels.npz and collision_label/scene_XXXX/collision_labels.npz (graspnet.md §a.1)."""
    return (
        root_path / "grasp_label" / f"{object_id:03d}_labels.npz",
        root_path / "collision_label" / f"scene_{scene_id:04d}" / "collision_labels.npz",
    )


def _npz_keys(path: Path) -> set[str]:
    with np.load(str(path), allow_pickle=False) as npz:
        return set(npz.files)


def _usable_objects(root, scene, scene_id: int) -> tuple[list[tuple[int, int]], list[dict]]:
    """(position, object id) of objects with both label files, and the skipped ones with their reason."""
    root_path = Path(root.path)
    objects, skipped = [], []
    coll_keys = None
    for pos, oid in enumerate(scene.object_ids):
        label_path, coll_path = label_paths(root_path, scene_id, oid)
        reason = None
        if not label_path.is_file():
            reason = f"grasp label file {label_path} not found"
        elif not coll_path.is_file():
            reason = f"collision label file {coll_path} not found"
        else:
            if coll_keys is None:
                try:
                    coll_keys = _npz_keys(coll_path)
                except Exception as exc:
                    raise GraspNetFormatError(coll_path, f"unreadable .npz file: {exc}") from exc
            if f"arr_{pos}" not in coll_keys:
                reason = f"{coll_path} has no array arr_{pos} for object {oid} (position {pos})"
        if reason is None:
            objects.append((pos, oid))
        else:
            skipped.append({"scene": scene_id, "object_id": int(oid), "reason": reason})
    return objects, skipped


def _relabel_columns(grasps: GraspArray, scene_model, task: MismatchTask, gripper, part_names) -> dict:
    """Relabel grasps in chunks of config.chunk; the recomputed columns of the table."""
    from gtg_data.labels import LabelConfig, relabel

    label_config = task.label_config if task.label_config is not None else LabelConfig()
    arr = grasps.array  # widths are clipped by relabel (LabelConfig.max_width, evaluator §c.1 step 1)
    keys = ("score", "cls", "mu_min", "collision", "empty", "object_id", "part")
    out = {k: [] for k in keys}
    for start in range(0, len(arr), task.config.chunk):
        res = relabel(GraspArray(arr[start : start + task.config.chunk]), scene_model, label_config, gripper=gripper)
        for k in keys:
            out[k].append(np.asarray(getattr(res, k)))
    cols = {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}
    part = cols["part"].astype(np.int64)
    names = np.array([NO_PART, *part_names], dtype=object)
    return {
        "cls": cols["cls"].astype(np.int8),
        "score": cols["score"].astype(np.float32),
        "mu_min": cols["mu_min"].astype(np.float32),
        "collision": cols["collision"].astype(bool),
        "empty": cols["empty"].astype(bool),
        "part": names[part + 1],
        "part_index": part.astype(np.int8),
        "assigned_object": cols["object_id"].astype(np.int32),
    }


def run_unit(task: MismatchTask) -> MismatchStats:
    """Sample, expand and relabel one unit; writes its part file and returns its counts."""
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import LabelConfig, SceneModel

    t0 = time.perf_counter()
    cfg = task.config
    stats = MismatchStats(config=cfg)
    root = GraspNetRoot(task.root)
    scene = root.scene(task.scene)
    cam = scene.camera(task.camera)
    gripper = task.gripper
    part_names = tuple(gripper.part_names)
    label_config = task.label_config if task.label_config is not None else LabelConfig()
    voxel = label_config.voxel_size
    model_cache: dict = {}  # voxelised points and meshes shared by the frames of the unit
    frames = []
    for fid in task.frames:
        frame = cam.frame(int(fid))
        frames.append((int(fid), frame, SceneModel.from_frame(frame, root, voxel_size=voxel, cache=model_cache)))

    objects, skipped = _usable_objects(root, scene, task.scene)
    stats.skipped.extend(skipped)
    counts = np.zeros((len(objects), 2), np.int64)
    for i, (pos, oid) in enumerate(objects):  # pass 1: strata sizes, one object at a time
        label_path, coll_path = label_paths(Path(root.path), task.scene, oid)
        scores = root.grasp_label(oid).scores
        collision = np.asarray(scene.collision_label(pos), bool)
        check_score_shapes(scores, collision, label_path=label_path, collision_path=coll_path)
        counts[i] = stratum_counts(scores, collision)
        del scores, collision
    rng = scene_rng(cfg.seed, task.scene)
    quota = allocate(counts, cfg, rng)

    writer = PartWriter(part_path(Path(task.parts_dir), scene=task.scene, camera=task.camera, frames=list(task.frames)))
    try:
        for i, (pos, oid) in enumerate(objects):  # pass 2: draw, expand, relabel, write; then release
            label_path, coll_path = label_paths(Path(root.path), task.scene, oid)
            label = root.grasp_label(oid)
            scores = label.scores
            collision = np.asarray(scene.collision_label(pos), bool)
            num_points = check_score_shapes(scores, collision, label_path=label_path, collision_path=coll_path)
            entries = draw_entries(scores, collision, k_valid=int(quota[i, 0]), k_invalid=int(quota[i, 1]),
                                   rng=rng)
            if len(entries[0]) == 0:
                continue
            points, offsets = label.points, label.offsets
            check_geometry_shapes(points, offsets, num_points=num_points, label_path=label_path)
            grasps_obj = expand_entries(points, offsets, scores, object_id=oid, entries=entries)
            p, v, a, d = entries
            mu = scores[p, v, a, d].astype(np.float32)
            coll = collision[p, v, a, d]
            del scores, collision, points, offsets
            self_coll = np.zeros(len(p), bool)
            if "collision" in _npz_keys(label_path):  # optional object-level key (§a.6)
                self_coll = np.asarray(label.collision, bool)[p, v, a, d]
            del label
            base = {
                "object_id": np.full(len(p), oid, np.int16),
                "point": p,
                "view": v,
                "angle": a,
                "depth": d,
                "width": grasps_obj.widths.copy(),
                "grasp_depth": grasps_obj.depths.copy(),
                "orig_mu": mu,
                "orig_collision": coll,
                "orig_self_collision": self_coll,
                "orig_valid": (mu > 0) & ~coll,
                "orig_valid_thresh": (mu > 0) & (mu <= cfg.fric_thresh) & ~coll,
                "orig_score": original_score(mu, coll),
            }
            for fid, frame, scene_model in frames:
                pose = frame.object_poses.get(int(oid))
                if pose is None:
                    stats.skipped.append(
                        {"scene": task.scene, "object_id": int(oid), "camera": task.camera, "frame": fid,
                         "reason": f"object {oid} has no pose in frame {fid}"}
                    )
                    continue
                grasps_cam = grasps_obj.transformed(pose)
                recomputed = _relabel_columns(grasps_cam, scene_model, task, gripper, part_names)
                agreement = classify_rows(base, recomputed, grasps_obj=grasps_obj, grasps_cam=grasps_cam,
                                          scene=scene_model, object_id=int(oid), gripper=gripper,
                                          label_config=label_config, config=cfg)
                columns = {
                    "scene": np.full(len(p), task.scene, np.int16),
                    "camera": np.full(len(p), task.camera, dtype=object),
                    "frame": np.full(len(p), fid, np.int16),
                    **base,
                    **recomputed,
                    "agreement": np.asarray(AGREEMENT_NAMES, dtype=object)[agreement],
                }
                writer.write(columns)
                stats.update(task.camera, columns)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    stats.units = 1
    stats.seconds = time.perf_counter() - t0
    log.debug("%s: %d rows in %.2fs", task.key, stats.rows, stats.seconds)
    return stats
