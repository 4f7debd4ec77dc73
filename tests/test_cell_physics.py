"""`gtg-data cell --judge physics`: the chosen grasp is executed in MuJoCo on the scene as it is; a lifted
object leaves, the others settle, the MCAP log carries object poses and simulated joint states."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

pytest.importorskip("mujoco")

from gtg_data.cell import CellConfig, run_cell  # noqa: E402
from gtg_data.cell.physics import PhysicsJudge, PhysicsJudgeConfig  # noqa: E402
from gtg_data.cell.scene import CellScene, CellSceneConfig, SimObject  # noqa: E402
from gtg_data.grasp import GraspArray  # noqa: E402
from gtg_data.sim import DecompConfig, SimConfig  # noqa: E402

HULL = PhysicsJudgeConfig(sim=SimConfig(decomp=DecompConfig(method="hull", cache_dir="")))


def _scene():
    c = CellSceneConfig()
    objs = []
    for oid, (x, size) in enumerate([(0.0, (0.04, 0.06, 0.08)), (0.12, (0.05, 0.05, 0.05))]):
        T = np.eye(4)
        T[:3, 3] = (x, 0.0, c.table_z + size[2] / 2)
        objs.append(SimObject(oid, "box", trimesh.creation.box(size), T, np.array([200, 100, 50], np.uint8)))
    return CellScene(c, objs)


def test_physics_judge_lifts_removes_and_settles():
    scene = _scene()
    z_table = scene.config.table_z
    R = np.column_stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]]).astype(float)  # top-down, closing across 4 cm
    g = GraspArray.from_components(R[None], np.array([[0.0, 0.0, z_table + 0.06]]), widths=0.07, depths=0.02)
    samples = []
    judge = PhysicsJudge(HULL)
    v = judge.execute(g, scene, on_sample=lambda t, poses, joints, hand: samples.append((t, poses, joints)))
    assert v.success and v.object_id == 0 and v.reason == "success"
    assert 0.035 < v.contact_width < 0.045  # the jaws stopped on the 4 cm faces
    assert scene.object_ids == [1]  # the lifted box left the scene
    assert abs(scene.objects[0].pose[2, 3] - (z_table + 0.025)) < 3e-3  # the other one still stands
    times = [s[0] for s in samples]
    assert times == sorted(times) and len(samples) > 20
    assert max(s[1][0][2, 3] for s in samples) > z_table + 0.12  # box 0 was logged going up
    assert {"wrist", "fingers", "phase"} <= set(samples[0][2])
    # closing on air next to the remaining box fails and leaves the scene as it is
    miss = GraspArray.from_components(R[None], np.array([[0.3, 0.0, z_table + 0.06]]), widths=0.07, depths=0.02)
    v = judge.execute(miss, scene)
    assert not v.success and scene.object_ids == [1] and v.label["outcome"] == "no_contact"


def test_cell_session_with_the_physics_judge(tmp_path):
    from gtg_data.sessions import read_session, topics

    cfg = CellConfig(max_attempts=1, judge="physics", physics=HULL)
    cfg = replace(cfg, camera=cfg.camera.scaled(0.25), scene=replace(cfg.scene, min_objects=3, max_objects=3))
    report = run_cell(tmp_path, num_scenes=1, seed=3, config=cfg, show_progress=False)
    assert report.total_attempts == 1
    log = read_session(tmp_path / "session.mcap")
    outcomes = log.outcomes()
    assert len(outcomes) == report.total_attempts
    counts = log.counts()
    assert counts[topics.SIM_JOINT_STATE] == counts[topics.SIM_HAND] > 10
    children = {m.data.child_frame_id for m in log.topic(topics.SIM_OBJECTS)}
    assert children == {f"object_{o['object_id']}" for o in log.metadata["gtg.scene.1"]["objects"]}
    joint_times = [m.log_time for m in log.topic(topics.SIM_JOINT_STATE)]
    assert joint_times == sorted(joint_times)
    for o in outcomes:
        assert o["label"]["judge"] == "physics" and o["label"]["outcome"] in (
            "success", "collision_approach", "no_contact", "slipped")
    assert (tmp_path / "table.txt").read_text().rstrip().endswith("judge: physics")
