"""GraspNet-format dense grasp labels for synthesized roots (graspnet.md §a.6, §a.7, §b.3, §b.4, §d.1).

grasp_label/XXX_labels.npz per object of models/: points (Np,3) surface points, offsets (Np,300,12,4,3)
[angle, depth, width], collision (Np,300,12,4) object self-collision with the gripper, scores (Np,300,12,4)
the smallest friction coefficient on GraspNet's 0.1..1.0 grid at which the grasp is force closure (-1 none).
collision_label/scene_XXXX/collision_labels.npz: arr_i per object in object_id_list order, True = the grasp
collides with the table, another object or the object itself in that scene, or is empty there (self-collision
included because graspnetAPI's loadGrasp and the baseline read only this mask).

Both follow the relabeller's model, so relabelling the labels with the same gripper reproduces them: force
closure from the evaluator's SDF contact search (labels.sdf_contacts, on the object's textured.sdf) on the
grasps as `dense_to_grasps` expands them; the scene mask from the evaluator's point test (collision_and_empty:
voxelised objects, the 8 mm table lattice, the object's workspace box, the empty rule) in frame 0's camera.

Width per grasp: the jaw opening needed, 2 * max |y| of the object's voxelised points inside the finger
slab (the gripper's inner x/z range at that depth) plus `width_margin`, clipped to `max_width`; a slab with
no object point gets max_width.
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from gtg_data.geometry import invert_transform, voxel_downsample_mean
from gtg_data.grasp import GraspArray
from gtg_data.graspnet.approach_views import (
    NUM_ANGLES,
    NUM_DEPTHS,
    NUM_VIEWS,
    dense_to_grasps,
    fibonacci_views,
    label_angles,
    label_depths,
    viewpoint_to_matrix,
)
from gtg_data.labels.contacts import cast_jaws, min_friction, quantize_mu
from gtg_data.labels.gripper import Gripper, load_gripper
from gtg_data.labels.sdf_contacts import SdfContactConfig, sdf_jaws
from gtg_data.open3d_import import load_open3d
from gtg_data.progress import progress

log = logging.getLogger(__name__)


def _label_grid() -> tuple[float, ...]:
    return tuple(round(0.1 * i, 1) for i in range(1, 11))


@dataclass(frozen=True, kw_only=True)
class DenseLabelConfig:
    """Numbers of the dense-label writer."""

    mu_grid: tuple[float, ...] = field(default_factory=_label_grid)  # GraspNet's label grid 0.1..1.0 (§d.1)
    voxel_size: float = 0.008  # model points voxelised as the evaluator does (§c.1)
    width_margin: float = 0.01  # jaw clearance added to the object extent along the closing axis (metres)
    max_width: float = 0.1  # widths clipped here (the baseline treats > 0.1 as invalid, §a.6)
    height: float = 0.02  # grasp height written/used (GraspNet's fixed 0.02, §b.1)
    camera: str = "kinect"  # camera whose frame-0 poses place the objects for collision_labels
    chunk: int = 512  # grasps per block in the scene-collision point test
    contacts: str = "sdf"  # force-closure contacts: "sdf" (the evaluator's, as relabel) or "mesh" (ray casting)
    sdf: SdfContactConfig = field(default_factory=SdfContactConfig)  # the SDF search (relabel's default)

    def __post_init__(self):
        if self.contacts not in ("sdf", "mesh"):
            raise ValueError(f"DenseLabelConfig.contacts must be 'sdf' or 'mesh', got {self.contacts!r}")
        object.__setattr__(self, "mu_grid", tuple(float(x) for x in self.mu_grid))
        if any(m <= 0 for m in self.mu_grid) or list(self.mu_grid) != sorted(self.mu_grid):
            raise ValueError(f"DenseLabelConfig.mu_grid must be increasing positive values, got {self.mu_grid}")
        if not 0 < self.max_width or self.width_margin < 0:
            raise ValueError("DenseLabelConfig: max_width must be > 0 and width_margin >= 0")


def _frames() -> tuple[np.ndarray, np.ndarray]:
    """Object-frame rotations of the 300 x 12 (view, angle) pairs, (3600,3,3), and their angles (3600,)."""
    views = fibonacci_views()
    ang = label_angles()
    v = np.repeat(np.arange(NUM_VIEWS), NUM_ANGLES)
    a = np.tile(ang, NUM_VIEWS)
    return viewpoint_to_matrix(-views[v], a).astype(np.float64), a


def sample_label_points(mesh: trimesh.Trimesh, n: int, seed: int) -> np.ndarray:
    """n seeded surface points of the mesh (object frame), the grasp points of the labels."""
    pts, _ = trimesh.sample.sample_surface(mesh, int(n), seed=seed)
    return np.asarray(pts, np.float64)



def _pair_hits(qc: np.ndarray, b: np.ndarray, f_idx: np.ndarray, gripper: Gripper, closed: np.ndarray,
               D: int) -> np.ndarray:
    """(K, D) bool: candidate pair k (point qc[k] in frame f_idx[k]) lies in a collision box at depth bin j.

    Bound comparisons shared by several boxes or depth bins (same coefficients) are computed once.
    """
    nb = len(gripper.boxes)
    hit = np.zeros((len(f_idx), D), bool)
    cache: dict = {}
    for j in range(D):
        for bi in range(nb):
            m = None
            for col in range(6):
                coef = gripper.boxes[bi].coef[col]
                key = (None if not coef[1:].any() else j, tuple(coef), col, bool(closed[bi, col]))
                if key not in cache:
                    v, bound = qc[:, col // 2], b[f_idx, j, bi, col]
                    if col % 2 == 0:
                        cache[key] = (v >= bound) if closed[bi, col] else (v > bound)
                    else:
                        cache[key] = (v <= bound) if closed[bi, col] else (v < bound)
                m = cache[key] if m is None else (m & cache[key])
            hit[:, j] |= m
    return hit


def object_dense_labels(mesh: trimesh.Trimesh, model_points: np.ndarray, num_points: int, *, gripper: Gripper,
                        seed: int = 0, config: DenseLabelConfig = DenseLabelConfig(), raycaster=None,
                        sdf=None) -> dict:
    """Dense labels of one object in its own frame: dict(points, offsets, collision, scores).

    sdf: the object's SdfGrid for contacts="sdf" (None: built from the mesh, as relabel does without a file)."""
    if config.contacts == "sdf":
        from gtg_data.graspnet.sdf import mesh_sdf
        from gtg_data.labels.sdf_contacts import SdfField

        field_ = SdfField(sdf if sdf is not None else mesh_sdf(mesh), config.sdf)
    elif raycaster is None:
        o3d = load_open3d()

        raycaster = o3d.t.geometry.RaycastingScene()
        raycaster.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                                o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    vox = voxel_downsample_mean(np.asarray(model_points, np.float64), config.voxel_size).astype(np.float32)
    # the points as the label file stores them (float32): every test below sees what a reader will expand
    pts = sample_label_points(mesh, num_points, seed).astype(np.float32).astype(np.float64)
    Rf, angles = _frames()
    F, D = len(Rf), NUM_DEPTHS
    depths = label_depths()
    dd = np.broadcast_to(depths, (F, D)).ravel()
    hh = np.full(F * D, config.height)
    # x/z range of the inner region (independent of w for the shipped grippers) and the reach of any box
    inner_b = gripper.inner.bounds(np.full(D, config.max_width), depths, np.full(D, config.height))  # (D, 6)
    reach = float(gripper.reach([config.max_width], [depths.max()], [config.height])[0])
    nb = len(gripper.boxes)
    closed = gripper.closed_flags()
    same_xz = np.allclose(inner_b[:, [0, 4, 5]], inner_b[0, [0, 4, 5]])  # only x_max (= depth) varies
    # q = R^T (m - p) as three products with contiguous (M, F) results (x approach, y closing, z height)
    Rx, Ry, Rz = (np.ascontiguousarray(Rf[:, :, k].T).astype(np.float32) for k in range(3))
    widths = np.empty((len(pts), F, D), np.float32)
    collision = np.zeros((len(pts), F, D), bool)
    for i, p in enumerate(pts):  # one label point at a time: its 14,400 grasps are vectorised
        near = vox[np.linalg.norm(vox - p, axis=1) <= reach]
        if len(near) == 0:
            widths[i] = config.max_width
            continue
        dlt = near - p.astype(np.float32)
        # einsum, not BLAS: a (M,3)x(3,F) product gains nothing from threads and suffers from oversubscription
        qx, qy, qz = (np.einsum("mi,if->mf", dlt, Rk) for Rk in (Rx, Ry, Rz))
        ay = np.abs(qy)
        base = (qx > inner_b[0, 0]) & (qz > inner_b[0, 4]) & (qz < inner_b[0, 5]) if same_xz else None
        for j in range(D):
            ib = inner_b[j]
            if same_xz:  # only the far x bound (the depth) changes between the depth bins
                slab = base & (qx < ib[1])
            else:
                slab = (qx > ib[0]) & (qx < ib[1]) & (qz > ib[4]) & (qz < ib[5])
            ymax = np.where(slab, ay, np.float32(-1)).max(axis=0)
            widths[i, :, j] = np.where(ymax >= 0, np.minimum(2 * ymax + config.width_margin, config.max_width),
                                       config.max_width)
        b = gripper.all_bounds(widths[i].ravel(), dd, hh).reshape(F, D, nb + 1, 6).astype(np.float32)
        env_lo = b[..., :nb, 0::2].min(axis=(1, 2))  # (F, 3) envelope of all boxes over the depths
        env_hi = b[..., :nb, 1::2].max(axis=(1, 2))
        cand = ((qx >= env_lo[:, 0]) & (qx <= env_hi[:, 0]) & (qz >= env_lo[:, 2]) & (qz <= env_hi[:, 2])
                & (qy >= env_lo[:, 1]) & (qy <= env_hi[:, 1]))  # (M, F)
        m_idx, f_idx = np.nonzero(cand)
        if len(f_idx) == 0:
            continue
        qc = np.stack([qx[m_idx, f_idx], qy[m_idx, f_idx], qz[m_idx, f_idx]], axis=1)  # (K, 3)
        hit = _pair_hits(qc, b, f_idx, gripper, closed, D)
        kk, jj = np.nonzero(hit)
        collision[i, f_idx[kk], jj] = True
    n = len(pts)
    offsets = np.empty((n, NUM_VIEWS, NUM_ANGLES, D, 3), np.float32)
    offsets[..., 0] = angles.reshape(NUM_VIEWS, NUM_ANGLES)[None, :, :, None]
    offsets[..., 1] = depths[None, None, None, :]
    offsets[..., 2] = widths.reshape(n, NUM_VIEWS, NUM_ANGLES, D)
    if config.contacts == "sdf":  # the grasps exactly as a reader expands them, the contact line as relabel does
        mu = np.empty(n * F * D)
        per = F * D
        for i in range(n):
            g = expand_object_grasps(pts, offsets, np.eye(4), [i])
            R = g.rotations.astype(np.float64)
            centers = g.translations.astype(np.float64) + g.depths.astype(np.float64)[:, None] * R[:, :, 0]
            mu[i * per:(i + 1) * per] = min_friction(sdf_jaws(field_, centers, R[:, :, 1],
                                                              g.widths.astype(np.float64)))
    else:
        axes = np.broadcast_to(Rf[None, :, None, :, 1], (n, F, D, 3)).reshape(-1, 3)
        centers = (pts[:, None, None, :] + depths[None, None, :, None] * Rf[None, :, None, :, 0]).reshape(-1, 3)
        mu = min_friction(cast_jaws(raycaster, centers, axes, widths.reshape(-1).astype(np.float64)))
    scores = quantize_mu(mu, config.mu_grid).reshape(n, NUM_VIEWS, NUM_ANGLES, D).astype(np.float32)
    return {
        "points": pts.astype(np.float32),
        "offsets": offsets,
        "collision": collision.reshape(n, NUM_VIEWS, NUM_ANGLES, D),
        "scores": scores,
    }


