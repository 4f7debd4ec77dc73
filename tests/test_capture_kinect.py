"""Simulated Kinect v1: noise statistics against sigma_Z = 1.43e-3 Z^2, quantisation, shadows, range, cloud prep."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from gtg_data.capture import (
    BURRUS_DISPARITY,
    CameraError,
    CloudProcessConfig,
    FreenectKinect,
    KinectV1Config,
    SimulatedKinect,
    apply_kinect_noise,
    depth_sigma,
    load_calibration,
    look_at,
    process_capture,
    raw_to_metres,
    render_depth,
    weighted_knn_denoise,
)
from gtg_data.errors import SchemaError

DOWN = look_at([0, 0, 0], [0, 0, -1], up=(0, 1, 0))  # optical z along base -z


def _tilted_plane(z_centre: float, slope: float = 0.02) -> trimesh.Trimesh:
    plane = trimesh.creation.box([4, 4, 0.001])
    R = trimesh.transformations.rotation_matrix(np.arctan(slope), [0, 1, 0])
    plane.apply_transform(R)
    plane.apply_translation([0, 0, -z_centre])
    return plane


@pytest.mark.parametrize("z", [0.8, 2.0])
def test_noise_std_matches_model(z):
    cfg = KinectV1Config().scaled(0.5)
    exact = render_depth([_tilted_plane(z)], DOWN, replace(cfg, noise=False, quantise=False)).depth
    rng = np.random.default_rng(1)
    noisy = apply_kinect_noise(exact, cfg, rng)
    ok = (noisy > 0) & (exact > 0)
    rel = (noisy[ok] - exact[ok]) / exact[ok] ** 2  # residual normalised by Z^2
    assert ok.mean() > 0.99
    assert np.std(rel) == pytest.approx(1.43e-3, rel=0.08)  # sigma_Z = 1.43e-3 Z^2
    assert abs(np.mean(rel)) < 2e-4
    np.testing.assert_allclose(depth_sigma(z, config=cfg), 1.425e-3 * z * z, rtol=1e-6)


def test_quantisation_steps_are_integer_codes():
    cfg = KinectV1Config()
    z = np.linspace(0.7, 1.2, 20000)
    out = apply_kinect_noise(z, replace(cfg, noise=False), np.random.default_rng(0))
    kd = cfg.disparity.to_raw(out)
    np.testing.assert_allclose(kd, np.rint(kd), atol=1e-3)  # every output is an integer raw code
    steps = np.diff(np.unique(out))
    zz = np.unique(out)[1:]
    # one raw step is dZ ~ k Z^2 (2.85e-3 Z^2): 2.9 mm at 1 m
    np.testing.assert_allclose(steps, cfg.disparity_k * zz**2, rtol=0.02)


def test_range_limits_and_near_parameter():
    z = np.array([0.3, 0.45, 0.6, 1.0, 4.0, 5.0])
    out = apply_kinect_noise(z, KinectV1Config(noise=False), np.random.default_rng(0))
    assert (out[[0, 1, 5]] == 0).all() and (out[[2, 3, 4]] > 0).all()
    out2 = apply_kinect_noise(z, KinectV1Config(noise=False, near_m=0.7), np.random.default_rng(0))
    assert out2[2] == 0 and out2[3] > 0
    with pytest.raises(ValueError, match="near_m"):
        KinectV1Config(near_m=5.0)


def test_projector_shadow_band_width():
    cfg = KinectV1Config(noise=False, quantise=False)
    plane = trimesh.creation.box([3, 3, 0.01])
    plane.apply_translation([0, 0, -0.855])
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    box.apply_translation([0, 0, -0.8])
    r = render_depth([plane, box], DOWN, cfg)
    z = np.where(r.projector_visible, r.depth, 0.0)[240]
    holes = np.nonzero(z == 0)[0]
    expected = cfg.fx * cfg.projector_baseline * (1 / 0.75 - 1 / 0.85)  # robot.md §1 band width
    assert abs(len(holes) - expected) <= 1.5
    assert (np.diff(holes) == 1).all()  # one contiguous band
    box_cols = np.nonzero(np.abs(r.depth[240] - 0.75) < 1e-3)[0]
    assert holes.max() + 1 == box_cols.min()  # on the side away from the projector (-x)


def test_simulated_capture_labels_and_rgb():
    cfg = KinectV1Config().scaled(0.25)
    plane = trimesh.creation.box([3, 3, 0.01])
    plane.apply_translation([0, 0, -0.855])
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    box.apply_translation([0, 0, -0.8])
    cam = SimulatedKinect(DOWN, config=cfg, seed=0)
    cam.set_scene([plane, box], colors=[[100, 100, 100], [200, 0, 0]], labels=[-1, 4])
    cap = cam.capture()
    assert cap.depth.shape == (120, 160) and cap.rgb.shape == (120, 160, 3)
    assert set(np.unique(cap.label)) == {0, 5}
    assert cap.rgb[cap.label == 5, 0].mean() > cap.rgb[cap.label == 0, 0].mean()
    assert cam.capture().index == 1


def test_raw_to_metres_burrus():
    raw = np.array([0, 600, 800, 2047], np.uint16)
    z = raw_to_metres(raw)
    assert z[-1] == 0 and z[0] == 0  # 2047 = no reading; kd 0 gives 0.3 m < near limit
    assert z[1] == pytest.approx(1 / (3.3309495161 - 0.0030711016 * 600), rel=1e-6)
    assert BURRUS_DISPARITY.to_metres(np.array([1100.0]))[0] == 0.0  # 1/z <= 0: invalid, not negative


def test_freenect_missing_and_unopenable():
    try:
        import freenect  # noqa: F401
    except ImportError:
        with pytest.raises(CameraError, match="freenect"):
            FreenectKinect()

    class NoDevice:
        DEPTH_11BIT = 0

        @staticmethod
        def sync_get_depth(index, fmt):
            return None

    with pytest.raises(CameraError, match="could not be opened"):
        FreenectKinect(module=NoDevice).capture()


def test_calibration_files(tmp_path):
    with pytest.raises(SchemaError, match="calibration file not found"):
        load_calibration(tmp_path / "nope.toml")
    T = look_at([0.1, -0.4, 0.1], [0, 0, -0.6])
    (tmp_path / "c.json").write_text(json.dumps({"camera_to_base": T.tolist()}))
    np.testing.assert_allclose(load_calibration(tmp_path / "c.json").camera_to_base, T)
    rows = ",\n".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in T)
    (tmp_path / "c.toml").write_text(f"camera_to_base = [\n{rows}\n]\n")
    np.testing.assert_allclose(load_calibration(tmp_path / "c.toml").camera_to_base, T)
    (tmp_path / "bad.json").write_text(json.dumps({"camera_to_base": (2 * T).tolist()}))
    with pytest.raises(SchemaError, match="rigid"):
        load_calibration(tmp_path / "bad.json")


def test_weighted_knn_denoise_reduces_noise_and_drops_outliers():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.1, 0.1, (4000, 2))
    pts = np.column_stack([xy, rng.normal(0, 0.002, 4000)])
    pts = np.vstack([pts, [[0.0, 0.0, 0.3]]])  # a flying pixel
    out = weighted_knn_denoise(pts, k=10)
    assert len(out) == 4000 and out[:, 2].max() < 0.05
    assert out[:, 2].std() < 0.6 * 0.002


def test_process_capture_in_base_frame():
    cfg = KinectV1Config().scaled(0.5)
    T = look_at([0, -0.4, 0.1], [0, 0, -0.58])
    table = trimesh.creation.box([1, 1, 0.02])
    table.apply_translation([0, 0, -0.59])
    cam = SimulatedKinect(T, config=cfg, seed=0)
    cam.set_scene([table])
    cloud = process_capture(cam.capture(), config=CloudProcessConfig())
    assert len(cloud) > 1000
    assert abs(np.median(cloud[:, 2]) + 0.58) < 0.002  # table top at z = -0.58 in the base frame
    vox = np.floor((cloud - cloud.min(0)) / 0.002)
    assert len(np.unique(vox, axis=0)) >= 0.9 * len(cloud)  # ~one point per 2 mm voxel


def test_graspnet_frame_as_source(graspnet_example_dir):
    from gtg_data.capture import GraspNetFrameSource
    from gtg_data.graspnet import load_frame_dir

    frame = load_frame_dir(graspnet_example_dir)
    caps = list(GraspNetFrameSource([frame], camera_to_base=np.eye(4)))
    assert len(caps) == 1
    cap = caps[0]
    assert cap.depth.shape == (720, 1280) and cap.rgb.shape == (720, 1280, 3)
    np.testing.assert_allclose(cap.intrinsics, frame.intrinsics)
    cloud = process_capture(cap, config=CloudProcessConfig(crop=False, voxel_size=0.004))
    assert len(cloud) > 1000 and np.isfinite(cloud).all()
