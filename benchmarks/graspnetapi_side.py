"""Side half of benchmarks/agree_graspnetapi.py: runs inside a venv that has graspnetAPI 1.2.11 (not gtg_data).

Reads an .npz of frames written by agree_graspnetapi.py, runs graspnetAPI's own functions on them and writes
an .npz of answers. Per frame: (1) the official score of every given grasp (the path of eval_grasp: nearest
model point assignment, collision_detection with dex-net grasps, get_grasp_score on the mu list), timed per
grasp; (2) eval_grasp on the frame's dump and the frame's (50, 6) accuracy matrix as eval_scene computes it.
Usage (side venv python): graspnetapi_side.py ROOT CAMERA IN.npz OUT.npz
                          graspnetapi_side.py [--contacts] [--seed N] [--off-grid surface_all] ROOT CAMERA IN OUT
                          graspnetapi_side.py eval-scene ROOT CAMERA SCENE DUMP OUT.npz  (official eval_scene)
"""

from __future__ import annotations

import sys
import time

import numpy as np


def frame_inputs(ge, scene_id, ann_id, models_cache):
    from graspnetAPI.utils.eval_utils import create_table_points, transform_points, voxel_sample_points

    if scene_id not in models_cache:
        model_list, dexmodel_list, _ = ge.get_scene_models(scene_id, ann_id=0)
        models_cache[scene_id] = ([voxel_sample_points(m, 0.008) for m in model_list], dexmodel_list)
    sampled, dexmodels = models_cache[scene_id]
    _, pose_list, camera_pose, align_mat = ge.get_model_poses(scene_id, ann_id)
    table = create_table_points(1.0, 1.0, 0.05, dx=-0.5, dy=-0.5, dz=-0.05, grid_size=0.008)
    table_trans = transform_points(table, np.linalg.inv(np.matmul(align_mat, camera_pose)))
    return sampled, dexmodels, pose_list, table_trans


def _dexgrasps_by_object(grasps, sampled, dexmodels, poses, table, chunk):
    """eval_grasp's assignment (nearest model point) and collision_detection per object in chunks: yields
    (object index, grasp indices, collision mask, empty mask, dex-net grasps) as graspnetAPI computes them."""
    from graspnetAPI.utils.eval_utils import collision_detection, compute_closest_points, transform_points

    models_cam = [transform_points(m, p) for m, p in zip(sampled, poses)]
    seg = np.concatenate([np.full(len(m), i) for i, m in enumerate(models_cam)])
    scene = np.concatenate(models_cam)
    owner = seg[compute_closest_points(grasps[:, 13:16], scene)]
    full_scene = np.concatenate([scene, table])
    yield owner
    for i in range(len(models_cam)):
        idx = np.nonzero(owner == i)[0]
        for s in range(0, len(idx), chunk):
            sel = idx[s:s + chunk]
            gl = [grasps[sel] if j == i else np.zeros((0, 17)) for j in range(len(models_cam))]
            cm, em, dg = collision_detection(gl, models_cam, dexmodels, poses, full_scene, outlier=0.05,
                                             return_dexgrasps=True)
            yield i, sel, np.asarray(cm[i], bool), np.asarray(em[i], bool), dg[i]


def official_scores(grasps, sampled, dexmodels, poses, table, chunk=100):
    """Per grasp: (object index, collision|empty, empty, score, seconds in get_grasp_score)."""
    from graspnetAPI.utils.config import get_config
    from graspnetAPI.utils.dexnet.grasping.grasp_quality_config import GraspQualityConfigFactory
    from graspnetAPI.utils.eval_utils import get_grasp_score

    config = get_config()
    fc_list = np.array([1.2, 1.0, 0.8, 0.6, 0.4, 0.2])
    fc_cfg = {}
    for v in fc_list:
        v = round(v, 2)
        config["metrics"]["force_closure"]["friction_coef"] = v
        fc_cfg[v] = GraspQualityConfigFactory.create_config(config["metrics"]["force_closure"])
    n = len(grasps)
    coll = np.zeros(n, bool)
    empty = np.zeros(n, bool)
    score = np.full(n, -1.0)
    secs = np.zeros(n)
    blocks = _dexgrasps_by_object(grasps, sampled, dexmodels, poses, table, chunk)
    owner = next(blocks)
    for i, sel, cm, em, dg in blocks:
        coll[sel], empty[sel] = cm, em
        for k, g in enumerate(sel):
            if cm[k] or dg[k] is None:
                continue
            t0 = time.perf_counter()
            score[g] = get_grasp_score(dg[k], dexmodels[i], fc_list, fc_cfg)
            secs[g] = time.perf_counter() - t0
    return owner, coll, empty, score, secs