def expand_object_grasps(points: np.ndarray, offsets: np.ndarray, pose: np.ndarray, point_idx) -> GraspArray:
    """Every (view, angle, depth) grasp of the given label points, in the frame of `pose` (dense_to_grasps)."""
    p, v, a, d = np.meshgrid(np.asarray(point_idx, np.int64), np.arange(NUM_VIEWS), np.arange(NUM_ANGLES),
                             np.arange(NUM_DEPTHS), indexing="ij")
    zeros = np.zeros(offsets.shape[:4], np.float32)
    return GraspArray(dense_to_grasps(np.asarray(points, np.float32), offsets, zeros, pose=pose, point_idx=p.ravel(), view_idx=v.ravel(),
                                      angle_idx=a.ravel(), depth_idx=d.ravel(), object_id=-1, views=_VIEWS))


_VIEWS = fibonacci_views()


def scene_collision_labels(labels: list[dict], poses: list[np.ndarray], model_points: list[np.ndarray], *,
                           camera_to_table: np.ndarray | None, gripper: Gripper,
                           config: DenseLabelConfig = DenseLabelConfig()) -> list[np.ndarray]:
    """arr_i per object: (Np,300,12,4) True where the grasp hits the table, another object or itself, or is empty.

    The relabeller's test (collision_and_empty on a SceneModel of the scene: voxelised object points, the
    evaluator's table lattice, object i's workspace box) on the grasps as a reader expands them into the
    camera frame. labels: each object's dense labels (object frame); poses: T_cam<-obj; model_points: each
    object's model points (object frame, voxelised here at config.voxel_size); camera_to_table: T_table<-cam.
    The object's own self-collision flag (labels' `collision`) is folded in: graspnetAPI's loadGrasp and the
    baseline read only this mask, never the per-object key (graspnet.md §d.2).
    """
    from gtg_data.labels.physics import collision_and_empty
    from gtg_data.labels.relabel import clip_widths
    from gtg_data.labels.scene import SceneModel

    table = None if camera_to_table is None else invert_transform(np.asarray(camera_to_table, np.float64))
    scene = SceneModel(list(range(len(poses))), poses, model_points, table_to_camera=table,
                       voxel_size=config.voxel_size)
    out = []
    for i, (lab, T) in enumerate(zip(labels, poses)):
        n = len(lab["points"])
        hit = np.asarray(lab["collision"], bool).reshape(-1).copy()
        per = NUM_VIEWS * NUM_ANGLES * NUM_DEPTHS
        for s0 in range(n):
            # expanded in the object frame and moved out as the mismatch analysis does; widths clipped as relabel
            g = clip_widths(expand_object_grasps(lab["points"], np.asarray(lab["offsets"]), np.eye(4), [s0])
                            .transformed(T), config.max_width)
            block = hit[s0 * per:(s0 + 1) * per]
            todo = np.nonzero(~block)[0]  # self-colliding grasps are already True
            col, emp, _ = collision_and_empty(g[todo], scene, gripper, np.full(len(todo), i, np.int64),
                                              chunk=config.chunk)
            block[todo] = col | emp
        out.append(hit.reshape(n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS))
    return out


