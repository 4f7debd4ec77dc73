"""textured.sdf (SDFGen text): round trip, cell order, malformed files, grids built from meshes, make-sdf."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gtg_data.errors import GraspNetFormatError
from gtg_data.graspnet.sdf import SdfGrid, load_sdf, read_sdf, sdf_from_mesh, sdf_grid_frame, write_sdf


def small_grid(shape=(4, 3, 5), seed=0) -> SdfGrid:
    rng = np.random.default_rng(seed)
    data = (rng.random(shape) - 0.5).astype(np.float32) * 0.1
    return SdfGrid(data=data, origin=np.array([-0.0123, 0.004, 1.5]), resolution=0.0025)


def test_round_trip_and_x_fastest_order(tmp_path):
    g = small_grid()
    path = write_sdf(tmp_path / "textured.sdf", g)
    lines = path.read_text().splitlines()
    assert lines[0] == "4 3 5"
    assert [float(x) for x in lines[1].split()] == [-0.0123, 0.004, 1.5] and float(lines[2]) == 0.0025
    assert len(lines) == 3 + 4 * 3 * 5
    i, j, k = 3, 1, 2  # line 4 + i + nx * (j + ny * k) holds cell (i, j, k)
    assert float(lines[3 + i + 4 * (j + 3 * k)]) == pytest.approx(float(g.data[i, j, k]), abs=5e-8)
    r = read_sdf(path)
    assert r.dims == (4, 3, 5) and r.data.dtype == np.float64  # as the evaluator parses them
    np.testing.assert_allclose(r.data, g.data, atol=5.1e-8)
    np.testing.assert_array_equal(r.origin, g.origin)
    assert r.resolution == g.resolution
    assert load_sdf(path) is load_sdf(path)  # cached per process
    assert read_sdf(write_sdf(tmp_path / "b.sdf", r)).content_hash == r.content_hash


@pytest.mark.parametrize("mutate, line", [
    (lambda L: ["4 3"] + L[1:], 1),
    (lambda L: L[:1] + ["0.1 abc 0"] + L[2:], 2),
    (lambda L: L[:2] + ["-1"] + L[3:], 3),
    (lambda L: L[:10] + ["nan?"] + L[11:], 11),
    (lambda L: L[:-2], 3 + 60 - 1),
    (lambda L: L + ["0.5"], 3 + 60 + 1),
])
def test_malformed_files_name_file_and_line(tmp_path, mutate, line):
    path = write_sdf(tmp_path / "textured.sdf", small_grid())
    path.write_text("\n".join(mutate(path.read_text().splitlines())) + "\n")
    with pytest.raises(GraspNetFormatError, match=rf"textured.sdf: line {line}\b"):
        read_sdf(path)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(GraspNetFormatError, match="not found"):
        read_sdf(tmp_path / "none.sdf")


def test_sdf_from_mesh_has_dexnets_frame_and_true_distances():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    g = sdf_from_mesh(mesh, dim=30, padding=5)
    origin, res = sdf_grid_frame(mesh.bounds, dim=30, padding=5)
    assert g.dims == (30, 30, 30) and g.resolution == pytest.approx(np.ptp(mesh.bounds, axis=0).max() / 20)
    np.testing.assert_allclose(g.origin, origin)
    idx = np.argwhere(np.ones(g.dims, bool))
    p = g.to_object(idx)
    true = np.linalg.norm(p, axis=1) - 0.03
    d = g.data.reshape(-1)
    near = np.abs(true) < 3 * g.resolution
    np.testing.assert_allclose(d[near], true[near], atol=1e-3)  # faceting of the icosphere only
    assert np.all(np.sign(d[np.abs(true) > 2e-3]) == np.sign(true[np.abs(true) > 2e-3]))
    far = ~near
    assert np.all(np.abs(d[far] - true[far]) < 1.5 * g.resolution)  # carried-out distances
    exact = sdf_from_mesh(mesh, dim=30, padding=5, exact_band=None)
    np.testing.assert_array_equal(exact.data.reshape(-1)[near], d[near])


def test_make_sdf_cli(tmp_path):
    from gtg_data.cli.main import main

    mesh = trimesh.creation.box(extents=(0.04, 0.05, 0.06))
    obj = tmp_path / "textured.obj"
    mesh.export(obj)
    assert main(["make-sdf", str(obj), "--dim", "24", "--padding", "3"]) == 0
    g = read_sdf(tmp_path / "textured.sdf")
    assert g.dims == (24, 24, 24) and g.resolution == pytest.approx(0.06 / 18)
    assert main(["make-sdf", str(obj), "--dim", "24"]) == 2  # exists: refused without --force


def test_label_hash_follows_the_sdf_files(tmp_path):
    from gtg_data.pipeline.config import config_from_recipe_dict

    root = tmp_path / "root"
    (root / "scenes").mkdir(parents=True)
    (root / "models" / "000").mkdir(parents=True)
    write_sdf(root / "models" / "000" / "textured.sdf", small_grid())
    sdf = config_from_recipe_dict({"root": str(root)})
    mesh = config_from_recipe_dict({"root": str(root), "label": {"contacts": "mesh"}})
    h_sdf, h_mesh = sdf.label_config_hash(), mesh.label_config_hash()
    assert h_sdf != h_mesh  # the contact model is part of the label settings
    write_sdf(root / "models" / "000" / "textured.sdf", small_grid(shape=(4, 4, 4), seed=1))
    assert sdf.label_config_hash() != h_sdf  # a changed SDF relabels
    assert mesh.label_config_hash() == h_mesh  # ... but not the mesh model's labels
    assert sdf.candidate_config_hash() == mesh.candidate_config_hash()


def test_make_sdf_many_meshes_into_a_folder(tmp_path):
    from gtg_data.cli.main import main

    for name in ("000", "001"):
        (tmp_path / name).mkdir()
        trimesh.creation.icosphere(subdivisions=1, radius=0.02).export(tmp_path / name / "textured.obj")
    objs = [str(tmp_path / n / "textured.obj") for n in ("000", "001")]
    assert main(["make-sdf", *objs, "--dim", "16", "--padding", "2", "--out", str(tmp_path / "out")]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["000_textured.sdf", "001_textured.sdf"]


def test_store_meta_records_the_contact_model_and_sdf_hashes(tmp_path, capsys):
    from gtg_data.cli.main import main
    from gtg_data.graspnet.sdf import sdf_file_hash
    from gtg_data.pipeline import sink
    from gtg_data.pipeline.config import config_from_recipe_dict
    from gtg_data.store import open_store

    root = tmp_path / "root"
    (root / "scenes").mkdir(parents=True)
    (root / "models" / "000").mkdir(parents=True)
    f = write_sdf(root / "models" / "000" / "textured.sdf", small_grid())
    store = tmp_path / "s.zarr"
    cfg = config_from_recipe_dict({"root": str(root), "store": str(store)})
    sink.open_writer(str(store), cfg)
    assert open_store(store).meta.label_inputs == {"contacts": "sdf", "sdf": {"000": sdf_file_hash(f)}}
    write_sdf(f, small_grid(shape=(4, 4, 4), seed=1))  # a new SDF: recorded once the next run holds the lock
    w = sink.open_writer(str(store), cfg)
    w.acquire_lock(heartbeat=False)
    w.release_lock()
    assert open_store(store).meta.label_inputs["sdf"] == {"000": sdf_file_hash(f)}
    mesh = config_from_recipe_dict({"root": str(root), "store": str(store), "label": {"contacts": "mesh"}})
    w = sink.open_writer(str(store), mesh)
    w.acquire_lock(heartbeat=False)
    w.release_lock()
    assert open_store(store).meta.label_inputs == {"contacts": "mesh"}
    w = sink.open_writer(str(store), cfg)
    w.acquire_lock(heartbeat=False)
    w.release_lock()
    assert main(["info", str(store)]) == 0
    assert "labels       contacts sdf on 1 textured.sdf files" in capsys.readouterr().out