def official_contacts(grasps, sampled, dexmodels, poses, table, chunk=100):
    """Per grasp: object, collision|empty, and close_fingers' two contacts (object frame point, normal, found)."""
    n = len(grasps)
    coll = np.zeros(n, bool)
    pts = np.zeros((n, 2, 3))
    nrm = np.zeros((n, 2, 3))
    found = np.zeros((n, 2), bool)
    blocks = _dexgrasps_by_object(grasps, sampled, dexmodels, poses, table, chunk)
    owner = next(blocks)
    for i, sel, cm, em, dg in blocks:
        coll[sel] = cm | em
        for k, g in enumerate(sel):
            if coll[g] or dg[k] is None:
                continue
            _, cs = dg[k].close_fingers(dexmodels[i], check_approach=False)
            for j, c in enumerate(cs):
                if c is not None and c.normal is not None:
                    found[g, j] = True
                    pts[g, j] = np.asarray(c.point).ravel()
                    nrm[g, j] = np.asarray(c.normal).ravel()
    return owner, coll, found, pts, nrm


def frame_accuracy(dump, sampled, dexmodels, poses, table, top_k=50):
    from graspnetAPI.grasp import GraspGroup
    from graspnetAPI.utils.config import get_config
    from graspnetAPI.utils.eval_utils import eval_grasp

    gg = GraspGroup(dump.astype(np.float64))
    gl, sl, cl = eval_grasp(gg, sampled, dexmodels, poses, get_config(), table=table, voxel_size=0.008, TOP_K=top_k)
    gl = [x for x in gl if len(x)]
    sl = [x for x in sl if len(x)]
    acc = np.zeros((top_k, 6))
    if not gl:
        return acc
    g, s = np.concatenate(gl), np.concatenate(sl)
    s = s[np.argsort(-g[:, 0])]
    for fi, fric in enumerate([0.2, 0.4, 0.6, 0.8, 1.0, 1.2]):
        for k in range(top_k):
            part = s if k + 1 > len(s) else s[: k + 1]
            acc[k, fi] = np.sum(((part <= fric) & (part > 0)).astype(int)) / (k + 1)
    return acc


def eval_scene(argv) -> int:
    """`eval-scene ROOT CAMERA SCENE DUMP OUT.npz`: GraspNetEval(root, camera, split='custom').eval_scene itself."""
    from graspnetAPI import GraspNetEval

    root, camera, scene, dump, out = argv
    np.random.seed(0)  # Sdf3D draws its off-grid surface sample from the global numpy RNG
    ge = GraspNetEval(root, camera, split="custom")
    t0 = time.perf_counter()
    acc = np.asarray(ge.eval_scene(int(scene), dump, return_list=False))
    secs = time.perf_counter() - t0
    print(f"\neval_scene({scene}): {acc.shape[0]} annotations, AP {100 * acc.mean():.4f} in {secs:.0f} s", flush=True)
    np.savez(out, acc=acc, secs=secs)
    return 0


def main(argv) -> int:
    from graspnetAPI import GraspNetEval

    if argv and argv[0] == "eval-scene":
        return eval_scene(argv[1:])
    mode, seed, off_grid = "score", 0, "surface_sample"
    while argv and argv[0].startswith("--"):  # --contacts, --seed N, --off-grid surface_all
        flag = argv.pop(0)
        if flag == "--contacts":
            mode = "contacts"
        elif flag == "--seed":
            seed = int(argv.pop(0))
        elif flag == "--off-grid":
            off_grid = argv.pop(0)
    root, camera, inp, out = argv
    data = np.load(inp)
    scenes = data["scene"]
    anns = data["ann"]
    ge = GraspNetEval(root, camera, split="custom")
    cache = {}
    res = {}
    for f, (sid, ann) in enumerate(zip(scenes, anns)):
        np.random.seed(seed)  # Sdf3D draws its off-grid surface sample from the global numpy RNG
        sampled, dexmodels, poses, table = frame_inputs(ge, int(sid), int(ann), cache)
        if off_grid == "surface_all":  # the whole surface instead of the 1,000-cell random sample
            for dm in dexmodels:
                dm.sdf.surface_for_signed_val = dm.sdf.surface_points(grid_basis=True)[0]
        if mode == "contacts":
            owner, coll, found, pts, nrm = official_contacts(data[f"cands_{f}"], sampled, dexmodels, poses, table)
            res[f"owner_{f}"], res[f"coll_{f}"], res[f"found_{f}"] = owner, coll, found
            res[f"pts_{f}"], res[f"nrm_{f}"] = pts, nrm
            print(f"frame {f}: scene {sid} ann {ann}: contacts of {len(owner)} grasps", flush=True)
            continue
        owner, coll, empty, score, secs = official_scores(data[f"cands_{f}"], sampled, dexmodels, poses, table)
        res[f"owner_{f}"], res[f"coll_{f}"], res[f"empty_{f}"] = owner, coll, empty
        res[f"score_{f}"], res[f"secs_{f}"] = score, secs
        res[f"acc_{f}"] = frame_accuracy(data[f"dump_{f}"], sampled, dexmodels, poses, table)
        print(f"frame {f}: scene {sid} ann {ann}: {len(score)} grasps, {np.sum(secs > 0)} scored in "
              f"{secs.sum():.1f} s; AP {100 * res[f'acc_{f}'].mean():.2f}", flush=True)
    np.savez(out, **res)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
