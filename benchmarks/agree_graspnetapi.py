"""Agreement with the official evaluator: graspnetAPI 1.2.11 itself, run in a side virtual environment.

Synthesizes a root (textured.obj + textured.sdf per model, as gtg-data synth writes them), makes GPG
candidates for each frame and gives the same grasps to both sides:

- friction-grid label of the collision-free candidates: ours (contacts "sdf" and "mesh") vs graspnetAPI's
  collision_detection + get_grasp_score on the same meshes, poses, table and textured.sdf;
- frame AP on a tie-free dump (the candidates with distinct random confidences): our evaluate_frame vs
  graspnetAPI's eval_grasp and eval_scene's accuracy formula;
- speed: our sdf-mode friction per grasp vs the official get_grasp_score per grasp, same grasps.

The side environment is a venv with graspnetapi installed (`pip install --no-deps graspnetapi==1.2.11` with
numpy 1.23.5 and its runtime deps by hand; grasp_nms from its sdist with Cython 3.0 --no-build-isolation).
Point to its python with --side-python or GTG_GRASPNETAPI_PYTHON; without one this script says so and exits 0.
Usage: python benchmarks/agree_graspnetapi.py [--scenes 1] [--frames 2] [--max-grasps 400]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gtg_data.candidates import DualCloudConfig, dual_cloud_candidates
from gtg_data.evaluation import EvalConfig, evaluate_frame
from gtg_data.graspnet import GraspNetRoot
from gtg_data.labels import LabelConfig, SceneModel, relabel
from gtg_data.labels.contacts import quantize_mu
from gtg_data.labels.physics import friction
from gtg_data.synth import SynthConfig, synthesize

FC = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
SIDE = Path(__file__).with_name("graspnetapi_side.py")


def side_python(arg: str | None) -> str | None:
    for cand in (arg, os.environ.get("GTG_GRASPNETAPI_PYTHON"), "/work/gnapi-venv/bin/python"):
        if not cand or not Path(cand).is_file():
            continue
        ok = subprocess.run([cand, "-c", "import graspnetAPI"], capture_output=True).returncode == 0
        if ok:
            return cand
    return None


def frames_of(root: Path, camera: str):
    r = GraspNetRoot(root)
    for sid in r.scene_ids:
        cam = r.scene(sid).camera(camera)
        for fid in cam.frame_ids:
            yield sid, fid, cam.frame(fid), r


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side-python", help="python of the venv with graspnetAPI (else GTG_GRASPNETAPI_PYTHON)")
    ap.add_argument("--root", type=Path, help="an existing synthesized root (default: synthesize one)")
    ap.add_argument("--scenes", type=int, default=1)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--objects", type=int, default=6, help="objects per synthesized scene")
    ap.add_argument("--max-grasps", type=int, default=400, help="collision-free candidates per frame compared")
    ap.add_argument("--camera", default="kinect")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="keep the root and the exchanged .npz files here (reused when present)")
    ap.add_argument("--contacts", action="store_true",
                    help="diagnose: compare close_fingers' contacts (points, normals) grasp by grasp instead of "
                         "the scores and AP (one official contact search per grasp instead of six)")
    ap.add_argument("--side-seed", type=int, default=0,
                    help="numpy global seed of the side before loading models (its off-grid surface sample)")
    ap.add_argument("--off-grid", choices=("surface_sample", "surface_all"), default="surface_sample",
                    help="off-grid SDF lookup on both sides: the evaluator's 1,000 random surface cells, or all")
    args = ap.parse_args()
    py = side_python(args.side_python)
    if py is None:
        print("skipped: no side environment with graspnetAPI (give --side-python or GTG_GRASPNETAPI_PYTHON)")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = args.keep or Path(tmp)
        tmp.mkdir(parents=True, exist_ok=True)
        root = args.root
        if root is None and (tmp / "root" / "models").is_dir():
            root = tmp / "root"
        if root is None:
            root = tmp / "root"
            t0 = time.perf_counter()
            synthesize(root, num_scenes=args.scenes, frames=args.frames, seed=args.seed, cameras=(args.camera,),
                       noise=False, config=SynthConfig(min_objects=args.objects, max_objects=args.objects))
            print(f"synthesized {args.scenes} scene(s) x {args.frames} frame(s) in {time.perf_counter() - t0:.0f} s")
        inp = tmp / "in.npz"
        out = tmp / (f"contacts_{args.off_grid}_seed{args.side_seed}.npz" if args.contacts else "out.npz")
        cache: dict = {}
        if args.keep and inp.is_file():  # the kept frames: same grasps, no GPG rerun
            payload = dict(np.load(inp))
            r = GraspNetRoot(root)
            ours = []
            for f, (sid, fid) in enumerate(zip(payload["scene"], payload["ann"])):
                frame = r.scene(int(sid)).camera(args.camera).frame(int(fid))
                ours.append((SceneModel.from_frame(frame, r, cache=cache), payload[f"cands_{f}"], payload[f"dump_{f}"]))
            print(f"reusing the {len(ours)} frames of {inp}")
        else:
            payload, ours = make_frames(root, args, cache)
            np.savez(inp, **{k: np.asarray(v) for k, v in payload.items()})
        if not (args.keep and out.is_file()):  # a kept side answer is reused
            side_flags = ["--seed", str(args.side_seed), "--off-grid", args.off_grid] + (
                ["--contacts"] if args.contacts else [])
            t0 = time.perf_counter()
            proc = subprocess.run([py, str(SIDE), *side_flags, str(root), args.camera, str(inp), str(out)], text=True,
                                  capture_output=True)
            if proc.returncode != 0:
                print(proc.stdout[-2000:], proc.stderr[-4000:])
                print("graspnetAPI side run failed")
                return 1
            print(proc.stdout.strip())
            print(f"graspnetAPI side run: {time.perf_counter() - t0:.0f} s")
        res = np.load(out)
        if args.contacts:
            return compare_contacts(ours, res, args.off_grid)
        rows = {"sdf": [], "mesh": []}
        t_ours, t_off, n_scored = 0.0, 0.0, 0
        aps = []
        for f, (scene, a, dump) in enumerate(ours):
            from gtg_data.grasp import GraspArray

            g = GraspArray(a.astype(np.float32))
            off_ok = ~res[f"coll_{f}"]
            off_score = res[f"score_{f}"]
            obj = res[f"owner_{f}"].astype(np.int64)
            for mode in ("sdf", "mesh"):
                friction(g[:5], scene, obj[:5], todo=np.ones(5, bool), contacts=mode)  # warm (fields, raycasters)
                t0 = time.perf_counter()
                mu = friction(g, scene, obj, todo=np.ones(len(g), bool), contacts=mode)
                dt = time.perf_counter() - t0
                if mode == "sdf":
                    t_ours += dt
                q = quantize_mu(mu, FC)
                rows[mode].append((q[off_ok], off_score[off_ok]))
                if mode == "sdf":
                    bad = np.nonzero(off_ok & (q != off_score))[0]
                    for b in bad[:10]:
                        print(f"  frame {f} grasp {b}: ours mu_min {mu[b]:.4f} -> {q[b]}, official {off_score[b]}, "
                              f"width {a[b, 1]:.4f}")
            secs = res[f"secs_{f}"]
            t_off += secs.sum()
            n_scored += int(np.sum(secs > 0))
            ev = evaluate_frame(dump, scene, EvalConfig())
            ev_mesh = evaluate_frame(dump, scene, EvalConfig(contacts="mesh"))
            aps.append((ev.precision.mean(), ev_mesh.precision.mean(), res[f"acc_{f}"].mean(),
                        np.abs(ev.precision - res[f"acc_{f}"]).max()))
        for mode in ("sdf", "mesh"):
            q = np.concatenate([r[0] for r in rows[mode]])
            o = np.concatenate([r[1] for r in rows[mode]])
            step = np.abs(np.searchsorted(FC, q) - np.searchsorted(FC, o))
            lower = np.mean((q > 0) & ((o < 0) | (q < o))) * 100
            higher = np.mean((o > 0) & ((q < 0) | (q > o))) * 100
            print(f"friction-grid label, contacts={mode}: {np.mean(q == o) * 100:.2f} % exact, "
                  f"{np.mean(step <= 1) * 100:.2f} % within one grid step ({len(q)} collision-free grasps); "
                  f"ours lower {lower:.2f} %, higher {higher:.2f} %")
        for f, (ap_sdf, ap_mesh, ap_off, dmax) in enumerate(aps):
            print(f"frame {f}: AP ours(sdf) {100 * ap_sdf:.4f}, ours(mesh) {100 * ap_mesh:.4f}, official "
                  f"{100 * ap_off:.4f}; |sdf - official| = {100 * abs(ap_sdf - ap_off):.2e} points, max cell "
                  f"diff {dmax:.2e}")
        n_ours = sum(len(o[1]) for o in ours)
        if n_scored:
            print(f"speed: ours (sdf) {t_ours / n_ours * 1e3:.3f} ms/grasp, official get_grasp_score "
                  f"{t_off / n_scored * 1e3:.1f} ms/grasp -> {t_off / n_scored / (t_ours / n_ours):.0f}x")
    return 0


def make_frames(root: Path, args, cache: dict):
    """Per frame: GPG candidates, the collision-free ones compared (at most --max-grasps), a tie-free dump."""
    rng = np.random.default_rng(args.seed)
    payload, ours = {"scene": [], "ann": []}, []
    for f, (sid, fid, frame, r) in enumerate(frames_of(root, args.camera)):
        cands = dual_cloud_candidates(frame.depth, frame.intrinsics, frame.workspace_mask,
                                      config=DualCloudConfig(), seed=args.seed).grasps
        scene = SceneModel.from_frame(frame, r, cache=cache)
        lab = relabel(cands, scene, LabelConfig())  # widths clipped at 0.1 as both evaluators do
        free = np.nonzero(~lab.collision & ~lab.empty)[0]
        free = free[rng.permutation(len(free))[: args.max_grasps]]
        a = cands[free].array.astype(np.float64).copy()
        a[:, 1] = np.clip(a[:, 1], 0, 0.1)
        a = a.astype(np.float32).astype(np.float64)  # both sides get the very same numbers (ours are float32)
        dump = cands.array.astype(np.float64).copy()
        dump[:, 0] = rng.permutation(len(dump)) / len(dump) + 1e-3  # distinct confidences: no ties
        dump = dump.astype(np.float32).astype(np.float64)
        payload["scene"].append(sid)
        payload["ann"].append(fid)
        payload[f"cands_{f}"] = a
        payload[f"dump_{f}"] = dump
        ours.append((scene, a, dump))
    return payload, ours


def compare_contacts(ours, res, off_grid: str) -> int:
    """Friction-grid labels from our contacts vs from close_fingers' contacts, and why each differing grasp differs."""
    from gtg_data.grasp import GraspArray
    from gtg_data.labels.contacts import Contacts, min_friction
    from gtg_data.labels.physics import jaw_contacts
    from gtg_data.labels.sdf_contacts import SdfContactConfig

    cfg = SdfContactConfig(off_grid=off_grid)
    same = total = 0
    for f, (scene, a, _) in enumerate(ours):
        g = GraspArray(a.astype(np.float32))
        owner, ok = res[f"owner_{f}"].astype(np.int64), ~res[f"coll_{f}"]
        found, P, N = res[f"found_{f}"], res[f"pts_{f}"], res[f"nrm_{f}"]
        off = Contacts(p1=P[:, 0], n1=N[:, 0], hit1=found[:, 0], p2=P[:, 1], n2=N[:, 1], hit2=found[:, 1])
        q_off = quantize_mu(min_friction(off), FC)
        q_ours = np.full(len(g), -1.0)
        mine = Contacts(p1=np.zeros((len(g), 3)), n1=np.zeros((len(g), 3)), hit1=np.zeros(len(g), bool),
                        p2=np.zeros((len(g), 3)), n2=np.zeros((len(g), 3)), hit2=np.zeros(len(g), bool))
        for sel, jaws in jaw_contacts(g, scene, owner, todo=np.ones(len(g), bool), sdf_config=cfg):
            for name in ("p1", "n1", "hit1", "p2", "n2", "hit2"):
                getattr(mine, name)[sel] = getattr(jaws, name)
            q_ours[sel] = quantize_mu(min_friction(jaws), FC)
        same += int(np.sum(ok & (q_ours == q_off)))
        total += int(ok.sum())
        for b in np.nonzero(ok & (q_ours != q_off))[0]:
            parts = []
            for j, (p, n, h) in enumerate((("p1", "n1", "hit1"), ("p2", "n2", "hit2"))):
                ho, hf = bool(getattr(mine, h)[b]), bool(found[b, j])
                if ho and hf:
                    d = np.linalg.norm(getattr(mine, p)[b] - P[b, j]) * 1e3
                    ang = np.degrees(np.arccos(min(1.0, abs(float(getattr(mine, n)[b] @ N[b, j])))))
                    parts.append(f"jaw{j + 1}: both found, {d:.3f} mm apart, normals {ang:.2f} deg")
                else:
                    parts.append(f"jaw{j + 1}: ours {'found' if ho else 'none'}, official {'found' if hf else 'none'}")
            print(f"  frame {f} grasp {b}: ours {q_ours[b]}, official {q_off[b]}, width {a[b, 1]:.4f}; " + "; ".join(parts))
    print(f"friction-grid label from contacts (off-grid {off_grid}): {100 * same / max(total, 1):.2f} % equal "
          f"({same}/{total} collision-free grasps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
