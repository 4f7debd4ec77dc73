"""Does a recomputed label reproduce the dense label? One class per row, in the dense label's own terms.

A GraspNet dense label says: scene-collided or not (collision_label), and the smallest friction on its grid
0.1..1.0 at which the grasp is force closure, -1 beyond it (graspnet.md §d.1). The recomputation says:
collided or empty (either is -1 in the evaluator), and the exact mu_min. Each row gets one of:

- `agree`: the same collision verdict and, for a clean grasp, the same mu bin on the label grid.
- `beyond_label_grid`: clean in both, the label -1 (no force closure up to the grid's 1.0) and the
  recomputation force closure only between the label grid's end and mu_max (1.2, the evaluator's last
  friction): the dense format cannot write such a grasp other than -1, so this is not a disagreement.
- `float32_contact`: the collision verdicts agree, the mu bins differ, and the same contact search on the grasp
  in the object frame (the dense label's own frame: no float32 camera round trip, which moves the contact
  line by about one float32 ulp of the camera-frame coordinates) gives the label's bin. Both answers are the
  contact model's answer for grasps ~1e-8 m apart (a contact search that flips there).
- `frame_dependent`: the collision verdicts differ, and the verdict depends on what changes between frames
  of a static scene (collision_bounds): the scene points, within `pose_tolerance`, and the evaluator's
  workspace box (AABB + margin in each frame's camera axes, which always holds the points within the margin
  of the object). The gripper boxes grown by the tolerance with every scene point counted, and the inner
  region shrunk with only the always-counted points in it, give "collided or empty"; the reverse gives
  "clean" (relabel's verdict is one of the two; only the other test is run). GraspNet's annotations
  round every pose to 4 decimals (graspnet.md §a.4), so scene points and grasps of another frame sit up to
  that far from where the labels saw them. The mu bin must agree too (camera- or object-frame search), unless the grasp is
  recomputed empty (no mu then).
- `disagree`: everything else; the only class that is a real difference of the two labellings.

The two boundary tests run only on the rows that do not already agree (one more point test, or one contact
search, per such row), so their cost follows the disagreements.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gtg_data.label_classes import CLASS_FEASIBLE

AGREEMENT_NAMES = ("agree", "beyond_label_grid", "float32_contact", "frame_dependent", "disagree")
AGREE, BEYOND_GRID, FLOAT32_CONTACT, FRAME_DEPENDENT, DISAGREE = range(len(AGREEMENT_NAMES))
MU_ATOL = 1e-6  # label mu values are float32 grid values: equal bins within this


def label_bins(mu: np.ndarray, grid) -> np.ndarray:
    """A recomputed exact mu_min written as a dense label: smallest grid value >= mu_min, -1 beyond the grid."""
    # imported here: gtg_data.labels is heavy and the CLI parser imports this module (through analysis.stats)
    from gtg_data.labels.contacts import quantize_mu

    return quantize_mu(np.asarray(mu, np.float64), grid)


def agreement_classes(orig_mu, orig_collision, *, cls, collision, empty, mu_min, same_object, label_grid,
                      bad_bounds=None, object_frame_mu=None) -> np.ndarray:
    """(N,) int8 index into AGREEMENT_NAMES for N rows of the mismatch table.

    same_object: the relabeller assigned the grasp to the dense label's own object (a float32_contact needs
    it: the object-frame search runs on that object). bad_bounds(idx) -> (possible, certain): the collided-or-
    empty verdict of rows idx with the gripper grown / shrunk by the pose tolerance (None: no frame_dependent
    class). object_frame_mu(idx) -> mu_min of rows idx searched in the object frame (None: no float32_contact).
    """
    orig_mu = np.asarray(orig_mu, np.float64)
    orig_coll = np.asarray(orig_collision, bool)
    bad = np.asarray(collision, bool) | np.asarray(empty, bool)
    orig_bin = np.where(orig_mu > 0, orig_mu, -1.0)
    rec_bin = label_bins(mu_min, label_grid)
    clean = ~orig_coll & ~bad
    same_bin = np.abs(rec_bin - orig_bin) < MU_ATOL
    out = np.full(len(orig_mu), DISAGREE, np.int8)
    agree = (orig_coll == bad) & (bad | same_bin)
    out[agree] = AGREE
    out[agree & clean & (orig_bin < 0) & (np.asarray(cls) == CLASS_FEASIBLE)] = BEYOND_GRID
    same_object = np.asarray(same_object, bool)
    mu_obj_ok = np.zeros(len(orig_mu), bool)
    if object_frame_mu is not None:
        idx = np.nonzero(~same_bin & ~np.asarray(empty, bool) & same_object & ~agree)[0]  # rows with a mu
        if len(idx):
            mu_obj_ok[idx] = np.abs(label_bins(object_frame_mu(idx), label_grid) - orig_bin[idx]) < MU_ATOL
    out[clean & ~same_bin & mu_obj_ok] = FLOAT32_CONTACT
    if bad_bounds is not None:
        idx = np.nonzero(orig_coll != bad)[0]
        if len(idx):
            possible, certain = bad_bounds(idx)
            undecided = np.asarray(possible, bool) & ~np.asarray(certain, bool)
            mu_ok = orig_coll[idx] | np.asarray(empty, bool)[idx] | same_bin[idx] | mu_obj_ok[idx]
            out[idx[undecided & mu_ok]] = FRAME_DEPENDENT
    return out


def resized_gripper(gripper, delta: float, *, inner_delta: float | None = None):
    """The gripper with every collision box grown by `delta` on each face (negative: shrunk), the inner region
    by `inner_delta` (default `delta`) and the evaluator's workspace box by `delta`."""

    def grow(box, d):
        coef = box.coef.copy()
        coef[0::2, 0] -= d  # x_min, y_min, z_min
        coef[1::2, 0] += d  # x_max, y_max, z_max
        return dataclasses.replace(box, coef=coef)

    d_in = delta if inner_delta is None else inner_delta
    return dataclasses.replace(gripper, boxes=tuple(grow(b, delta) for b in gripper.boxes),
                               inner=grow(gripper.inner, d_in),
                               workspace_margin=max(gripper.workspace_margin + delta, 0.0))