def _atomic_savez(path: Path, arrays: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp.npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_dense_labels(root, scene_ids, *, points_per_object: int = 64, gripper: str | Gripper = "evaluator",
                       seed: int = 0, config: DenseLabelConfig = DenseLabelConfig(),
                       overwrite: bool = False) -> list[Path]:
    """Write grasp_label/XXX_labels.npz for every model of `root` and collision_label/ for `scene_ids`.

    Deterministic for a seed (object o uses seed + o); existing label files are kept unless overwrite=True,
    so reruns are idempotent. Files are written to a temporary name and renamed into place.
    """
    from gtg_data.graspnet import GraspNetRoot

    if int(points_per_object) < 1:
        raise ValueError(f"points_per_object must be >= 1, got {points_per_object}")
    groot = root if isinstance(root, GraspNetRoot) else GraspNetRoot(root)
    grip = load_gripper(gripper)
    written: list[Path] = []
    labels: dict[int, dict] = {}
    for oid in progress(groot.model_ids, desc="dense labels", unit="object"):
        path = groot.path / "grasp_label" / f"{oid:03d}_labels.npz"
        if path.is_file() and not overwrite:
            continue
        model = groot.model(oid)
        sdf = model.sdf if (config.contacts == "sdf" and model.sdf_path.is_file()) else None
        lab = object_dense_labels(model.mesh, model.points, points_per_object, gripper=grip, seed=seed + oid, config=config,
                                  sdf=sdf)
        _atomic_savez(path, lab)
        labels[oid] = lab
        written.append(path)
    for sid in scene_ids:
        path = groot.path / "collision_label" / f"scene_{int(sid):04d}" / "collision_labels.npz"
        if path.is_file() and not overwrite:
            continue
        scene = groot.scene(sid)
        cam = scene.camera(config.camera) if config.camera in scene.cameras else scene.camera(scene.cameras[0])
        frame = cam.frame(cam.frame_ids[0])
        ids = scene.object_ids
        labs, poses, opts = [], [], []
        for oid in ids:
            if oid not in labels:
                g = groot.grasp_label(oid)
                labels[oid] = {"points": g.points, "offsets": np.asarray(g.offsets), "collision": g.collision}
            labs.append(labels[oid])
            poses.append(np.asarray(frame.object_poses[oid], np.float64))
            opts.append(np.asarray(groot.model(oid).points, np.float64))
        camera_to_table = np.asarray(frame.camera_pose_table, np.float64)  # T_table<-cam
        masks = scene_collision_labels(labs, poses, opts, camera_to_table=camera_to_table, gripper=grip, config=config)
        _atomic_savez(path, {f"arr_{i}": m for i, m in enumerate(masks)})
        written.append(path)
    return written
