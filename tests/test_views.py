"""Inspection views: `gtg-data view` / `mismatch --mcap` MCAPs read back with the mcap reader, galleries, --where.

One tiny synthesized root (1 scene, kinect, 1 frame, 3 objects) with dense labels serves everything: a store
unit is built from it with the real stages (few GPG samples), and a mismatch run against a gripper with
tall fingers (so originally valid grasps collide) gives the confusion cells.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from gtg_data.cli.main import main
from gtg_data.grasp import GraspArray
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.views import colors as cm
from gtg_data.views.where import WhereError, column_names, evaluate_where

UNIT = "0/kinect/0"
FOXGLOVE = {"foxglove.PointCloud", "foxglove.SceneUpdate", "foxglove.FrameTransform"}


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(root, store, mismatch folder, tall-finger gripper TOML, mismatch MCAP) built once for the module."""
    from gtg_data.labels import dense
    from gtg_data.pipeline import stages
    from gtg_data.pipeline.config import PipelineConfig
    from gtg_data.store import StoreWriter
    from gtg_data.synth import SynthConfig, synthesize

    base = tmp_path_factory.mktemp("views")
    root = base / "root"
    synthesize(root, num_scenes=1, frames=1, seed=0, cameras=("kinect",), noise=False,
               config=SynthConfig(min_objects=3, max_objects=3))
    cfg = PipelineConfig()
    cfg = dataclasses.replace(cfg, candidates=dataclasses.replace(
        cfg.candidates, gpg=dataclasses.replace(cfg.candidates.gpg, num_samples=30)))
    fr = stages.load_frame(str(root), 0, "kinect", 0)
    cands = stages.make_candidates(fr, cfg, 0)
    labels = stages.make_labels(cands.grasps, fr, str(root), cfg)
    graphs = stages.make_graphs(stages.scene_points(fr, cfg), cands.grasps, cfg)
    store = base / "store.zarr"
    # no recorded root: the views must be given --root for the RGB cloud and the models
    w = StoreWriter(store, source={"root": "", "kind": "synthetic"}, gripper="evaluator")
    w.write_unit((0, "kinect", 0), grasps=cands, provenance=None, labels=labels, graphs=graphs)
    w.finalize(show_progress=False)

    dense.write_dense_labels(root, [0], points_per_object=3, gripper="evaluator", seed=0)
    tall = base / "tall_fingers.toml"
    tall.write_text(_tall_finger_gripper())
    mm, mcap = base / "mismatch", base / "mismatch.mcap"
    rc = main(["mismatch", "--root", str(root), "--scenes", "0", "--gripper", str(tall), "--sample", "300",
               "--out", str(mm), "--no-dask", "--mcap", str(mcap), "--mcap-per-cell", "4", "--mcap-cells", "all"])
    assert rc == 0
    return root, store, mm, tall, mcap


def _tall_finger_gripper() -> str:
    """The full-body gripper with fingers 0.08 tall instead of 0.02: many GraspNet-valid grasps now collide."""
    from importlib import resources

    text = (resources.files("gtg_data") / "grippers" / "full_body.toml").read_text()
    text = text.replace('name = "full_body"', 'name = "tall_fingers"')
    head, *boxes = text.split("[[boxes]]")
    for i in (0, 1):  # left and right finger
        boxes[i] = boxes[i].replace("z_min = { const = -0.01 }", "z_min = { const = -0.04 }").replace(
            "z_max = { const = 0.01 }", "z_max = { const = 0.04 }")
    return "[[boxes]]".join([head, *boxes])


