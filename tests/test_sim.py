"""The MuJoCo physics check (gtg_data.sim): trial outcomes on hand-built scenes, determinism, the CoACD
cache, and `gtg-data simulate` on a small store of the synthesized fixture root."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

pytest.importorskip("mujoco")

from gtg_data.sim import DecompConfig, SimConfig, SimWorld, TrialConfig, body_from_mesh, decompose, run_trial  # noqa: E402
from gtg_data.testing.images import read_png, saturated

NO_CACHE = DecompConfig(cache_dir="")
TOP_DOWN_X = np.column_stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]]).astype(float)  # approach -z, closing +x
TOP_DOWN_Y = np.column_stack([[0, 0, -1], [0, 1, 0], [1, 0, 0]]).astype(float)  # approach -z, closing +y


@pytest.fixture(scope="module")
def box_world():
    """A 4 x 6 x 8 cm box (96 g at 500 kg/m^3) standing on the table at the origin."""
    box = trimesh.creation.box([0.04, 0.06, 0.08])
    T = np.eye(4)
    T[2, 3] = 0.04
    return SimWorld([body_from_mesh(7, box, T, density=500.0, decomp=NO_CACHE)], np.eye(4))


def _grasp_top(width=0.06):
    return np.array([0.0, 0.0, 0.06]), width, 0.02  # palm face at the box top, fingertips 4 cm down


def test_box_grasped_across_its_faces_is_lifted(box_world):
    t, w, d = _grasp_top()
    for mu in (0.2, 1.2):
        r = run_trial(box_world, TOP_DOWN_X, t, width=w, depth=d, target_id=7, friction=mu)
        assert r.success and r.outcome == "success", r
        assert r.rise > 0.08 and r.contacts >= 2 and r.approach_force < 2.0
    assert box_world.object_poses()[7][2, 3] > 0.12  # the box is up in the hand at the end


def test_closing_on_air_fails(box_world):
    r = run_trial(box_world, TOP_DOWN_X, np.array([0.25, 0.0, 0.05]), width=0.06, depth=0.02, target_id=7, friction=0.8)
    assert not r.success and r.outcome == "no_contact" and r.rise == 0.0
    assert abs(box_world.object_poses()[7][2, 3] - 0.04) < 2e-3  # the box did not move


def test_closing_on_the_table_edge_fails(box_world):
    R = np.column_stack([[-1, 0, 0], [0, 0, 1], [0, 1, 0]]).astype(float)  # approach -x, closing along z
    r = run_trial(box_world, R, np.array([0.51, 0.2, -0.025]), width=0.08, depth=0.02, target_id=7, friction=1.2)
    assert not r.success and r.outcome == "no_contact"


def test_colliding_grasp_is_a_collision_at_approach(box_world):
    """Width 5 cm on the 6 cm side: the fingers land on the box top (a -1 label) and the trial stops."""
    from gtg_data.grasp import GraspArray
    from gtg_data.labels import SceneModel, relabel

    t, _, d = _grasp_top()
    box = box_world.bodies[0]
    scene = SceneModel([7], [box.pose], [trimesh.creation.box([0.04, 0.06, 0.08]).sample(4000, seed=0)],
                       meshes=[trimesh.creation.box([0.04, 0.06, 0.08])], table_to_camera=np.eye(4))
    g = GraspArray.from_components(TOP_DOWN_Y[None], t[None], widths=0.05, depths=d)
    assert relabel(g, scene).score[0] == -1.0
    r = run_trial(box_world, TOP_DOWN_Y, t, width=0.05, depth=d, target_id=7, friction=1.2)
    assert r.outcome == "collision_approach" and not r.success and r.rise == 0.0
    assert r.hit == "object 7" and r.approach_force > 2.0


def test_a_seed_gives_identical_results(box_world):
    cfg = TrialConfig(pose_noise_translation=0.004, pose_noise_rotation_deg=5.0)
    t, w, d = _grasp_top()

    def once(seed):
        r = run_trial(box_world, TOP_DOWN_X, t, width=w, depth=d, target_id=7, friction=0.4, config=cfg, rng=np.random.default_rng(seed))
        return {k: v for k, v in r.to_dict().items() if k != "wall_time"}, box_world.object_poses()[7]

    a, pa = once(3)
    b, pb = once(3)
    c, _ = once(4)
    assert a == b and np.array_equal(pa, pb)
    assert a != c  # another seed perturbs the grasp differently


def test_coacd_cache_is_reused(tmp_path, monkeypatch):
    import coacd

    v2 = np.array([[0, 0], [0.08, 0], [0.08, 0.02], [0.02, 0.02], [0.02, 0.08], [0, 0.08]])
    mesh = trimesh.creation.extrude_triangulation(v2, np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]]), 0.03)
    cfg = DecompConfig(cache_dir=str(tmp_path / "cache"), resolution=500, preprocess_resolution=20,
                       mcts_iterations=40, mcts_nodes=8)
    first = decompose(mesh, cfg)
    assert first.method == "coacd" and len(first) >= 2 and not first.from_cache
    assert abs(first.volume / mesh.volume - 1) < 0.05  # the parts fill the L, not its hull (0.61 of it)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1

    def refuse(*a, **k):
        raise AssertionError("CoACD ran again although the decomposition is cached")

    monkeypatch.setattr(coacd, "run_coacd", refuse)
    again = decompose(mesh.copy(), cfg)
    assert again.from_cache and again.key == first.key and len(again) == len(first)
    assert all(np.array_equal(a, b) for a, b in zip(first.vertices, again.vertices))
    moved = mesh.copy()
    moved.apply_translation([0.001, 0, 0])  # other content -> other key -> a new decomposition
    with pytest.raises(AssertionError, match="CoACD ran again"):
        decompose(moved, cfg)
    # nearly convex meshes are their own hull (no CoACD run at all)
    assert decompose(trimesh.creation.box([0.05, 0.05, 0.05]), cfg).method == "hull"


@pytest.fixture(scope="module")
def sim_store(synth_root, tmp_path_factory):
    """A one-unit store of synth scene 0 / kinect / frame 0: top-down grasps over every object, relabelled."""
    from gtg_data.graphs import GraphConfig, build_graphs
    from gtg_data.grasp import GraspArray
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import SceneModel, relabel
    from gtg_data.store import StoreWriter

    root = GraspNetRoot(synth_root)
    frame = root.scene(0).camera("kinect").frame(0)
    T_cam_table = np.linalg.inv(frame.camera_pose_table)
    rows = []
    for oid, T in frame.object_poses_table.items():
        top = float((trimesh.transform_points(root.model(oid).mesh.vertices, T))[:, 2].max())
        for R in (TOP_DOWN_X, TOP_DOWN_Y):
            for w in (0.1, 0.03):
                t = np.array([T[0, 3], T[1, 3], top])
                rows.append((R, t, w))
    R = np.stack([r[0] for r in rows])
    t = np.stack([r[1] for r in rows])
    g = GraspArray.from_components(R, t, widths=np.array([r[2] for r in rows]), depths=0.02).transformed(T_cam_table)
    labels = relabel(g, SceneModel.from_frame(frame, root))
    pts = np.asarray(frame.point_cloud(mask="workspace").points, np.float32)
    graphs = build_graphs(pts, g, config=GraphConfig())
    url = tmp_path_factory.mktemp("sim_store") / "store.zarr"
    w = StoreWriter(url, pipeline_config={"graphs": {"k": 5}}, source={"root": str(synth_root), "kind": "synthetic"})
    with w:
        w.write_unit((0, "kinect", 0), grasps=g, provenance=None, labels=labels, graphs=graphs)
        w.finalize()
    return url, labels


def test_simulate_cli_on_a_store(sim_store, tmp_path, capsys):
    import pyarrow.parquet as pq

    from gtg_data.cli.main import main

    url, labels = sim_store
    assert set(np.unique(labels.cls)) >= {0, 2}  # the fixture has collision and feasible grasps
    out = tmp_path / "sim"
    rc = main(["simulate", "--store", str(url), "--sample", "3", "--friction", "0.4,1.2", "--decomposition", "hull",
               "--out", str(out), "--no-dask"])
    assert rc == 0
    t = pq.read_table(out / "sim.parquet").to_pandas()
    assert set(t["friction"]) == {0.4, 1.2} and len(t) == 2 * t["candidate"].nunique()
    assert (t.groupby("label_cls").candidate.nunique() <= 3).all()
    coll = t[t.label_cls == 0]
    assert not coll.success.any()  # colliding or empty grasps never lift
    feas = t[(t.label_cls == 2) & (t.friction == 1.2)]
    assert feas.success.mean() >= 0.5, feas[["candidate", "label_score", "outcome"]]
    np.testing.assert_array_equal(t.force_closure, (t.label_cls != 0) & (t.mu_min <= t.friction + 1e-9))
    s = json.loads((out / "summary.json").read_text())
    assert s["trials"] == len(t) and s["units"] == ["s0000_kinect_f0000"]
    b = s["by_friction"]["1.2"]["by_class"]["feasible"]
    assert b["n"] == len(feas) and b["successes"] == int(feas.success.sum())
    lo, hi = b["ci95"]
    assert 0 <= lo <= b["rate"] <= hi <= 1
    assert saturated(read_png(out / "calibration.png")) > 200  # the success-rate points and their bars
    # throughput counts each unit's whole wall time (set-up included), not only the seconds inside the trials
    assert s["unit_seconds"] >= s["trial_seconds"] > 0
    assert s["trials_per_second_per_worker"] == pytest.approx(s["trials"] / s["unit_seconds"])
    assert s["trials_per_second_per_worker"] <= s["physics_trials_per_second"]
    assert s["trials_per_second"] == pytest.approx(s["trials"] / s["wall_seconds"])
    cap = capsys.readouterr()
    # progress lines off a TTY: the unit's planned trials as it starts, the trials as they run, the unit done
    err = cap.err.splitlines()
    assert any(e.startswith(f"simulate: trial 0/{s['trials']}  units=0/1 started=s0000_kinect_f0000") for e in err)
    assert any(e.startswith(f"simulate: trial {s['trials']}/{s['trials']}  units=1/1 last=s0000_kinect_f0000")
               for e in err), err
    assert "FC agreement =" in cap.out and "-0.5 =" in cap.out  # the table's columns are explained
    assert f"{s['trials_per_second_per_worker']:.2f} trials/s per worker" in cap.out


def test_wilson_interval_values():
    from gtg_data.sim.stats import wilson_interval

    lo, hi = wilson_interval(8, 10)
    assert abs(lo - 0.4902) < 1e-3 and abs(hi - 0.9433) < 1e-3  # textbook values for 8/10
    assert wilson_interval(0, 0) is None
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and 0.15 < hi < 0.17


def test_bad_inputs_are_named(box_world):
    with pytest.raises(ValueError, match="frictions"):
        SimConfig(frictions=(0.4, -1.0))
    with pytest.raises(ValueError, match="method"):
        DecompConfig(method="vhacd")
    with pytest.raises(ValueError, match="rotation"):
        run_trial(box_world, np.diag([1.0, 1.0, -1.0]), np.zeros(3), width=0.05, depth=0.02, target_id=7, friction=0.8)


def test_coupled_fingers_stay_symmetric():
    """HandConfig.coupled: one equality constraint keeps the jaws mirrored about the hand's centre, so an
    off-centre box is pushed to the centre and lifted with both fingers at the same travel."""
    from gtg_data.sim import HandConfig

    box = trimesh.creation.box([0.04, 0.06, 0.08])
    T = np.eye(4)
    T[2, 3] = 0.04
    fingers = {}
    for coupled in (False, True):
        w = SimWorld([body_from_mesh(7, box, T, density=500.0, decomp=NO_CACHE)], np.eye(4), hand=HandConfig(coupled=coupled))
        assert w.model.neq == int(coupled)
        r = run_trial(w, TOP_DOWN_X, np.array([0.012, 0.0, 0.06]), width=0.08, depth=0.02, target_id=7, friction=0.8)
        assert r.success, r
        fingers[coupled] = w.data.qpos[w.finger_qadr].copy()
    assert abs(fingers[True][0] - fingers[True][1]) < 5e-4
    with pytest.raises(ValueError, match="coupling_solref"):
        HandConfig(coupling_solref=(0.0, 1.0))
