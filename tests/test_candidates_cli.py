"""`gtg-data candidates` end to end on a small synthetic cloud and on the shared GraspNet example frame."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from gtg_data.candidates import cloud_from_depth
from gtg_data.candidates.raycast import render_depth
from gtg_data.cli.main import main
from gtg_data.testing.images import ink_share, read_png, saturated

K = np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]])


@pytest.fixture(scope="module")
def cloud_file(tmp_path_factory):
    table = trimesh.creation.box((0.3, 0.3, 0.02))
    table.apply_translation((0, 0, 0.51))
    box = trimesh.creation.box((0.04, 0.06, 0.06))
    box.apply_translation((0.0, 0.0, 0.47))
    pts = cloud_from_depth(render_depth([table, box], K, 120, 160), K)
    path = tmp_path_factory.mktemp("cloud") / "cloud.npy"
    np.save(path, pts.astype(np.float32))
    return path


def test_cli_gpg_on_cloud(cloud_file, tmp_path):
    out = tmp_path / "gpg"
    assert main(["candidates", "--cloud", str(cloud_file), "--out", str(out), "--num-samples", "40", "--seed", "1"]) == 0
    grasps = np.load(out / "candidates.npy")
    assert grasps.dtype == np.float32 and grasps.ndim == 2 and grasps.shape[1] == 17 and len(grasps) > 0
    prov = pq.read_table(out / "provenance.parquet")
    assert prov.num_rows == len(grasps) and "antipodal_full" in prov.column_names
    img = read_png(out / "candidates.png")
    assert saturated(img, 0.35) > 300 and ink_share(img) > 0.05  # the class-coloured grippers on the cloud
    assert np.allclose(grasps[:, 3], 0.04)


def test_cli_topdown_on_cloud(cloud_file, tmp_path):
    out = tmp_path / "td"
    assert main(["candidates", "--cloud", str(cloud_file), "--out", str(out), "--mode", "topdown"]) == 0
    grasps = np.load(out / "candidates.npy")
    assert len(grasps) > 0 and np.allclose(grasps[:, 1], 0.10)
    # approach straight down onto the fitted table plane: camera +z (the table normal points at the camera)
    approach = grasps[:, 4:13].reshape(-1, 3, 3)[:, :, 0]
    assert np.allclose(approach, [0, 0, 1], atol=1e-3)


def test_cli_bad_input(tmp_path, capsys):
    assert main(["candidates", "--out", str(tmp_path)]) == 2
    assert "exactly one input" in capsys.readouterr().err
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((4, 2)))
    assert main(["candidates", "--cloud", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "(N, 3)" in capsys.readouterr().err


def test_cli_example_frame(tmp_path, graspnet_example_dir):
    out = tmp_path / "ex"
    cfg = tmp_path / "crop.toml"  # crop to the middle of the table (speed) and exercise --config
    cfg.write_text("[candidates.cloud]\nworkspace_min = [-0.12, -0.12, 0.3]\nworkspace_max = [0.12, 0.12, 0.7]\n")
    args = ["candidates", "--frame-dir", str(graspnet_example_dir), "--out", str(out),
            "--num-samples", "40", "--config", str(cfg)]
    assert main(args) == 0
    grasps = np.load(out / "candidates.npy")
    src = pq.read_table(out / "provenance.parquet").column("source").to_numpy()
    assert len(grasps) > 0 and set(np.unique(src)) <= {0, 1}
    assert (src == 1).any()  # the real frame has missing depth inside the workspace
    t = grasps[:, 13:16]
    assert np.all(np.abs(t[:, :2]) < 0.12 + 0.12)  # candidates near the cropped cloud
    assert "workspace_min" in (out / "config.json").read_text()