def read_mcap(path):
    """{topic: [decoded messages]}, {topic: schema name}, {metadata name: dict} of an MCAP file."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    msgs, schemas, meta = {}, {}, {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for ch in summary.channels.values():
            schemas[ch.topic] = summary.schemas[ch.schema_id].name
        for m in reader.iter_metadata():
            meta[m.name] = m.metadata
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return msgs, schemas, meta


def md(entity) -> dict:
    return {kv.key: kv.value for kv in entity.metadata}


def rgba(c) -> tuple:
    return (round(c.r, 4), round(c.g, 4), round(c.b, 4), round(c.a, 4))


def r4(t) -> tuple:
    return tuple(round(float(v), 4) for v in t)


# ------------------------------------------------------------------ --where
def test_where_grammar_accepts_the_small_language():
    cols = {"cls": np.array([0, 1, 2, 2]), "score": np.array([-1, -0.5, 0.3, 0.9], np.float32),
            "part_name": np.array(["palm", "", "", "left_finger"], dtype=object),
            "empty": np.array([True, False, False, False])}
    ev = lambda e: evaluate_where(e, cols).tolist()  # noqa: E731
    assert ev("cls == -0.5") == [False] * 4
    assert ev("score == -0.5") == [False, True, False, False]
    assert ev("cls == 2 and score > 0.5") == [False, False, False, True]
    assert ev("cls in [0, 1] or part_name == 'left_finger'") == [True, True, False, True]
    assert ev("not empty") == [False, True, True, True]
    assert ev("(cls == 2) & ~(score < 0.5)") == [False, False, False, True]
    assert ev("0 < score <= 0.9") == [False, False, True, True]
    assert ev("abs(score) >= 0.9") == [True, False, False, True]
    assert ev("part_name not in ['palm', '']") == [False, False, False, True]
    assert ev("score * 2 - 1 > 0") == [False, False, False, True]
    assert column_names("cls == 0 and abs(score) > part") == {"cls", "score", "part"}


@pytest.mark.parametrize("expr, problem", [
    ("__import__('os').system('true')", "Call is not allowed"),
    ("cls.__class__", "Attribute is not allowed"),
    ("cols['cls'] == 1", "Subscript is not allowed"),
    ("(lambda: 1)()", "not allowed"),
    ("cls ==", "not a valid expression"),
    ("nope > 1", "unknown column 'nope'"),
    ("cls + 1", "true/false"),
    ("cls in score", "'in' needs a list"),
])
def test_where_refuses_anything_else(expr, problem):
    cols = {"cls": np.array([0, 1]), "score": np.array([0.1, 0.2])}
    with pytest.raises(WhereError, match=re.escape(problem)):
        evaluate_where(expr, cols)


def test_where_bounds_nesting_and_every_value_it_builds():
    from gtg_data.views.where import MAX_DEPTH, MAX_LENGTH

    cols = {"cls": np.array([0, 1]), "part_name": np.array(["palm", ""], dtype=object)}
    refused = {
        "not " * 5000 + "cls == 1": f"too long: at most {MAX_LENGTH:,} characters",  # a RecursionError in ast before
        "not " * 400 + "cls == 1": f"nests 404 levels deep; at most {MAX_DEPTH}",
        "-" * 1500 + "cls == 1": "levels deep",
        "(" * 300 + "cls" + ")" * 300 + " == 1": "too many nested parentheses",
        "part_name == 'palm' * 1000": "arithmetic takes numbers and numeric columns, not the str 'palm'",
        "part_name * 1000 == 'palm'": "not a object column",
        "cls in [0] * 1000": "not the list",
        "cls == 'a' + 'b'": "not the str",
        "cls == 1 / 0": "ZeroDivisionError",
        "cls == 9" + "9" * 400 + " * cls": "cannot be evaluated",
    }
    for expr, problem in refused.items():
        with pytest.raises(WhereError, match=re.escape(problem)):
            evaluate_where(expr, cols)
    deep = "not " * 40 + "cls == 1"  # within the limits: still evaluated
    assert evaluate_where(deep, cols).tolist() == [False, True]
    assert evaluate_where("cls * 2.5 + (cls - 1) * 3 >= 0", cols).tolist() == [False, True]


def test_view_with_a_hostile_where_is_a_one_line_error(tiny, tmp_path, capsys):
    from gtg_data.cli.main import main

    _, store_path, _, _, _ = tiny
    for expr in ("not " * 5000 + "cls == 1", "not " * 400 + "cls == 1", "part_name == 'palm' * 1000"):
        out = tmp_path / "v.mcap"
        assert main(["view", str(store_path), "--unit", UNIT, "--where", expr, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("gtg-data view: invalid argument: --where") and "\n" not in err and len(err) < 300
        assert not out.exists()


def test_select_rows_where_sample_top():
    from gtg_data.views.unit import select_rows

    cols = {"score": np.array([0.1, 0.9, -1.0, 0.5, 0.7]), "cls": np.array([2, 2, 0, 2, 2])}
    assert select_rows(cols, 5, top=2).tolist() == [1, 4]
    assert select_rows(cols, 5, where="cls == 2", top=10).tolist() == [1, 4, 3, 0]
    a = select_rows(cols, 5, sample=3, seed=1)
    assert len(a) == 3 and a.tolist() == select_rows(cols, 5, sample=3, seed=1).tolist()
    assert select_rows(cols, 5, where="cls == 0").tolist() == [2]
    with pytest.raises(ValueError, match="--top"):
        select_rows(cols, 5, top=-1)


# ------------------------------------------------------------------ view
def test_view_unit_mcap_reads_back(tiny, tmp_path):
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import load_gripper
    from gtg_data.store import open_store

    root, store_path, _, _, _ = tiny
    out = tmp_path / "unit.mcap"
    rc = main(["view", str(store_path), "--unit", UNIT, "--root", str(root), "--out", str(out)])
    assert rc == 0
    msgs, schemas, meta = read_mcap(out)
    assert set(schemas.values()) == FOXGLOVE
    assert set(schemas) == {"/scene/points", "/scene/objects", "/grasps", "/grasps/graphs", "/tf"}
    store = open_store(store_path)
    cols = store.read_columns("s0000_kinect_f0000", ["grasp", "cls", "score", "mu_min", "object_id", "n_inside"])
    n = len(cols["cls"])
    assert len(set(cols["cls"].tolist())) >= 2  # more than one class is drawn, so the colour check means something
    grip = load_gripper("evaluator")

    (t, upd), = msgs["/grasps"]
    assert len(upd.entities) == n == int(meta["gtg.view"]["grasps"])
    grasps = GraspArray(cols["grasp"])
    for e in upd.entities:
        m = md(e)
        r = int(m["candidate_id"])
        assert e.id == f"grasp_{r:05d}" and e.frame_id == "camera"
        assert int(m["cls"]) == int(cols["cls"][r]) and m["label"] == CLASS_NAMES[int(cols["cls"][r])]
        assert int(m["object_id"]) == int(cols["object_id"][r])
        assert float(m["score"]) == pytest.approx(float(cols["score"][r]), abs=1e-4)
        assert len(e.cubes) == len(grip.boxes)  # left finger, right finger, palm from the TOML
        assert {rgba(c.color) for c in e.cubes} == {r4(cm.CLASS_COLORS[int(cols["cls"][r])])}
        # the palm box (evaluator: x in (-0.03, -0.02), centred in y and z) sits at R (-0.025, 0, 0) + t
        palm = e.cubes[grip.part_names.index("palm")]
        want = grasps.rotations[r].astype(np.float64) @ [-0.025, 0, 0] + grasps.translations[r]
        np.testing.assert_allclose([palm.pose.position.x, palm.pose.position.y, palm.pose.position.z], want, atol=1e-5)
        w = min(float(grasps.widths[r]), 0.1)
        assert palm.size.y == pytest.approx(w + 0.02, abs=1e-6) and palm.size.x == pytest.approx(0.01, abs=1e-6)

    (_, graphs), = msgs["/grasps/graphs"]
    assert len(graphs.entities) == n
    for e in graphs.entities:
        m = md(e)
        assert e.frame_id == f"grasp_{int(m['candidate_id']):05d}"  # drawn in the grasp's own /tf frame
        assert len(e.spheres) == int(m["num_nodes"])
        inside = sum(rgba(s.color) == r4(cm.NODE_COLORS[0]) for s in e.spheres)
        assert inside == int(m["n_inside"])

    scene = GraspNetRoot(root).scene(0)
    (_, objects), = msgs["/scene/objects"]
    assert sorted(e.id for e in objects.entities) == sorted(f"object_{o}" for o in scene.object_ids)
    for e in objects.entities:
        tri = e.triangles[0]
        assert len(tri.indices) % 3 == 0 and len(tri.indices) > 0 and max(tri.indices) < len(tri.points)
        assert e.frame_id == f"object_{int(md(e)['object_id']):03d}"

    tf = [m for _, m in msgs["/tf"]]
    children = {m.child_frame_id: m.parent_frame_id for m in tf}
    assert children["camera"] == "table"
    assert all(children[f"object_{o:03d}"] == "camera" for o in scene.object_ids)
    assert all(children[e.frame_id] == "camera" for e in graphs.entities)

    (_, cloud), = msgs["/scene/points"]
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "red", "green", "blue", "alpha"]
    npts = len(cloud.data) // cloud.point_stride
    frame = GraspNetRoot(root).scene(0).camera("kinect").frame(0)
    assert npts == len(frame.point_cloud(mask="workspace")) and cloud.frame_id == "camera"
    rgb = np.frombuffer(cloud.data, np.uint8).reshape(npts, 16)[:, 12:15]
    assert len(np.unique(rgb, axis=0)) > 10  # real colours from the RGB image, not one grey


def test_view_where_top_score_colours_and_no_root(tiny, tmp_path):
    from gtg_data.store import open_store
    from gtg_data.views.unit import view_unit

    _, store_path, _, _, _ = tiny
    cols = open_store(store_path).read_columns("s0000_kinect_f0000", ["cls", "score"])
    out = tmp_path / "feasible.mcap"
    s = view_unit(store_path, UNIT, out, where="cls >= 1", top=3, color_by="score", graphs=False)
    capped = view_unit(store_path, UNIT, tmp_path / "capped.mcap", max_graphs=2)
    (_, g2), = read_mcap(tmp_path / "capped.mcap")[0]["/grasps/graphs"]
    assert capped["graphs"] == len(g2.entities) == 2 < capped["grasps"]
    want = np.flatnonzero(cols["cls"] >= 1)
    want = want[np.argsort(-cols["score"][want], kind="stable")[:3]]
    msgs, schemas, meta = read_mcap(out)
    (_, upd), = msgs["/grasps"]
    assert [int(md(e)["candidate_id"]) for e in upd.entities] == want.tolist()
    expected = cm.score_colors(cols["score"][want])
    for e, c in zip(upd.entities, expected):
        assert rgba(e.cubes[0].color) == r4(c)
    assert "/grasps/graphs" not in schemas
    # no root given and none recorded: the cloud is the unit's graph nodes, no models, no table frame
    assert s["cloud"] == "graph nodes of the unit" and s["objects"] == 0 and s["cloud_points"] > 0
    (_, objects), = msgs["/scene/objects"]
    assert len(objects.entities) == 0
    assert "table" not in {m.parent_frame_id for _, m in msgs["/tf"]}
    assert meta["gtg.view"]["where"] == "cls >= 1" and meta["gtg.view"]["top"] == "3"


def test_view_cli_errors(tiny, tmp_path, capsys):
    _, store_path, _, _, _ = tiny
    out = str(tmp_path / "x.mcap")
    assert main(["view", str(store_path), "--unit", UNIT, "--where", "open('x')", "--out", out]) == 2
    assert "Call is not allowed" in capsys.readouterr().err
    assert main(["view", str(store_path), "--unit", "0/kinect/7", "--out", out]) == 2
    assert "not committed" in capsys.readouterr().err
    assert main(["view", str(store_path), "--unit", "zero/kinect", "--out", out]) == 2
    assert "SCENE/CAMERA/FRAME" in capsys.readouterr().err
    assert not Path(out).exists()


# ------------------------------------------------------------------ mismatch --mcap
def test_mismatch_mcap_cells_colours_and_parts(tiny, tmp_path):
    import pyarrow.parquet as pq

    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.labels import LabelConfig, SceneModel, load_gripper, relabel
    from gtg_data.views.mismatch import expand_rows, open_mismatch

    root, _, mm, tall, out = tiny  # `gtg-data mismatch ... --mcap out --mcap-per-cell 4 --mcap-cells all`
    table = pq.read_table(mm / "mismatch.parquet").to_pandas()
    cells = cm.cell_names(table.orig_valid.to_numpy(), table.cls.to_numpy())
    counts = {name: min(4, int((cells == name).sum())) for name in cm.MISMATCH_CELL_NAMES}
    assert counts["valid->collision"] == 4  # the tall fingers make valid grasps collide
    msgs, schemas, meta = read_mcap(out)
    assert set(schemas.values()) == FOXGLOVE
    assert meta["gtg.view"]["kind"] == "mismatch"
    (_, upd), = msgs["/grasps"]  # one unit: one update
    assert len(upd.entities) == sum(counts.values())
    grip = load_gripper(str(tall))
    seen = {}
    for e in upd.entities:
        m = md(e)
        seen[m["cell"]] = seen.get(m["cell"], 0) + 1
        row = table.iloc[int(m["row"])]
        assert m["cell"] == cells[int(m["row"])]
        colours = [rgba(c.color) for c in e.cubes]
        assert len(colours) == len(grip.boxes) == 4
        part = int(row.part_index)
        for b, c in enumerate(colours):
            assert c == r4(cm.HIGHLIGHT_COLOR if b == part else cm.cell_color(m["cell"]))
        if m["cell"] == "valid->collision":
            assert part >= 0 and m["part"] == grip.part_names[part]
    assert seen == {k: v for k, v in counts.items() if v}

    # the re-expanded grasps are the ones the analysis labelled: relabelling them gives the table's classes
    run = open_mismatch(mm)
    rows = np.array([int(md(e)["row"]) for e in upd.entities])
    g = expand_rows(run, rows)
    gn = GraspNetRoot(root)
    scene = SceneModel.from_frame(gn.scene(0).camera("kinect").frame(0), gn)
    res = relabel(g, scene, LabelConfig(gripper=str(tall)), gripper=grip)
    assert res.cls.tolist() == table.cls.to_numpy()[rows].tolist()
    assert res.part.tolist() == table.part_index.to_numpy()[rows].tolist()
    # the drawn boxes are those grasps' boxes: first box centre = R c + t
    from gtg_data.views.boxes import gripper_boxes

    centres, _ = gripper_boxes(g, grip)
    for i, e in enumerate(upd.entities):
        want = g.rotations[i].astype(np.float64) @ centres[i, 0] + g.translations[i]
        p = e.cubes[0].pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], want, atol=1e-5)


# ------------------------------------------------------------------ gallery
def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_gallery_of_a_store_unit(tiny, tmp_path, monkeypatch):
    import json

    from gtg_data.store import open_store
    from gtg_data.views import gallery

    root, store_path, _, _, _ = tiny
    out = tmp_path / "gal"
    drawn = []
    real = gallery.render_item
    monkeypatch.setattr(gallery, "render_item", lambda item, path: drawn.append(item) or real(item, path))
    assert main(["gallery", str(store_path), "--unit", UNIT, "--per-cell", "1", "--out", str(out),
                 "--root", str(root)]) == 0
    # the scene points that decide the label are drawn: a collision close-up has points inside a gripper box
    # (circled), and every close-up has the graph nodes and a legend in the PNG
    for item in drawn:
        assert item.nodes is not None and len(item.nodes) and item.legend
        assert bool(item.point_emphasis.any()) == (item.section == "collision")
    assert any(item.section == "collision" for item in drawn)
    cls = open_store(store_path).read_columns("s0000_kinect_f0000", ["cls"])["cls"]
    info = json.loads((out / "gallery.json").read_text())
    html = (out / "index.html").read_text()
    for code, name in CLASS_NAMES.items():
        names = info["sections"][name]
        assert len(names) == min(1, int((cls == code).sum()))
        for png in names:
            w, h = _png_size(out / png)
            assert (w, h) == (720, 300)  # three views and the legend row under them
            assert f'src="{png}"' in html and name in info["captions"][png] and "mu_min" in info["captions"][png]
    assert html.count("<figure>") == sum(len(v) for v in info["sections"].values())


def test_gallery_of_a_mismatch_run(tiny, tmp_path):
    import json

    _, _, mm, _, _ = tiny
    out = tmp_path / "galm"
    assert main(["gallery", "--mismatch", str(mm), "--per-cell", "1", "--out", str(out)]) == 0
    info = json.loads((out / "gallery.json").read_text())
    assert list(info["sections"]) == list(cm.MISMATCH_CELL_NAMES)
    assert len(info["sections"]["valid->collision"]) == 1
    for png in info["sections"]["valid->collision"]:
        cap = info["captions"][png]
        assert cap.startswith("valid->collision") and "-> collision" in cap and "part none" not in cap
        assert _png_size(out / png) == (720, 300)
    assert main(["gallery", "--mismatch", str(mm), "--unit", UNIT, "--out", str(out)]) == 2
    # cell colours stand apart from the point colours drawn with them
    jaw, around = np.asarray(cm.NODE_COLORS[0][:3]), np.asarray(cm.POINT_AROUND_COLOR[:3])
    assert np.abs(np.asarray(cm.cell_color("invalid->feasible")[:3]) - jaw).max() > 0.3
    assert np.abs(np.asarray(cm.cell_color("invalid->collision")[:3]) - around).max() > 0.5
    assert main(["gallery", "--out", str(out)]) == 2


# ------------------------------------------------------------------ docs/analysis.md recipes
def test_analysis_recipes(tiny):
    """Every `<!-- recipe -->` code block of docs/analysis.md runs, and gives what numpy computes."""
    pytest.importorskip("duckdb")
    pytest.importorskip("pandas")
    import pyarrow.parquet as pq

    from gtg_data.store import open_store

    _, store_path, mm, _, _ = tiny
    doc = (Path(__file__).resolve().parents[1] / "docs" / "analysis.md").read_text()
    blocks = re.findall(r"<!-- recipe -->\n```python\n(.*?)```", doc, flags=re.S)
    assert len(blocks) >= 4
    ns = {"STORE": str(store_path), "MISMATCH": str(mm)}
    for code in blocks:
        exec(compile(code, "docs/analysis.md", "exec"), ns)  # the documentation's own code, nothing else

    cols = open_store(store_path).read_columns("s0000_kinect_f0000", ["cls", "object_id"])
    shares = ns["class_shares"].set_index("object_id")
    for oid in np.unique(cols["object_id"]):
        sel = cols["cls"][cols["object_id"] == oid]
        assert shares.loc[oid, "grasps"] == len(sel)
        for code, name in CLASS_NAMES.items():
            assert shares.loc[oid, name] == pytest.approx((sel == code).mean())
            assert ns["class_shares_pd"].loc[oid, name] == pytest.approx((sel == code).mean())

    t = pq.read_table(mm / "mismatch.parquet").to_pandas()
    valid = t[t.orig_valid]
    want = valid.groupby("object_id").collision.mean()
    worst = ns["worst"]
    assert worst.share_colliding.is_monotonic_decreasing and worst.share_colliding.iloc[0] == pytest.approx(want.max())
    assert dict(zip(worst.object_id, worst.share_colliding)) == pytest.approx(want.to_dict())
    assert ns["worst_pd"].to_dict() == pytest.approx(want.to_dict())
    parts = valid[valid.collision].part.value_counts().to_dict()
    assert dict(zip(ns["by_part"].part, ns["by_part"].grasps)) == parts and parts
    assert ns["by_part_pd"].to_dict() == parts
    assert ns["confusion"].grasps.sum() == len(t)
