"""The stage functions one unit runs through: load -> candidates -> labels -> graphs.

Each is a thin call into its package (graspnet, candidates, labels, graphs). They are grouped in
`StageFunctions` so the runner can be given other implementations (tests inject faults this way); every
function must be importable by the workers (module-level functions, picklable by reference).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gtg_data.errors import GraspNetFormatError


def _root(path: str):
    """A fresh GraspNetRoot per task: its model cache is unbounded, so it must not outlive the task on a
    long-lived worker (the bounded _MODEL_CACHE below keeps the voxelised models across units instead)."""
    from gtg_data.graspnet import GraspNetRoot

    return GraspNetRoot(path)


def load_frame(root: str, scene: int, camera: str, frame: int):
    """The Frame of one unit; GraspNetFormatError when a file is missing/corrupt or no depth is valid."""
    fr = _root(root).scene(scene).camera(camera).frame(frame)
    fr.check_objects()  # meta, annotation XML and object_id_list.txt name the same objects
    depth = fr.depth
    mask = fr.workspace_mask
    # 65535 is the uint16 ceiling: a sensor reading out of range, never a depth (an all-65535 image would
    # otherwise give an empty cloud after the workspace crop and commit an empty unit)
    valid = np.isfinite(depth) & (depth > 0) & (fr.depth_raw != np.iinfo(np.uint16).max) & mask
    if not valid.any():
        raise GraspNetFormatError(
            f"{root}/scenes/scene_{scene:04d}/{camera}/depth/{frame:04d}.png",
            "no valid depth inside the workspace mask (every pixel is 0, 65535 (out of range) or masked out)",
        )
    return fr


def make_candidates(frame, cfg, seed: int):
    """Dual-cloud GPG + NMS on the frame's depth (paper sub:m1) -> CandidateSet."""
    from gtg_data.candidates import dual_cloud_candidates

    table = None
    if cfg.candidates.gpg.sample_on == "objects" and frame.scene_id is not None:
        table = frame.camera_pose_table  # the dataset's table pose (lone frames: the plane is fitted)
    return dual_cloud_candidates(frame.depth, frame.intrinsics, frame.workspace_mask, config=cfg.candidates, seed=seed,
                                 table_pose=table)


_MODEL_CACHE: dict = {}  # per worker process: (root, object id, voxel) -> voxelised points and mesh
_MODEL_CACHE_MAX = 48  # objects kept (a GraspNet scene has <= 20 objects); bounds worker memory


def make_labels(grasps, frame, root: str, cfg, gripper=None):
    """Relabel the candidates with the evaluator's collision and force-closure tests -> LabelResult.

    `gripper`: cfg.label.gripper as the driver loaded it (once per run; label_config_hash was computed from it);
    None loads it here."""
    from gtg_data.labels import SceneModel, relabel

    cache = _MODEL_CACHE.setdefault(str(root), {})
    if len(cache) > _MODEL_CACHE_MAX:
        cache.clear()
    scene = SceneModel.from_frame(frame, _root(root), voxel_size=cfg.label.voxel_size, cache=cache)
    return relabel(grasps, scene, cfg.label, gripper=gripper)


def scene_points(frame, cfg) -> np.ndarray:
    """Camera-frame scene cloud the graphs are cut from (load.cloud_mask, then load.cloud_voxel_size)."""
    from gtg_data.geometry import voxel_downsample_mean

    mask = None if cfg.load.cloud_mask == "none" else cfg.load.cloud_mask
    points = np.asarray(frame.point_cloud(mask=mask).points, dtype=np.float32)
    if cfg.load.cloud_voxel_size > 0 and len(points):
        points = voxel_downsample_mean(points, float(cfg.load.cloud_voxel_size))
    return np.ascontiguousarray(points, dtype=np.float32)


def make_graphs(points, grasps, cfg):
    """Inside/outside FPS 70+70 + kNN 5 graphs of every candidate (paper subsec:m2) -> CSRGraphs."""
    from gtg_data.graphs import build_graphs

    return build_graphs(points, grasps, config=cfg.graph)


@dataclass(frozen=True, kw_only=True)
class StageFunctions:
    """The per-unit stage implementations used by the runner (defaults: the real packages)."""

    load: Callable = load_frame  # (root, scene, camera, frame) -> Frame
    candidates: Callable = make_candidates  # (frame, cfg, seed) -> CandidateSet
    labels: Callable = make_labels  # (grasps, frame, root, cfg, gripper) -> LabelResult
    points: Callable = scene_points  # (frame, cfg) -> (P, 3) float32
    graphs: Callable = make_graphs  # (points, grasps, cfg) -> CSRGraphs


DEFAULT_STAGES = StageFunctions()


# What the real stages import on first use (lazily, so that a verb loads only what it uses): a worker takes
# them at start-up instead, with the stages' compiled kernels (gtg_data.jit.load_cached_kernels)
_STAGE_LIBRARIES = ("cv2", "trimesh")  # and Open3D (gtg_data.open3d_import)
_STAGE_KERNEL_MODULES = (
    "gtg_data.geometry",
    "gtg_data.candidates.normals",
    "gtg_data.candidates.ball",
    "gtg_data.candidates.hand_search",
    "gtg_data.graspnet.sdf",
    "gtg_data.labels.collision",
    "gtg_data.labels.sdf_contacts",
    "gtg_data.graphs.kernels",
)


def warm_up(stages: StageFunctions) -> None:
    """Prepare a worker once, before units are handed out, so that its first unit costs what every later one
    does: import the stage modules and the store, and, where the real stages run, the libraries they import
    on first use (OpenCV, Open3D, trimesh, pyarrow's pandas shim: ~1.5 s) and their compiled kernels from
    numba's cache (~0.5 s). The driver reports this under "cluster start"."""
    import dataclasses
    import importlib

    modules = {getattr(stages, f.name).__module__ for f in dataclasses.fields(stages)}
    for name in sorted(modules):
        importlib.import_module(name)
    for name in ("gtg_data.store", "gtg_data.graspnet", "gtg_data.candidates", "gtg_data.labels", "gtg_data.graphs"):
        importlib.import_module(name)
    if __name__ not in modules:
        return  # injected stages only (tests, other implementations): nothing of the real stages to prepare
    for name in _STAGE_LIBRARIES:
        importlib.import_module(name)
    from gtg_data.open3d_import import load_open3d

    load_open3d()
    import pyarrow

    pyarrow.array(np.zeros(1))  # pyarrow's first NumPy conversion imports its pandas shim (~0.2 s of the first write)
    from gtg_data.jit import load_cached_kernels

    load_cached_kernels(_STAGE_KERNEL_MODULES)
