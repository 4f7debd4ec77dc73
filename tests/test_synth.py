"""Synthesizer: round trip through the reader, pose bookkeeping, catalogue, clutter, noise, determinism,
atomic scene writing, user meshes, CLI."""

from __future__ import annotations

import json
import sys
import types

import fcl
import numpy as np
import open3d as o3d
import pytest
import trimesh

from gtg_data.errors import GraspNetFormatError, GtgDataError
from gtg_data.geometry import invert_transform, transform_points
from gtg_data.graspnet import CAMERA_INTRINSICS, GraspNetRoot, baseline_workspace_mask
from gtg_data.synth import FAMILIES, SensorConfig, SynthConfig, make_model, synthesize
from gtg_data.synth.objects import ingest_objects
from gtg_data.synth.render import RenderResult, apply_sensor


class _MeshDistance:
    """Unsigned point-to-surface distance to object models, one open3d scene per model (object frame)."""

    def __init__(self):
        self._scenes = {}

    def __call__(self, root, oid, T, pts):
        if oid not in self._scenes:
            mesh = root.model(oid).mesh
            m = o3d.t.geometry.TriangleMesh()
            m.vertex.positions = o3d.core.Tensor(np.asarray(mesh.vertices, np.float32))
            m.triangle.indices = o3d.core.Tensor(np.asarray(mesh.faces, np.int32))
            self._scenes[oid] = o3d.t.geometry.RaycastingScene()
            self._scenes[oid].add_triangles(m)
        q = transform_points(invert_transform(T), pts).astype(np.float32)
        return self._scenes[oid].compute_distance(o3d.core.Tensor(q)).numpy()


def _frames(root):
    r = GraspNetRoot(root)
    for sid in r.scene_ids:
        for cam in ("kinect", "realsense"):
            c = r.scene(sid).camera(cam)
            for fid in c.frame_ids:
                yield r, c, c.frame(fid)


