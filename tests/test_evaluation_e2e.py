"""End to end on a synthesized root: relabel GPG candidates, evaluate a dump folder (library and CLI)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gtg_data.errors import DumpFormatError
from gtg_data.evaluation import dump_path, evaluate_dump
from gtg_data.grasp import GraspArray
from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY
from gtg_data.labels import LabelConfig, SceneModel, relabel


def _candidates(frame, seed=0) -> GraspArray:
    """GPG candidates of the frame (gtg_data.candidates)."""
    from gtg_data.candidates import DualCloudConfig, GPGConfig, dual_cloud_candidates

    cfg = DualCloudConfig(gpg=GPGConfig(num_samples=150), use_inpainted=False)
    return dual_cloud_candidates(frame.depth, frame.intrinsics, frame.workspace_mask, config=cfg, seed=seed).grasps


@pytest.fixture(scope="module")
def frame_and_scene(synth_root):
    from gtg_data.graspnet import GraspNetRoot

    root = GraspNetRoot(synth_root)
    frame = root.scene(0).camera("kinect").frame(0)
    return root, frame, SceneModel.from_frame(frame, root)


def test_relabel_gpg_candidates_has_all_three_classes(frame_and_scene):
    _, frame, scene = frame_and_scene
    g = _candidates(frame)
    assert len(g) > 50
    r = relabel(g, scene)
    counts = np.bincount(r.cls, minlength=3)
    assert counts[CLASS_COLLISION] > 0 and counts[CLASS_LOW_QUALITY] > 0 and counts[CLASS_FEASIBLE] > 0
    assert set(np.unique(r.object_id)) <= set(scene.object_ids.tolist())
    feas = r.cls == CLASS_FEASIBLE
    assert np.all((r.score[feas] >= 0) & (r.score[feas] <= 1))
    # the exact (fcl) mode finds every point-test collision, plus grazing contacts (mostly with the table
    # slab) that fall between the 8 mm lattice/voxel points (measured: ~80 % agreement, ~96 % without table)
    re = relabel(g, scene, LabelConfig(collision_mode="exact"))
    assert np.mean(r.collision & ~re.collision) <= 0.02
    assert np.mean(re.collision == r.collision) > 0.7


def _write_dump(dump, root, scene_ids, camera="kinect"):
    from gtg_data.graspnet import GraspNetRoot

    groot = GraspNetRoot(root)
    for sid in scene_ids:
        cam = groot.scene(sid).camera(camera)
        for fid in cam.frame_ids:
            g = _candidates(cam.frame(fid), seed=fid).array.copy()
            g[:, 0] = np.random.default_rng(fid).random(len(g))
            g[:, 16] = -1
            p = dump_path(dump, scene_id=sid, camera=camera, frame_id=fid)
            p.parent.mkdir(parents=True, exist_ok=True)
            np.save(p, g)


def test_evaluate_dump_and_cli(synth_root, tmp_path):
    from gtg_data.cli.main import main

    dump = tmp_path / "dump"
    _write_dump(dump, synth_root, [0])
    res = evaluate_dump(dump, synth_root, camera="kinect", scenes=[0], workers=2)
    assert res["format"] == "gtg-data-eval/1" and len(res["frames"]) == 2
    f0 = res["frames"][0]
    assert np.asarray(f0["precision"]).shape == (50, 6)
    assert 0 <= f0["ap"] <= 1 and f0["num_evaluated"] <= 60
    assert res["scenes"]["0"]["ap"] == pytest.approx(np.mean([f["ap"] for f in res["frames"]]))
    assert "train" in res["splits"] and res["overall"]["ap"] == pytest.approx(res["scenes"]["0"]["ap"])
    serial = evaluate_dump(dump, synth_root, camera="kinect", scenes=[0], workers=1)
    assert [f["ap"] for f in serial["frames"]] == [f["ap"] for f in res["frames"]]

    out = tmp_path / "res.json"
    rc = main(["evaluate", str(dump), "--root", str(synth_root), "--camera", "kinect", "--scenes", "0",
               "--frames", "0-1", "--out", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["overall"]["ap"] == pytest.approx(res["overall"]["ap"])

    # a missing frame file and a malformed file: clear errors naming the file
    dump_path(dump, scene_id=0, camera="kinect", frame_id=1).unlink()
    with pytest.raises(DumpFormatError, match="0001.npy"):
        evaluate_dump(dump, synth_root, camera="kinect", scenes=[0])
    np.save(dump_path(dump, scene_id=0, camera="kinect", frame_id=1), np.zeros((4, 12), np.float32))
    rc = main(["evaluate", str(dump), "--root", str(synth_root), "--camera", "kinect", "--scenes", "0"])
    assert rc == 2


def test_damaged_dump_is_refused_by_the_cli_naming_file_row_and_limit(synth_root, tmp_path, capsys):
    """Fault injection on a freshly written dump: negative widths, and more rows than --max-grasps."""
    from gtg_data.cli.main import main

    dump = tmp_path / "dump"
    _write_dump(dump, synth_root, [0])
    args = ["evaluate", str(dump), "--root", str(synth_root), "--camera", "kinect", "--scenes", "0", "--frames", "0"]
    p = dump_path(dump, scene_id=0, camera="kinect", frame_id=0)
    good = np.load(p)
    bad = good.copy()
    bad[3:, 1] = -0.05  # every width from row 3 on negative: the evaluator's clip would score them 0
    np.save(p, bad)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "0000.npy, row 3: width (column 1) is negative" in err
    assert main(args + ["--skip-invalid"]) == 0
    np.save(p, good)
    assert main(args + ["--max-grasps", str(len(good) - 1)]) == 2
    assert f"{len(good):,} grasps exceed the limit of {len(good) - 1:,} per frame" in capsys.readouterr().err
    assert main(args + ["--max-grasps", str(len(good))]) == 0