class _PointSet:
    """Scene points (and their owners) for labels.physics.collision_and_empty under the "reach" rule."""

    def __init__(self, points: np.ndarray, owner: np.ndarray):
        self._points, self._owner = points, owner

    def __len__(self) -> int:
        return 1

    def scene_points(self):
        return self._points, self._owner

    def object_aabbs(self):
        return np.zeros((1, 2, 3))


def _view_independent_points(scene, k: int, margin: float):
    """The scene points within `margin` (Euclidean) of object k's points: inside object k's workspace box
    (its AABB grown by margin) whatever the camera's axes, i.e. in every frame of the scene."""
    from scipy.spatial import cKDTree

    pts, owner = scene.scene_points()
    dist, _ = cKDTree(scene.object_points[k]).query(pts, k=1, distance_upper_bound=margin)
    keep = dist < margin
    return _PointSet(pts[keep], owner[keep])


def collision_bounds(grasps, scene, gripper, object_index, *, bad, tolerance: float, empty_points: str = "all",
                     chunk: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """(possible, certain): "collided or empty" in some / in every frame of the static scene, given `bad`,
    relabel's verdict in this frame. Two things move between frames: the scene points, by up to `tolerance`
    (GraspNet's rounded poses), and the evaluator's workspace box (object AABB + margin, axis-aligned in each
    frame's camera), which always holds the points within `margin` of the object and at most all points.
    The evaluator's point test (labels.physics.collision_and_empty) gives the bound relabel's verdict leaves
    open: for a bad grasp whether it is still bad with the boxes shrunk and only the always-counted points
    colliding, the inner region grown and all points counted in it; for a clean grasp the reverse.
    grasps: camera frame, widths clipped as relabel clips them; object_index: the scene index relabel assigned.
    """
    from gtg_data.labels.physics import collision_and_empty

    bad = np.asarray(bad, bool)
    object_index = np.asarray(object_index, np.int64)
    possible, certain = bad.copy(), bad.copy()
    aabb = gripper.workspace_rule == "object_aabb"
    reach = dataclasses.replace(gripper, workspace_rule="reach")
    for k in np.unique(object_index):
        if k < 0:
            continue
        # within margin - tolerance of the object here: within margin of it in any frame
        every = (_view_independent_points(scene, int(k), max(gripper.workspace_margin - tolerance, 0.0))
                 if aabb else scene)
        for sel, delta, out in ((np.nonzero(bad & (object_index == k))[0], -tolerance, certain),
                                (np.nonzero(~bad & (object_index == k))[0], tolerance, possible)):
            if len(sel) == 0:
                continue
            grip = resized_gripper(reach, delta, inner_delta=-delta)
            kk = object_index[sel]
            # still bad (delta < 0): collisions with the always-counted points only, inner points from all;
            # can become bad (delta > 0): collisions with all points, inner points from the always-counted
            col_pts, inner_pts = (every, scene) if delta < 0 else (scene, every)
            col, _, _ = collision_and_empty(grasps[sel], col_pts, grip, kk, empty_points=empty_points, chunk=chunk)
            _, emp, _ = collision_and_empty(grasps[sel], inner_pts, grip, kk, empty_points=empty_points,
                                            chunk=chunk)
            out[sel] = col | emp
    return possible, certain


def object_frame_friction(grasps_obj, scene, index: int, label_config) -> np.ndarray:
    """mu_min of grasps given in the object frame of scene object `index`, with relabel's contact model and
    options (widths clipped to max_width, contact line at the fingertips) but no camera-frame round trip."""
    from gtg_data.labels.contacts import cast_jaws, min_friction
    from gtg_data.labels.relabel import clip_widths

    g = clip_widths(grasps_obj, label_config.max_width)
    R, t = g.rotations.astype(np.float64), g.translations.astype(np.float64)
    off = g.depths.astype(np.float64) if label_config.contact_at_fingertip else np.zeros(len(g))
    centers = t + off[:, None] * R[:, :, 0]
    w = g.widths.astype(np.float64)
    if label_config.contacts == "mesh":
        geom = scene.raycaster(index)
        if geom is None:
            return np.full(len(g), np.inf)
        return min_friction(cast_jaws(geom, centers, R[:, :, 1], w))
    from gtg_data.labels.sdf_contacts import sdf_jaws

    field = scene.sdf_field(index, label_config.sdf)
    if field is None:
        return np.full(len(g), np.inf)
    return min_friction(sdf_jaws(field, centers, R[:, :, 1], w))


def classify_rows(base: dict, recomputed: dict, *, grasps_obj, grasps_cam, scene, object_id: int, gripper,
                  label_config, config) -> np.ndarray:
    """The agreement class (AGREEMENT_NAMES index) of one object's rows in one frame of the mismatch analysis.

    base / recomputed: the table columns (orig_mu, orig_collision / cls, collision, empty, mu_min,
    assigned_object); grasps_obj: the rows' grasps in the object frame (the dense label's expansion);
    grasps_cam: the same grasps in the frame's camera frame, as relabelled.
    """
    from gtg_data.labels.relabel import clip_widths

    index = scene.index_of(int(object_id))
    assigned = np.asarray(recomputed["assigned_object"], np.int64)

    def bounds(idx):
        g = clip_widths(grasps_cam[idx], label_config.max_width)
        bad = np.asarray(recomputed["collision"], bool)[idx] | np.asarray(recomputed["empty"], bool)[idx]
        return collision_bounds(g, scene, gripper, scene.indices_of(assigned[idx]), bad=bad, tolerance=config.pose_tolerance,
                                empty_points=label_config.empty_points, chunk=label_config.chunk)

    def obj_mu(idx):
        return object_frame_friction(grasps_obj[idx], scene, index, label_config)

    use_bounds = config.pose_tolerance > 0 and label_config.collision_mode == "points"
    return agreement_classes(base["orig_mu"], base["orig_collision"], cls=recomputed["cls"],
                             collision=recomputed["collision"], empty=recomputed["empty"],
                             mu_min=recomputed["mu_min"], same_object=assigned == int(object_id),
                             label_grid=config.label_mu_grid, bad_bounds=bounds if use_bounds else None,
                             object_frame_mu=obj_mu)