def test_layout_and_formats(synth_root):
    r = GraspNetRoot(synth_root)
    assert r.scene_ids == [0, 1]
    for sid in r.scene_ids:
        s = r.scene(sid)
        assert 5 <= len(s.object_ids) <= 6 and len(set(s.object_ids)) == len(s.object_ids)
        assert (s.path / "rs_wrt_kn.npy").is_file()
        assert s.cameras == ["kinect", "realsense"]
        for oid in s.object_ids:
            assert (synth_root / "models" / f"{oid:03d}" / "nontextured.ply").is_file()
            assert (synth_root / "models" / f"{oid:03d}" / "textured.obj").is_file()
    for _, cam, f in _frames(synth_root):
        assert cam.frame_ids == [0, 1]
        assert f.depth_raw.dtype == np.uint16 and f.depth_raw.shape == (720, 1280)
        assert f.rgb.shape == (720, 1280, 3) and f.label.shape == (720, 1280)
        fx, fy, cx, cy = CAMERA_INTRINSICS[f.camera]
        np.testing.assert_allclose(f.intrinsics, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
        np.testing.assert_allclose(cam.camK, f.intrinsics)
        assert f.factor_depth == 1000.0
        assert f.object_ids.tolist() == cam.scene.object_ids
        assert f.meta["cls_indexes"].tolist() == [o + 1 for o in cam.scene.object_ids]
        assert f.meta["poses"].dtype == np.float32
        np.testing.assert_array_equal(f.meta["poses"][:, 3, :], np.round(f.meta["poses"][:, 3, :], 4))
        assert set(np.unique(f.label)) <= {0, *[o + 1 for o in f.object_ids]}
        np.testing.assert_array_equal(cam.camera_poses[0], np.eye(4))
        assert cam.camera_poses.shape == (2, 4, 4)


def test_round_trip_points_on_meshes(synth_root):
    """Depth back-projected pixels labelled k lie on object k's mesh posed by the reader (noise off)."""
    checked = 0
    dist = _MeshDistance()
    rng = np.random.default_rng(0)
    for r, _, f in _frames(synth_root):
        pc = f.point_cloud(mask=None)
        for oid in f.object_ids.tolist():
            pts = pc.points[pc.labels == oid]
            if len(pts) < 20:
                continue
            d = dist(r, oid, f.object_poses[oid], pts[rng.choice(len(pts), min(len(pts), 1500), replace=False)])
            assert np.median(d) < 1e-3, (f, oid, np.median(d))
            assert np.percentile(d, 95) < 2e-3
            checked += 1
        # table pixels land on the table plane z = 0 of the table frame
        table = transform_points(f.camera_pose_table, pc.points[pc.labels == -1])
        assert len(table) > 10000
        assert np.median(np.abs(table[:, 2])) < 1e-3
    assert checked >= 30


def test_table_and_camera_poses_agree(synth_root):
    """T_table<-obj = cam0_wrt_table @ camera_poses[N] @ T_camN<-obj is the same in every frame and camera;
    meta and XML poses agree; rs_wrt_kn links the two cameras."""
    r = GraspNetRoot(synth_root)
    for sid in r.scene_ids:
        s = r.scene(sid)
        ref = None
        for cam in ("kinect", "realsense"):
            c = s.camera(cam)
            for fid in c.frame_ids:
                f = c.frame(fid)
                np.testing.assert_allclose(f.camera_pose_table, c.cam0_wrt_table @ c.camera_poses[fid])
                for oid, T in f.object_poses.items():
                    np.testing.assert_allclose(T, f.meta_poses[oid], atol=3e-4)
                tab = f.object_poses_table
                if ref is None:
                    ref = tab
                for oid in s.object_ids:
                    np.testing.assert_allclose(tab[oid], ref[oid], atol=5e-4)
        rig = np.load(s.path / "rs_wrt_kn.npy")
        kn, rs = s.camera("kinect").frame(1), s.camera("realsense").frame(1)
        np.testing.assert_allclose(invert_transform(kn.camera_pose_table) @ rs.camera_pose_table, rig, atol=1e-9)
        # cameras on the cap: 0.4-0.7 m from the look-at point, elevation 30-80 deg
        for f in (kn, s.camera("kinect").frame(0)):
            eye = f.camera_pose_table[:3, 3] - np.array([0, 0, 0.03])
            dist = np.linalg.norm(eye)
            assert 0.4 - 1e-9 <= dist <= 0.7 + 1e-9
            assert 30 - 1e-6 <= np.degrees(np.arcsin(eye[2] / dist)) <= 80 + 1e-6


def test_clutter_rests_without_interpenetration(synth_root):
    r = GraspNetRoot(synth_root)
    for sid in r.scene_ids:
        s = r.scene(sid)
        poses = s.camera("kinect").frame(0).object_poses_table
        objs, gaps = [], []
        for oid in s.object_ids:
            mesh = r.model(oid).mesh
            v = transform_points(poses[oid], mesh.vertices)
            assert abs(v[:, 2].min()) < 1e-3  # resting on the table top
            bvh = fcl.BVHModel()
            bvh.beginModel(len(mesh.vertices), len(mesh.faces))
            bvh.addSubModel(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
            bvh.endModel()
            objs.append(fcl.CollisionObject(bvh, fcl.Transform(poses[oid][:3, :3], poses[oid][:3, 3])))
        for i in range(len(objs)):
            for j in range(i + 1, len(objs)):
                res = fcl.DistanceResult()
                dist = fcl.distance(objs[i], objs[j], fcl.DistanceRequest(), res)
                # the 4-decimal pose rounding moves surfaces by < 0.3 mm
                assert dist > -3e-4 or not fcl.collide(objs[i], objs[j], fcl.CollisionRequest(), fcl.CollisionResult())
                gaps.append(dist)
        assert min(gaps) < 0.01  # some objects touch or nearly touch


@pytest.mark.parametrize("family_index", range(len(FAMILIES)))
def test_catalogue_watertight_and_dense(family_index):
    names = list(FAMILIES)
    assert len(names) >= 10
    c = SynthConfig()
    for k in range(2):
        family, mesh = make_model(family_index + k * len(names), seed=1, config=c)
        assert family == names[family_index]
        assert mesh.is_watertight and mesh.volume > 0
        assert 0.015 <= mesh.extents.max() <= 0.155
        np.testing.assert_allclose(mesh.center_mass, 0, atol=1e-9)
        # scanned-model density: median edge 1-3.5 mm
        med = np.median(mesh.edges_unique_length)
        assert 0.0008 < med < 0.0035, (family, med)
    # deterministic per (seed, id)
    a, b = make_model(family_index, 5, c)[1], make_model(family_index, 5, c)[1]
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_sensor_model():
    H, W = 720, 1280
    rng = np.random.default_rng(0)
    depth = np.full((H, W), 0.6)
    depth[:, 700:] = 0.8  # a depth discontinuity at column 700
    cos = np.full((H, W), 1.0)
    cos[:50] = np.cos(np.deg2rad(80))  # grazing rows
    res = RenderResult(depth=depth, label=np.zeros((H, W), np.int32), rgb=np.zeros((H, W, 3), np.uint8), cos_incidence=cos)
    s = SensorConfig(depth_sigma_coeff=0.003, edge_jump=0.01, edge_dilation_px=1, hole_rate=20, rgb_noise_std=0)
    out, rgb = apply_sensor(res, s, rng)
    assert (out[:50] == 0).all()
    assert (out[60:, 698:702] == 0).all() and (out[60:, 690] > 0).mean() > 0.9
    flat = out[100:, 100:600]
    flat = flat[flat > 0]
    np.testing.assert_allclose(flat.std(), 0.003 * 0.36, rtol=0.05)
    assert 0.0005 < (out[60:] == 0).mean() - 6 * (H - 60) / ((H - 60) * W) < 0.05  # random holes
    exact, _ = apply_sensor(res, SensorConfig(noise=False), rng)
    np.testing.assert_array_equal(exact, depth)


def test_determinism_and_noise(tmp_path):
    kw = dict(num_scenes=1, frames=1, cameras=("realsense",), config=SynthConfig(sdf_dim=32, min_objects=2, max_objects=2))
    synthesize(tmp_path / "a", seed=4, **kw)
    synthesize(tmp_path / "b", seed=4, **kw)
    synthesize(tmp_path / "c", seed=5, **kw)
    synthesize(tmp_path / "d", seed=4, noise=False, **kw)
    f = {k: GraspNetRoot(tmp_path / k).scene(0).camera("realsense").frame(0) for k in "abcd"}
    np.testing.assert_array_equal(f["a"].depth_raw, f["b"].depth_raw)
    np.testing.assert_array_equal(f["a"].rgb, f["b"].rgb)
    np.testing.assert_array_equal(f["a"].label, f["b"].label)
    assert f["a"].paths.annotation.read_text() == f["b"].paths.annotation.read_text()
    assert not np.array_equal(f["a"].depth_raw, f["c"].depth_raw)
    # same scene without noise: same labels, exact depth differs where noise acted, and has fewer holes
    np.testing.assert_array_equal(f["a"].label, f["d"].label)
    valid = (f["a"].depth_raw > 0) & (f["d"].depth_raw > 0)
    diff = f["a"].depth[valid] - f["d"].depth[valid]
    assert 0.0003 < diff.std() < 0.003
    assert (f["a"].depth_raw == 0).sum() > (f["d"].depth_raw == 0).sum()


def test_interrupted_synth_leaves_no_scene(tmp_path, monkeypatch):
    import gtg_data.synth.dataset as mod

    real = mod._write_camera
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # interrupted while writing the second camera
        return real(*args, **kwargs)

    monkeypatch.setattr(mod, "_write_camera", flaky)
    kw = dict(num_scenes=1, frames=1, config=SynthConfig(sdf_dim=32, min_objects=2, max_objects=2))
    with pytest.raises(KeyboardInterrupt):
        synthesize(tmp_path, **kw)
    assert not (tmp_path / "scenes" / "scene_0000").exists()
    assert list((tmp_path / "scenes").iterdir()) == []
    assert GraspNetRoot(tmp_path).scene_ids == []
    monkeypatch.setattr(mod, "_write_camera", real)
    (tmp_path / "scenes" / ".scene_0000.partial-1").mkdir()  # as left by a killed (SIGKILL) run
    assert synthesize(tmp_path, **kw) == [0]
    assert sorted(p.name for p in (tmp_path / "scenes").iterdir()) == ["scene_0000"]
    assert GraspNetRoot(tmp_path).scene_ids == [0]
    with pytest.raises(ValueError, match="already exists"):
        synthesize(tmp_path, **kw)


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="camera"):
        synthesize(tmp_path, cameras=("kinect", "zed"))
    with pytest.raises(ValueError, match="frames"):
        synthesize(tmp_path, frames=0)
    with pytest.raises(ValueError, match="exceed"):
        synthesize(tmp_path, num_scenes=3, first_scene=188)
    with pytest.raises(ValueError, match="min_objects"):
        SynthConfig(sdf_dim=32, min_objects=6, max_objects=5)


def test_user_objects_folder(tmp_path):
    d = tmp_path / "meshes"
    d.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(d / "block.stl")
    trimesh.creation.icosphere(2, radius=0.03).export(d / "ball.ply")
    objs = ingest_objects(d)
    assert [o.name for o in objs] == ["ball", "block"] and objs[1].mesh.is_watertight
    ids = synthesize(tmp_path / "out", num_scenes=1, frames=1, cameras=("kinect",), objects_dir=d, noise=False,
                     config=SynthConfig(sdf_dim=32, min_objects=2, max_objects=2))
    r = GraspNetRoot(tmp_path / "out")
    assert ids == [0] and sorted(r.scene(0).object_ids) == [0, 1]  # sorted file order: ball.ply = 0
    np.testing.assert_allclose(r.model(0).mesh.extents, [0.06, 0.06, 0.06], atol=2e-3)
    assert np.median(r.model(1).mesh.edges_unique_length) < 0.003  # densified to vertex_spacing
    open_box = trimesh.creation.box((0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) > 0)  # a triangular hole: filled
    open_box.export(d / "open.stl")
    synthesize(tmp_path / "out2", num_scenes=1, frames=1, cameras=("kinect",), objects_dir=d, noise=False,
               config=SynthConfig(sdf_dim=32, min_objects=3, max_objects=3))
    assert "filled 1 planar hole" in (tmp_path / "out2" / "models" / "objects.json").read_text()
    with pytest.raises(GraspNetFormatError, match="objects folder not found"):
        synthesize(tmp_path / "out3", objects_dir=tmp_path / "nope")


def test_dense_labels_wiring(tmp_path, monkeypatch):
    calls = []
    fake = types.ModuleType("gtg_data.labels.dense")
    fake.write_dense_labels = lambda root, scene_ids: calls.append((root, list(scene_ids)))
    monkeypatch.setitem(sys.modules, "gtg_data.labels.dense", fake)
    synthesize(tmp_path, num_scenes=1, frames=1, cameras=("kinect",), noise=False, dense_labels=True,
               first_scene=7, config=SynthConfig(sdf_dim=32, min_objects=1, max_objects=1))
    assert calls == [(tmp_path, [7])]
    monkeypatch.setitem(sys.modules, "gtg_data.labels.dense", None)  # module missing -> clear error
    with pytest.raises(GtgDataError, match="gtg_data.labels.dense"):
        synthesize(tmp_path, num_scenes=1, frames=1, cameras=("kinect",), noise=False, dense_labels=True,
                   first_scene=8, config=SynthConfig(sdf_dim=32, min_objects=1, max_objects=1))


def _synth_cli(argv):
    import argparse

    from gtg_data.cli import synth as verb

    parser = argparse.ArgumentParser(prog="gtg-data")
    verb.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["synth", str(out), "--scenes", "1", "--frames", "2", "--seed", "3", "--cameras", "kinect",
            "--no-noise", "--first-scene", "4"]
    toml = tmp_path / "synth.toml"
    toml.write_text("[synth]\nmin_objects = 2\nmax_objects = 2\nsdf_dim = 32\n")
    assert _synth_cli(args + ["--config", str(toml)]) == 0
    c = GraspNetRoot(out).scene(4).camera("kinect")
    assert c.frame_ids == [0, 1] and len(c.scene.object_ids) == 2
    assert "wrote scenes 4..4" in capsys.readouterr().out
    with pytest.raises(ValueError, match="already exists"):
        _synth_cli(args)
    with pytest.raises(ValueError, match="camera"):
        _synth_cli(["synth", str(out), "--cameras", "kinect,zed"])
    toml.write_text("[synth]\nmin_objectz = 2\n")
    with pytest.raises(GtgDataError, match="min_objectz"):
        _synth_cli(args + ["--config", str(toml)])


def test_cli_help():
    from gtg_data.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["synth", "--help"])
    assert exc.value.code == 0


