"""`[candidates.gpg] sample_on` is decided in one place (candidates.sampling.gpg_samples) that every caller
goes through: generate_gpg, `gtg-data candidates --cloud` and `gtg-data predict --cloud` (predict_cloud)."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.config import override
from gtg_data.pipeline import PipelineConfig
from gtg_data.testing.scenes import box_mesh, surface_points

TABLE_Z = 0.6  # camera 0.6 m above the table, looking straight down


def _table_and_box():
    """Camera-frame cloud: a 30 x 30 cm table (3 mm grid) with a 4 x 8 x 10 cm box standing on it; and the
    height of each point above the table."""
    g = np.arange(-0.15, 0.15, 0.003)
    x, y = np.meshgrid(g, g)
    table = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    box = surface_points(box_mesh(), 6000, seed=1) + [0.0, 0.0, 0.05]
    box = box[box[:, 2] > 0.002]  # no bottom face
    pts_table = np.concatenate([table, box])  # table frame, z up
    cam = pts_table * [1.0, -1.0, -1.0] + [0.0, 0.0, TABLE_Z]  # rotated 180 deg about x: z = depth
    return cam.astype(np.float32), pts_table[:, 2]


def _recipe(sample_on: str) -> PipelineConfig:
    return override(PipelineConfig(), {"candidates.gpg.num_samples": 40, "candidates.gpg.sample_on": sample_on})


def _sample_heights(cs, cloud_pts):
    """Height above the table of each candidate's sample point (looked up in the input cloud)."""
    from scipy.spatial import cKDTree

    pts, height = _table_and_box()
    sample_xyz = cloud_pts[cs.provenance["sample_index"]]
    _, nearest = cKDTree(pts).query(sample_xyz)
    return height[nearest]


def test_cloud_candidates_sample_only_object_points_with_objects():
    from gtg_data.candidates import prepare_cloud
    from gtg_data.predict import cloud_candidates

    pts, _ = _table_and_box()
    prepared = prepare_cloud(pts, PipelineConfig().candidates.cloud).points
    objects = cloud_candidates(pts, _recipe("objects"), seed=3)
    everywhere = cloud_candidates(pts, _recipe("cloud"), seed=3)
    assert len(objects) > 0 and len(everywhere) > 0
    assert (_sample_heights(objects, prepared) > 0.01).all()  # only points off the table plane
    assert (_sample_heights(everywhere, prepared) < 0.005).any()  # the whole cloud: table samples too


def test_predict_cloud_honours_sample_on():
    from gtg_data.model import Ensemble, GtGNet
    from gtg_data.predict import PredictConfig, cloud_candidates, predict_cloud

    pts, _ = _table_and_box()
    ens = Ensemble([GtGNet()])
    for sample_on in ("objects", "cloud"):
        recipe = _recipe(sample_on)
        got, _ = predict_cloud(pts, ens, recipe, config=PredictConfig(seed=3, plot_top=0))
        want = cloud_candidates(pts, recipe, seed=3).grasps.array[:, 1:]
        assert len(got) == len(want) > 0
        key = np.lexsort(want.T[::-1])
        got_rows = got.array[:, 1:][np.lexsort(got.array[:, 1:].T[::-1])]
        np.testing.assert_array_equal(got_rows, want[key])  # exactly the candidates of those samples, scored
    objects, _ = predict_cloud(pts, ens, _recipe("objects"), config=PredictConfig(seed=3, plot_top=0))
    everywhere, _ = predict_cloud(pts, ens, _recipe("cloud"), config=PredictConfig(seed=3, plot_top=0))
    assert objects.translations[:, 2].mean() < everywhere.translations[:, 2].mean()  # nearer the camera: on the box


def test_candidates_cli_cloud_objects(tmp_path, capsys):
    from gtg_data.cli.main import main

    pts, height = _table_and_box()
    np.save(tmp_path / "c.npy", pts)
    out = tmp_path / "out"
    assert main(["candidates", "--cloud", str(tmp_path / "c.npy"), "--out", str(out), "--num-samples", "30",
                 "--sample-on", "objects", "--no-inpaint", "--max-plot", "5"]) == 0
    import json

    import pyarrow.parquet as pq

    used = json.loads((out / "config.json").read_text())["config"]["candidates"]
    assert used["gpg"]["sample_on"] == "objects" and used["gpg"]["num_samples"] == 30
    assert used["use_inpainted"] is False
    from gtg_data.candidates import prepare_cloud

    prepared = prepare_cloud(pts.astype(np.float64), PipelineConfig().candidates.cloud).points
    idx = pq.read_table(out / "provenance.parquet").column("sample_index").to_numpy()
    assert len(idx) > 0

    class _CS:
        provenance = {"sample_index": idx}

    assert (_sample_heights(_CS, prepared) > 0.01).all()


def test_unknown_sample_on_is_refused():
    with pytest.raises(ValueError, match="sample_on"):
        _recipe("table")
