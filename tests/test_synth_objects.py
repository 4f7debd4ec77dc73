"""User object folders for `synth --objects`: seams, units, repairs, refusals listed at once, objects.json,
nothing written on failure. The mesh fixtures are made here: a box exported with split UV seams, an STL in
millimetres, an open cylinder, a union of two overlapping boxes."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh

from gtg_data.errors import GraspNetFormatError, ObjectsError
from gtg_data.graspnet import GraspNetRoot
from gtg_data.graspnet.models import load_mesh
from gtg_data.labels.schema import load_schema, validate
from gtg_data.synth import SynthConfig, synthesize
from gtg_data.synth.objects import ObjectsConfig, ObjectSpec, choose_scale, ingest_objects, inspect_objects


def seam_box_obj(path: Path, ext=(0.05, 0.04, 0.03)) -> None:
    """OBJ box whose 6 sides each have their own 4 vertices and UVs (split along texture seams, as exported)."""
    h = np.asarray(ext) / 2
    vs, vts, fs, vi = [], [], [], 1
    for axis in range(3):
        for sign in (-1, 1):
            u, v = [a for a in range(3) if a != axis]
            quad = []
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign * h[axis], su * h[u], sv * h[v]
                quad.append(p)
            quad = np.array(quad)
            if np.cross(quad[1] - quad[0], quad[2] - quad[0]) @ (np.eye(3)[axis] * sign) < 0:
                quad = quad[::-1]
            for p, t in zip(quad, ((0, 0), (1, 0), (1, 1), (0, 1))):
                vs.append("v {} {} {}".format(*p))
                vts.append("vt {} {}".format(*t))
            fs += [f"f {vi}/{vi} {vi + 1}/{vi + 1} {vi + 2}/{vi + 2}", f"f {vi}/{vi} {vi + 2}/{vi + 2} {vi + 3}/{vi + 3}"]
            vi += 4
    path.write_text("\n".join(vs + vts + fs) + "\n")


def open_cylinder(radius=0.03, height=0.1) -> trimesh.Trimesh:
    c = trimesh.creation.cylinder(radius, height, sections=32)
    c.update_faces(np.abs(c.face_normals[:, 2]) < 0.9)  # both caps removed: a tube
    c.remove_unreferenced_vertices()
    return c


def two_boxes() -> trimesh.Trimesh:
    a = trimesh.creation.box((0.06, 0.04, 0.04))
    b = trimesh.creation.box((0.04, 0.06, 0.04))
    b.apply_translation((0.02, 0.02, 0.01))  # overlaps a by 3 x 3 x 3 cm
    return trimesh.util.concatenate([a, b])


@pytest.fixture
def fixtures_dir(tmp_path) -> Path:
    d = tmp_path / "meshes"
    d.mkdir()
    seam_box_obj(d / "seam_box.obj")
    trimesh.creation.box((50, 40, 30)).export(d / "block_mm.stl")
    open_cylinder().export(d / "tube.stl")
    two_boxes().export(d / "two_boxes.ply")
    return d


def test_fixture_folder_accepted_and_repaired(fixtures_dir):
    assert not load_mesh(fixtures_dir / "seam_box.obj", process=False).is_watertight  # really split at seams
    objs = {o.file: o for o in ingest_objects(fixtures_dir)}
    assert sorted(objs) == ["block_mm.stl", "seam_box.obj", "tube.stl", "two_boxes.ply"]
    seam = objs["seam_box.obj"]
    assert seam.watertight and seam.repaired is None and len(seam.mesh.vertices) == 8
    np.testing.assert_allclose(seam.mesh.volume, 0.05 * 0.04 * 0.03, rtol=1e-9)
    mm = objs["block_mm.stl"]
    assert mm.scale == 0.001 and mm.units == "mm (auto)" and mm.repaired is None
    np.testing.assert_allclose(sorted(mm.mesh.extents), [0.03, 0.04, 0.05], atol=1e-12)
    tube = objs["tube.stl"]
    assert not tube.watertight and "filled 2 planar hole(s)" in tube.repaired and tube.mesh.is_watertight
    np.testing.assert_allclose(tube.mesh.volume, np.pi * 0.03 ** 2 * 0.1, rtol=0.02)  # 32-gon prism
    union = objs["two_boxes.ply"]
    assert union.watertight and "union of 2" in union.repaired
    assert len(union.mesh.split(only_watertight=False)) == 1
    np.testing.assert_allclose(union.mesh.volume, 2 * 0.06 * 0.04 * 0.04 - 0.03 ** 3, rtol=1e-6)
    for o in objs.values():
        assert o.mesh.is_watertight and o.mesh.is_winding_consistent and o.mesh.volume > 0


def test_every_problem_listed_and_nothing_written(fixtures_dir, tmp_path):
    trimesh.creation.icosphere(3, radius=0.225).export(fixtures_dir / "lemon_45cm.stl")  # 45 cm in metres
    bent = open_cylinder()  # a hole that is not planar: lift half of the top rim
    v = bent.vertices.copy()
    v[(v[:, 2] > 0) & (v[:, 0] > 0), 2] += 0.02
    trimesh.Trimesh(v, bent.faces).export(fixtures_dir / "bent_tube.stl")
    far = trimesh.util.concatenate([trimesh.creation.box((0.03,) * 3),
                                    trimesh.creation.box((0.03,) * 3).apply_translation((0.1, 0, 0))])
    far.export(fixtures_dir / "apart.ply")
    (fixtures_dir / "empty.stl").write_text("solid empty\nendsolid empty\n")
    out = tmp_path / "root"
    with pytest.raises(ObjectsError) as err:
        synthesize(out, num_scenes=1, frames=1, cameras=("kinect",), objects_dir=fixtures_dir, noise=False)
    msg = str(err.value)
    assert "4 problem(s)" in msg and "nothing was written" in msg
    assert "lemon_45cm.stl: largest extent" in msg and "45 cm" in msg and "--scale" in msg
    assert "bent_tube.stl" in msg and "not planar" in msg
    assert "apart.ply" in msg and "separate pieces" in msg
    assert "empty.stl" in msg
    assert not out.exists()  # validated before anything is written
    again = pickle.loads(pickle.dumps(err.value))
    assert again.problems == err.value.problems
    with pytest.raises(ObjectsError, match="repair is off"):
        ingest_objects(fixtures_dir, ObjectsConfig(repair=False))


def test_units_and_objects_toml(fixtures_dir):
    cfg = ObjectsConfig()
    assert choose_scale(0.05, ObjectSpec("a", "a"), cfg)[:2] == (1.0, "m (auto)")
    assert choose_scale(5.0, ObjectSpec("a", "a"), cfg)[:2] == (0.01, "cm (auto)")
    s, how, warn = choose_scale(15.0, ObjectSpec("a", "a"), cfg)  # 15 cm or 1.5 cm: ambiguous, warned
    assert s == 0.01 and warn and "ambiguous" in warn[0]
    assert choose_scale(3.0, ObjectSpec("a", "a"), ObjectsConfig(scale=0.02))[0] == 0.02
    assert choose_scale(3.0, ObjectSpec("a", "a", units="mm"), ObjectsConfig(units="cm"))[0] == 0.001
    (fixtures_dir / "objects.toml").write_text(
        '[[object]]\nfile = "block_mm.stl"\nscale = 0.002\nname = "brick"\n')
    objs = {o.file: o for o in ingest_objects(fixtures_dir)}
    assert objs["block_mm.stl"].name == "brick" and objs["block_mm.stl"].scale == 0.002
    assert objs["block_mm.stl"].units == "scale 0.002 (objects.toml)"
    (fixtures_dir / "objects.toml").write_text(
        '[[object]]\nfile = "nope.stl"\n[[object]]\nfile = "tube.stl"\nscael = 2\n')
    with pytest.raises(ObjectsError) as err:
        ingest_objects(fixtures_dir)
    assert "nope.stl" in str(err.value) and "scael" in str(err.value)
    _, problems, rows = inspect_objects(fixtures_dir)
    assert len(problems) == 2 and [r[1] for r in rows].count("refused") == 0


def test_synthesize_writes_objects_json(fixtures_dir, tmp_path):
    out = tmp_path / "root"
    ids = synthesize(out, num_scenes=1, frames=1, cameras=("kinect",), objects_dir=fixtures_dir, noise=False,
                     config=SynthConfig(sdf_dim=32, min_objects=4, max_objects=4))
    doc = json.loads((out / "models" / "objects.json").read_text())
    validate(doc, load_schema("objects.schema.json"), "objects.json")
    rows = {o["file"]: o for o in doc["objects"]}
    assert doc["format_version"] == 2 and doc["refused"] == [] and [o["id"] for o in doc["objects"]] == [0, 1, 2, 3]
    assert rows["block_mm.stl"]["scale"] == 0.001 and rows["tube.stl"]["repaired"].startswith("filled")
    assert rows["tube.stl"]["watertight"] is False and rows["seam_box.obj"]["watertight"] is True
    np.testing.assert_allclose(rows["two_boxes.ply"]["volume"], 2 * 0.06 * 0.04 * 0.04 - 0.03 ** 3, rtol=1e-6)
    assert set(rows["seam_box.obj"]) >= {"file", "scale", "watertight", "repaired", "extents", "volume", "faces"}
    r = GraspNetRoot(out)
    assert ids == [0] and sorted(r.scene(0).object_ids) == [0, 1, 2, 3]
    np.testing.assert_allclose(sorted(r.model(0).mesh.extents), [0.03, 0.04, 0.05], atol=2e-3)  # block_mm
    assert json.loads((out / "gtg_synth.json").read_text())["scenes"] == {"0": {"seed": 0}}
    # another object set into the same root is refused: the written models' ids depend on it
    (fixtures_dir / "objects.toml").write_text('[[object]]\nfile = "tube.stl"\nscale = 0.5\n')
    with pytest.raises(GraspNetFormatError, match="another objects folder"):
        synthesize(out, num_scenes=1, frames=1, cameras=("kinect",), objects_dir=fixtures_dir, first_scene=1)
    assert not (out / "scenes" / "scene_0001").exists()


def test_cli_check_and_units(fixtures_dir, tmp_path, capsys):
    from gtg_data.cli.main import main

    assert main(["synth", str(tmp_path / "x"), "--objects", str(fixtures_dir), "--check"]) == 0
    text = capsys.readouterr().out
    assert "4 file(s): 2 accepted as given, 2 repaired, 0 refused" in text and not (tmp_path / "x").exists()
    assert main(["synth", str(tmp_path / "x"), "--objects", str(fixtures_dir), "--check", "--units", "m"]) == 1
    text = capsys.readouterr().out
    assert "block_mm.stl" in text and "refused" in text and "50 m" not in text and "5e+03 cm" in text
    assert main(["synth", str(tmp_path / "x"), "--objects", str(fixtures_dir), "--units", "m", "--scale", "2"]) != 0
    assert "not both" in capsys.readouterr().err


def t_junction_box(ext=(0.06, 0.05, 0.04)) -> trimesh.Trimesh:
    """A watertight box as many STL exports write it: one edge split by a vertex on one side only, the
    T-junction closed by a zero-area face (dropping that face would open the surface)."""
    b = trimesh.creation.box(ext)
    v, f = b.vertices.copy(), b.faces.copy()
    edges = {}
    for fi, tri in enumerate(f):
        for k in range(3):
            edges.setdefault(tuple(sorted((tri[k], tri[(k + 1) % 3]))), []).append(fi)
    (a, c), (f1, _) = next((e, o) for e, o in edges.items() if len(o) == 2)
    m = len(v)
    v = np.vstack([v, (v[a] + v[c]) / 2])
    t = list(f[f1])
    i = next(x for x in t if x not in (a, c))
    if t[(t.index(a) + 1) % 3] == c:
        new = [[a, m, i], [m, c, i], [a, c, m]]
    else:
        new = [[c, m, i], [m, a, i], [c, a, m]]
    return trimesh.Trimesh(v, np.vstack([np.delete(f, f1, axis=0), new]), process=False)


def test_watertight_stl_with_zero_area_faces_kept_watertight(tmp_path):
    d = tmp_path / "m"
    d.mkdir()
    t_junction_box().export(d / "tjunction.stl")
    raw = load_mesh(d / "tjunction.stl", process=False)
    merged = raw.copy()
    merged.merge_vertices()
    assert merged.is_watertight and (~merged.nondegenerate_faces()).sum() == 1  # the fixture as intended
    (o,) = ingest_objects(d)
    assert o.watertight and o.repaired is None  # as given: not opened by the clean-up, nothing to repair
    assert o.mesh.is_watertight and o.mesh.is_winding_consistent
    np.testing.assert_allclose(o.mesh.volume, 0.06 * 0.05 * 0.04, rtol=1e-6)  # STL: float32


def test_skip_refused_goes_on_and_records(fixtures_dir, tmp_path, capsys):
    from gtg_data.cli.main import main

    (fixtures_dir / "broken.stl").write_text("solid broken\nendsolid broken\n")
    out = tmp_path / "strict"
    with pytest.raises(ObjectsError, match="broken.stl"):  # strict by default
        synthesize(out, num_scenes=1, frames=1, cameras=("kinect",), objects_dir=fixtures_dir, noise=False)
    assert not out.exists()
    out = tmp_path / "root"
    assert main(["synth", str(out), "--objects", str(fixtures_dir), "--skip-refused", "--scenes", "1", "--frames",
                 "1", "--cameras", "kinect", "--no-noise"]) == 0
    text = capsys.readouterr().out
    assert "4 accepted" in text and "1 refused and left out (broken.stl" in text
    doc = json.loads((out / "models" / "objects.json").read_text())
    validate(doc, load_schema("objects.schema.json"), "objects.json")
    assert [o["file"] for o in doc["objects"]] == ["block_mm.stl", "seam_box.obj", "tube.stl", "two_boxes.ply"]
    assert [r["file"] for r in doc["refused"]] == ["broken.stl"] and "holds no" in doc["refused"][0]["reason"]
    only_bad = tmp_path / "bad"
    only_bad.mkdir()
    (only_bad / "broken.stl").write_text("solid broken\nendsolid broken\n")
    with pytest.raises(ObjectsError, match="no usable object"):
        ingest_objects(only_bad, ObjectsConfig(skip_refused=True))


def test_graspable_size_warnings_name_the_fix(tmp_path):
    d = tmp_path / "m"
    d.mkdir()
    trimesh.creation.box((2, 2, 0.2)).export(d / "plate.stl")  # 2 x 2 x 0.2 cm as cm: small, 2 mm thick
    trimesh.creation.box((0.3, 0.25, 0.2)).export(d / "crate.stl")  # 20 cm at its thinnest: wider than the jaws
    trimesh.creation.box((0.05, 0.04, 0.03)).export(d / "block.stl")
    tray = trimesh.boolean.difference([trimesh.creation.box((0.12, 0.1, 0.04)),
                                       trimesh.creation.box((0.116, 0.096, 0.04)).apply_translation((0, 0, 0.002))],
                                      engine="manifold")
    tray.export(d / "tray.stl")  # a 2 mm-walled tray of a plausible size: only the walls are odd
    trimesh.creation.box((12, 8, 6)).export(d / "small_mm.stl")
    (d / "objects.toml").write_text('[[object]]\nfile = "small_mm.stl"\nunits = "mm"\n')
    objs = {o.file: o for o in ingest_objects(d)}
    assert objs["block.stl"].warnings == []
    (w,) = objs["plate.stl"].warnings
    assert "2 x 2 x 0.2 cm" in w and "finger height" in w and "2 mm thick" in w and "scale = " in w
    np.testing.assert_allclose(objs["plate.stl"].wall, 0.002, rtol=0.05)
    (w,) = objs["crate.stl"].warnings
    assert "wider than the evaluator gripper opens (10 cm)" in w and "scale = 0.26 for it in objects.toml" in w
    (w,) = objs["small_mm.stl"].warnings  # units = "mm" in objects.toml for a file in cm: 1.2 cm
    assert "1.2 x 0.8 x 0.6 cm" in w and "as cm it would be 12 x 8 x 6 cm: --units cm, or units = \"cm\"" in w
    (w,) = objs["tray.stl"].warnings
    assert "2 mm thick" in w and "finger" not in w and "opens" not in w and "meant to be thin" in w
    np.testing.assert_allclose(objs["tray.stl"].wall, 0.002, rtol=0.1)


def test_nan_vertex_named(tmp_path):
    d = tmp_path / "m"
    d.mkdir()
    tet = trimesh.creation.box((0.05, 0.05, 0.05))
    v = tet.vertices.copy()
    v[3] = np.nan
    (d / "nan.obj").write_text("\n".join(f"v {a} {b} {c}" for a, b, c in v) + "\n"
                               + "\n".join(f"f {a + 1} {b + 1} {c + 1}" for a, b, c in tet.faces) + "\n")
    with pytest.raises(ObjectsError) as err:
        ingest_objects(d)
    msg = str(err.value)
    assert "nan.obj" in msg and "NaN" in msg and "vertex 3" in msg and "holes" not in msg


def test_symlinks_outside_and_dangling_refused(fixtures_dir, tmp_path, capsys):
    from gtg_data.cli.main import main

    outside = tmp_path / "elsewhere"
    outside.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(outside / "far.stl")
    (fixtures_dir / "far_link.stl").symlink_to(outside / "far.stl")
    (fixtures_dir / "dangling.stl").symlink_to(tmp_path / "nothing.stl")
    (fixtures_dir / "inside_link.stl").symlink_to(fixtures_dir / "block_mm.stl")  # inside: fine
    _, problems, rows = inspect_objects(fixtures_dir)
    status = {r[0]: (r[1], r[2]) for r in rows}
    assert status["inside_link.stl"][0] == "accepted"
    assert status["far_link.stl"][0] == "refused" and "outside the objects folder" in status["far_link.stl"][1]
    assert "--follow-links" in status["far_link.stl"][1]
    assert status["dangling.stl"][0] == "refused" and "dangling" in status["dangling.stl"][1]
    assert len(problems) == 2
    assert main(["synth", str(tmp_path / "x"), "--objects", str(fixtures_dir), "--check"]) == 1
    text = capsys.readouterr().out
    assert "dangling.stl" in text and "far_link.stl" in text and "2 refused" in text
    _, problems, rows = inspect_objects(fixtures_dir, ObjectsConfig(follow_links=True))
    assert [r[0] for r in rows if r[1] == "refused"] == ["dangling.stl"]


def test_messages_printed_once(fixtures_dir, tmp_path, capsys, caplog):
    from gtg_data.cli.main import main

    trimesh.creation.box((2, 2, 0.2)).export(fixtures_dir / "plate.stl")
    assert main(["synth", str(tmp_path / "x"), "--objects", str(fixtures_dir), "--check"]) == 0
    cap = capsys.readouterr()
    assert (cap.out + cap.err + caplog.text).count("filled 2 planar hole") == 1
    assert (cap.out + cap.err + caplog.text).count("odd size for grasping") == 1
    caplog.clear()
    assert main(["synth", str(tmp_path / "r"), "--objects", str(fixtures_dir), "--scenes", "1", "--frames", "1",
                 "--cameras", "kinect", "--no-noise"]) == 0
    cap = capsys.readouterr()
    assert (cap.out + cap.err + caplog.text).count("filled 2 planar hole") == 1
    assert (cap.out + cap.err + caplog.text).count("odd size for grasping") == 1