def test_stable_poses_rule():
    from gtg_data.synth.placement import rotations_to_down, stable_poses

    box = trimesh.creation.box((0.10, 0.06, 0.04))
    poses, prob = stable_poses(box)
    assert len(poses) == 6 and np.isclose(prob.sum(), 1)
    heights = np.array([np.ptp(trimesh.transform_points(box.vertices, T)[:, 2]) for T in poses])
    np.testing.assert_allclose(sorted(heights), [0.04, 0.04, 0.06, 0.06, 0.10, 0.10], atol=1e-9)
    # lying on the big 10x6 cm faces (height 4 cm) is the most likely, standing on the 6x4 end the least
    assert prob[np.argmin(heights)] > prob[np.argmax(heights)] * 2
    # a cone with a broad base cannot rest on its tip: every pose puts a wide face down
    cone = trimesh.creation.cone(0.05, 0.04, sections=32)
    for T in stable_poses(cone)[0]:
        v = trimesh.transform_points(cone.vertices, T)
        assert (np.abs(v[:, 2] - v[:, 2].min()) < 1e-9).sum() >= 2
    n = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.6, 0, 0.8]])
    R = rotations_to_down(n)[:, :3, :3]
    np.testing.assert_allclose(np.einsum("pij,pj->pi", R, n), [[0, 0, -1]] * 3, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1, atol=1e-12)


