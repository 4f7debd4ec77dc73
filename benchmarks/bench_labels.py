"""Benchmark: relabelling throughput (collision + force closure) and evaluator time per frame.

A 10-object synthesized scene (gtg_data.synth, textured.sdf at GraspNet's 100^3), 10,000 candidate grasps
around the object surfaces. relabel() runs with both contact models ("sdf", the evaluator's, the default;
"mesh", ray casting). The label physics (collision test, SDF contacts) runs through the compiled kernels and
through their NumPy references on the same grasps, checked bitwise identical. The mesh mode is compared against a plain per-grasp loop (kept here as the baseline:
one grasp at a time, workspace crop, box tests, two rays) run in the same process on a subset, and the two
are checked to agree; the sdf mode's speed against the official per-grasp path is measured by
benchmarks/agree_graspnetapi.py. Also printed: the time to build each object's SDF from its mesh (Open3D)
and to read its textured.sdf. Usage: python benchmarks/bench_labels.py [--grasps 10000] [--baseline 500]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from gtg_data.evaluation import evaluate_frame
from gtg_data.grasp import GraspArray
from gtg_data.graspnet import GraspNetRoot
from gtg_data.labels import LabelConfig, SceneModel, load_gripper, relabel
from gtg_data.labels.contacts import quantize_mu
from gtg_data.synth import SynthConfig, synthesize


def make_scene(tmp: Path):
    synthesize(tmp, num_scenes=1, frames=1, seed=0, cameras=("kinect",), noise=False,
               config=SynthConfig(min_objects=10, max_objects=10))
    root = GraspNetRoot(tmp)
    frame = root.scene(0).camera("kinect").frame(0)
    return SceneModel.from_frame(frame, root), root


def sdf_times(scene: SceneModel, root) -> None:
    """Per object: SDF build from the mesh (Open3D, dim 100) and textured.sdf read (parse) times."""
    from gtg_data.graspnet.sdf import read_sdf, sdf_from_mesh

    build, read = [], []
    for i, oid in enumerate(scene.object_ids):
        t0 = time.perf_counter()
        sdf_from_mesh(scene.meshes[i])
        build.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        read_sdf(root.model(int(oid)).sdf_path)
        read.append(time.perf_counter() - t0)
    faces = [len(m.faces) for m in scene.meshes]
    print(f"SDF per object (100^3 cells, {min(faces)}-{max(faces)} faces): build {np.mean(build):.2f} s "
          f"(max {np.max(build):.2f}), read textured.sdf {np.mean(read):.2f} s (max {np.max(read):.2f})")


def make_grasps(scene: SceneModel, n: int, seed: int = 0) -> GraspArray:
    """Grasps near the object surfaces: random rotations, widths 2-10 cm, GraspNet depths."""
    rng = np.random.default_rng(seed)
    pts = np.concatenate(scene.object_points)
    t = pts[rng.integers(0, len(pts), n)] + rng.normal(0, 0.01, (n, 3))
    R = Rotation.random(n, random_state=seed).as_matrix()
    return GraspArray.from_components(R, t, rng.uniform(0.02, 0.1, n), depths=rng.choice([0.01, 0.02, 0.03, 0.04], n),
                                      heights=0.02, scores=rng.random(n))


def baseline_loop(grasps: GraspArray, scene: SceneModel, config: LabelConfig) -> tuple[np.ndarray, np.ndarray]:
    """Straightforward per-grasp labelling (the evaluator's structure, one grasp at a time): (score, collision)."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    grip = load_gripper("evaluator")
    pts, _ = scene.scene_points()
    obj_pts = np.concatenate(scene.object_points)
    owner = np.concatenate([np.full(len(p), i) for i, p in enumerate(scene.object_points)])
    tree = cKDTree(obj_pts)
    aabbs = scene.object_aabbs()
    grid = np.asarray(config.mu_grid)
    scores, coll = np.empty(len(grasps)), np.empty(len(grasps), bool)
    for i in range(len(grasps)):
        R = grasps.rotations[i].astype(np.float64)
        t = grasps.translations[i].astype(np.float64)
        w = min(max(float(grasps.widths[i]), 0.0), 0.1)
        d = float(grasps.depths[i])
        k = owner[tree.query(t)[1]]
        lo, hi = aabbs[k, 0] - 0.05, aabbs[k, 1] + 0.05
        ws = pts[np.all((pts > lo) & (pts < hi), axis=1)]
        q = (ws - t) @ R
        b = grip.all_bounds([w], [d], [0.02])[0]
        closed = grip.closed_flags()
        hits = []
        for bi in range(len(b)):
            m = np.ones(len(q), bool)
            for ax in range(3):
                lo_ok = q[:, ax] >= b[bi, 2 * ax] if closed[bi, 2 * ax] else q[:, ax] > b[bi, 2 * ax]
                hi_ok = q[:, ax] <= b[bi, 2 * ax + 1] if closed[bi, 2 * ax + 1] else q[:, ax] < b[bi, 2 * ax + 1]
                m &= lo_ok & hi_ok
            hits.append(m.sum())
        collided = sum(hits[:-1]) > 0
        empty = hits[-1] < 10
        coll[i] = collided
        if collided or empty:
            scores[i] = -1.0
            continue
        T = scene.poses[k]
        c = (t + d * R[:, 0] - T[:3, 3]) @ T[:3, :3]
        a = R[:, 1] @ T[:3, :3]
        rays = np.array([[*(c - 0.5 * w * a), *a], [*(c + 0.5 * w * a), *(-a)]], np.float32)
        ans = scene.raycaster(int(k)).cast_rays(o3d.core.Tensor(rays))
        th = ans["t_hit"].numpy()
        nrm = ans["primitive_normals"].numpy().astype(np.float64)
        if not (np.all(np.isfinite(th)) and np.all(th <= 0.5 * w)) or w <= 0:
            scores[i] = -0.5
            continue
        p1, p2 = rays[0, :3] + th[0] * rays[0, 3:], rays[1, :3] + th[1] * rays[1, 3:]
        dv = (p2 - p1) / max(np.linalg.norm(p2 - p1), 1e-9)
        alpha = max(np.arccos(min(abs(nrm[0] @ dv), 1.0)), np.arccos(min(abs(nrm[1] @ dv), 1.0)))
        mu_q = quantize_mu(np.array([np.tan(alpha)]), grid)[0]
        scores[i] = -0.5 if mu_q < 0 else (config.mu_max - mu_q) / (config.mu_max - grid[0])
    return scores, coll


KEYS = ("grasps", "relabel_grasps_s", "baseline_grasps_s", "speedup", "identical_scores_pct",
        "identical_collision_pct", "exact_disagree_pct", "evaluator_s_per_frame", "kernel_physics_s",
        "reference_physics_s", "kernel_speedup", "identical_kernel_pct")


def kernels_vs_reference(g: GraspArray, scene: SceneModel) -> dict:
    """The label physics (evaluator collision test + SDF contacts, mu_min) through the compiled kernels and
    through their NumPy references, same grasps, same process: seconds and bitwise identical rows."""
    from gtg_data.labels.physics import assign_objects, collision_and_empty, friction
    from gtg_data.labels.relabel import clip_widths
    from gtg_data.labels.sdf_contacts import SdfContactConfig, SdfField

    grip = load_gripper("evaluator")
    cfg = SdfContactConfig()
    g = clip_widths(g, 0.1)
    ref_scene = SceneModel(scene.object_ids, scene.poses, scene.model_points, meshes=scene.meshes, table_to_camera=scene.table_to_camera,
                           voxel_size=None, sdfs=scene.sdfs)
    for k in range(len(scene)):  # the reference scene's contact fields run the NumPy forms
        ref_scene._fields[(k, cfg)] = SdfField(scene.sdf_grid(k), cfg, compiled=False)
    out, secs = [], []
    for sc, compiled in ((scene, True), (ref_scene, False)):
        t0 = time.perf_counter()
        obj = assign_objects(g.translations, sc)
        col, emp, part = collision_and_empty(g, sc, grip, obj, compiled=compiled)
        mu = friction(g, sc, obj, todo=~emp & (obj >= 0), sdf_config=cfg)
        secs.append(time.perf_counter() - t0)
        out.append(np.stack([col, emp, part, mu]))
    same = np.all((out[0] == out[1]) | (np.isinf(out[0]) & np.isinf(out[1])), axis=0)
    print(f"label physics, compiled kernels: {secs[0]:.2f} s, NumPy reference: {secs[1]:.2f} s "
          f"({secs[1] / secs[0]:.1f}x); {same.mean() * 100:.1f} % of {len(g)} grasps bitwise identical")
    return {"kernel_physics_s": secs[0], "reference_physics_s": secs[1], "kernel_speedup": secs[1] / secs[0],
            "identical_kernel_pct": same.mean() * 100}


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from benchjson import add_json_arg, write_json

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--grasps", type=int, default=10000)
    ap.add_argument("--baseline", type=int, default=500, help="grasps labelled by the per-grasp loop")
    add_json_arg(ap)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        scene, root = make_scene(Path(tmp))
        print(f"scene: {len(scene)} objects, {sum(map(len, scene.object_points))} model points, "
              f"{len(scene.table_points)} table points (built in {time.perf_counter() - t0:.1f} s)")
        sdf_times(scene, root)
        g = make_grasps(scene, args.grasps)
        kernel_figures = kernels_vs_reference(g[:200], scene)  # warm-up: compiled code loaded, SDFs read
        kernel_figures = kernels_vs_reference(g, scene)
        out = {}
        for mode in ("sdf", "mesh"):
            cfg = LabelConfig(contacts=mode)
            relabel(g[:200], scene, cfg)  # warm-up (SDF fields / ray-casting scenes, imports)
            t0 = time.perf_counter()
            out[mode] = relabel(g, scene, cfg)
            t_vec = time.perf_counter() - t0
            counts = np.bincount(out[mode].cls, minlength=3)
            print(f"relabel (vectorised, contacts={mode}): {len(g)} grasps in {t_vec:.2f} s = "
                  f"{len(g) / t_vec:,.0f} grasps/s; classes collision/low/feasible = {counts.tolist()}")
        free = out["sdf"].cls > 0
        same = np.mean(out["sdf"].score[free] == out["mesh"].score[free]) * 100
        print(f"sdf vs mesh contacts: {same:.1f} % identical scores on the {free.sum()} collision-free grasps")
        r = out["mesh"]
        cfg = LabelConfig(contacts="mesh")
        nb = min(args.baseline, len(g))
        t0 = time.perf_counter()
        s_base, c_base = baseline_loop(g[:nb], scene, cfg)
        t_base = time.perf_counter() - t0
        print(f"per-grasp loop baseline: {nb} grasps in {t_base:.2f} s = {nb / t_base:,.0f} grasps/s")
        print(f"speed-up ratio (mesh mode): {(len(g) / t_vec) / (nb / t_base):.1f}x")
        agree = np.mean(np.isclose(s_base, r.score[:nb])) * 100
        print(f"baseline vs vectorised: {agree:.1f} % identical scores, "
              f"{np.mean(c_base == r.collision[:nb]) * 100:.1f} % identical collision flags")
        t0 = time.perf_counter()
        re = relabel(g[:2000], scene, LabelConfig(collision_mode="exact", contacts="mesh"))
        t_ex = time.perf_counter() - t0
        dis = np.mean(re.collision != r.collision[:2000]) * 100
        print(f"exact (fcl) collision mode: 2000 grasps in {t_ex:.2f} s; disagrees with the point test on "
              f"{dis:.1f} % (exact-only {np.mean(re.collision & ~r.collision[:2000]) * 100:.1f} %)")
        times = []
        for seed in range(3):
            gg = make_grasps(scene, args.grasps, seed + 1)
            t0 = time.perf_counter()
            res = evaluate_frame(gg, scene)
            times.append(time.perf_counter() - t0)
        print(f"evaluator: {np.mean(times):.2f} s per frame ({args.grasps} predicted grasps, "
              f"{res.num_after_nms} after NMS, {res.num_evaluated} evaluated; AP {100 * res.summary['ap']:.2f})")
        write_json(args.json, "labels", {
            "grasps": len(g), "relabel_grasps_s": len(g) / t_vec, "baseline_grasps_s": nb / t_base,
            "speedup": (len(g) / t_vec) / (nb / t_base), "identical_scores_pct": agree,
            "identical_collision_pct": np.mean(c_base == r.collision[:nb]) * 100, "exact_disagree_pct": dis,
            "evaluator_s_per_frame": float(np.mean(times)), **kernel_figures}, KEYS)


if __name__ == "__main__":
    main()