def test_workspace_mask_and_clouds_on_synth(synth_root):
    """Without a mask file the baseline's table-frame box rule applies: it holds every object pixel with
    depth, only pixels with depth, and some table around the objects but not the far table."""
    f = GraspNetRoot(synth_root).scene(0).camera("kinect").frame(0)
    ws = f.workspace_mask
    objects = (f.label > 0) & (f.depth > 0)
    plain = baseline_workspace_mask(f.depth, f.label, f.intrinsics, T_table_cam=f.camera_pose_table, fill_holes=False)
    assert ws[objects].all() and not plain[f.depth == 0].any()
    # the only additions to the plain rule are depth holes inside the workspace (to be inpainted)
    assert (ws >= plain).all() and (f.depth[ws & ~plain] == 0).all()
    table_in = ws & (f.label == 0)
    assert table_in.sum() > 1000 and table_in.sum() < ((f.label == 0) & (f.depth > 0)).sum() / 2
    tab = transform_points(f.camera_pose_table, f.point_cloud(mask="workspace").points)
    obj = transform_points(f.camera_pose_table, f.point_cloud(mask="objects").points)
    assert np.all(tab.min(0) > obj.min(0) - 0.02 - 1e-6) and np.all(tab.max(0) < obj.max(0) + 0.02 + 1e-6)
    pc = f.point_cloud(mask="objects")
    assert len(pc) == objects.sum() and (pc.labels >= 0).all()
    assert set(np.unique(pc.labels)) <= set(f.object_ids.tolist())


def test_synthesized_root_is_marked_synthetic(synth_root):
    from gtg_data.synth.dataset import SYNTH_MARKER, is_synthetic_root

    assert is_synthetic_root(synth_root)
    info = json.loads((synth_root / SYNTH_MARKER).read_text())
    assert set(info["scenes"]) == {"0", "1"}
    assert not is_synthetic_root(synth_root / "scenes")


def test_every_model_gets_a_textured_sdf(synth_root):
    from gtg_data.graspnet.sdf import read_sdf, sdf_grid_frame
    from gtg_data.synth.writer import write_model

    root = GraspNetRoot(synth_root)
    ids = root.model_ids
    assert ids
    for oid in ids:
        m = root.model(oid)
        g = read_sdf(m.sdf_path)
        assert g.dims == (32, 32, 32)  # the fixture's sdf_dim; GraspNet's (and the default) is 100
        origin, res = sdf_grid_frame(m.mesh.bounds, dim=32, padding=5)
        assert g.resolution == pytest.approx(res, rel=1e-6)
        # the object's surface is where the SDF changes sign, and its inside is negative
        assert g.data.min() < 0 < g.data.max()
        assert m.sdf is m.sdf  # lazy and cached
    # a model folder written before SDFs existed gets its textured.sdf added, the rest is kept
    import shutil
    d = synth_root.parent / "old_models"
    shutil.copytree(synth_root / "models", d, dirs_exist_ok=True)
    (d / f"{ids[0]:03d}" / "textured.sdf").unlink()
    write_model(d, ids[0], root.model(ids[0]).mesh, sdf_dim=20, sdf_padding=5)
    assert read_sdf(d / f"{ids[0]:03d}" / "textured.sdf").dims == (20, 20, 20)


def test_marker_keeps_earlier_records_and_a_damaged_one_is_refused(tmp_path):
    from gtg_data.errors import FileError
    from gtg_data.synth.dataset import SYNTH_MARKER

    tiny = dict(num_scenes=1, frames=1, cameras=("kinect",), noise=False,
                config=SynthConfig(sdf_dim=0, min_objects=1, max_objects=1, num_models=2))
    marker = tmp_path / SYNTH_MARKER
    marker.write_text(json.dumps({"generator": "gtg-data synth", "scenes": {"7": {"seed": 5}}}))
    synthesize(tmp_path, seed=1, **tiny)
    assert json.loads(marker.read_text())["scenes"] == {"0": {"seed": 1}, "7": {"seed": 5}}
    for damaged in (b'{"scenes": {"0": {"seed"', b'["not", "an", "object"]', b'{"scenes": [0]}'):
        marker.write_bytes(damaged)
        with pytest.raises(FileError, match=SYNTH_MARKER):
            synthesize(tmp_path, first_scene=1, **tiny)
        assert marker.read_bytes() == damaged  # not replaced
        assert not (tmp_path / "scenes" / "scene_0001").exists()  # refused before anything is written
