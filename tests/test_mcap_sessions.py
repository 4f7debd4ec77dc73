"""MCAP session logging: every schema decodes with the standard readers, counts match, truncated and
corrupt files are read up to where they break, unknown schemas are skipped with a note."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory

from gtg_data.grasp import GraspArray
from gtg_data.sessions import (
    SCHEMAS,
    SessionLogError,
    SessionWriter,
    read_session,
    topics,
    write_schema_files,
)
from gtg_data.sessions import foxglove as fx
from gtg_data.testing.sessions import random_capture, topdown_grasps, write_session

REPO = Path(__file__).resolve().parents[1]


def test_every_schema_decodes_with_standard_reader(tmp_path):
    p = tmp_path / "s.mcap"
    counts = write_session(p)
    seen: dict[str, int] = {}
    schemas = set()
    with open(p, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            schemas.add((schema.name, schema.encoding))
            if schema.encoding == "jsonschema":
                body = json.loads(message.data)
                assert "timestamp" in body
                assert json.loads(schema.data)["title"] == schema.name
        decoded = list(make_reader(open(p, "rb"), decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=[topics.DEPTH, topics.CAMERA_INFO, topics.POINTS, topics.TF, topics.CHOSEN]))
    assert seen == counts
    assert {("foxglove.RawImage", "protobuf"), ("foxglove.CameraCalibration", "protobuf"),
            ("foxglove.PointCloud", "protobuf"), ("foxglove.FrameTransform", "protobuf"),
            ("foxglove.SceneUpdate", "protobuf"), ("gtg.GraspCandidates", "jsonschema"),
            ("gtg.DeltaJointCommand", "jsonschema"), ("gtg.DeltaJointState", "jsonschema"),
            ("gtg.GripperState", "jsonschema"), ("gtg.GraspOutcome", "jsonschema")} <= schemas
    kinds = {type(d.decoded_message).__name__ for d in decoded}
    assert {"RawImage", "CameraCalibration", "PointCloud", "FrameTransform", "SceneUpdate"} <= kinds
    chosen = [d.decoded_message for d in decoded if d.channel.topic == topics.CHOSEN][0]
    assert len(chosen.entities[0].cubes) == 3  # two fingers and the palm


def test_session_round_trip_is_exact(tmp_path):
    p = tmp_path / "s.mcap"
    counts = write_session(p)
    log = read_session(p)
    assert log.complete and not log.notes
    assert log.counts() == counts
    caps = log.captures()
    rng = np.random.default_rng(0)
    ref = random_capture(0, rng)
    np.testing.assert_array_equal(caps[0].depth, ref.depth)
    np.testing.assert_array_equal(caps[0].rgb, ref.rgb)
    np.testing.assert_array_equal(caps[0].label, ref.label)
    np.testing.assert_allclose(caps[0].camera_to_base, ref.camera_to_base, atol=1e-12)
    np.testing.assert_array_equal(caps[0].intrinsics, ref.intrinsics)
    cands = log.candidates()
    assert len(cands) == 4 and cands[0].grasps.array.shape == (30, 17)
    assert GraspArray(cands[0].grasps.array).validate().all()
    assert cands[0].chosen_index == int(np.argmax(cands[0].scores))
    assert log.metadata["gtg.session"]["config"] == {"a": 1}
    assert [o["success"] for o in log.outcomes()] == [False, True, False, True]


def test_candidates_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(3)
    g = topdown_grasps(50, rng)
    s = rng.normal(size=50).astype(np.float32)
    with SessionWriter(tmp_path / "c.mcap") as w:
        w.log_candidates(g, s, s > 0, ns=5, scene=2, attempt=1, capture_index=0, scorer="x", chosen_index=7)
    c = read_session(tmp_path / "c.mcap").candidates()[0]
    np.testing.assert_array_equal(c.grasps.array, g.array)
    np.testing.assert_array_equal(c.scores, s)
    np.testing.assert_array_equal(c.executable, s > 0)
    assert (c.scene, c.chosen_index) == (2, 7)


@pytest.mark.parametrize("keep", [0.35, 0.7, 0.95])
def test_truncated_file_reads_intact_chunks(tmp_path, keep):
    full = tmp_path / "s.mcap"
    write_session(full, attempts=6)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    log = read_session(cut)
    assert not log.complete
    size = int(len(data) * keep)
    stopped = [n for n in log.notes if n.startswith("reading stopped at byte ")]  # where, of how many, read what
    assert len(stopped) == 1 and f" of {size}; " in stopped[0] and "messages before it were read" in stopped[0]
    assert any(n.startswith("lost bytes ") and "unreadable tail" in n for n in log.notes)
    n_full = len(read_session(full).captures())
    caps = log.captures()
    assert 1 <= len(caps) <= n_full
    ref = read_session(full).captures()
    for a, b in zip(caps, ref):
        np.testing.assert_array_equal(a.depth, b.depth)
    assert len(log.outcomes()) >= len(caps) - 1  # flushed per attempt: at most the last one is lost


def test_corrupt_and_missing_files(tmp_path):
    with pytest.raises(SessionLogError, match="not found"):
        read_session(tmp_path / "none.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(SessionLogError, match="not an MCAP file"):
        read_session(bad)
    # a corrupt byte in the middle: the part before it is kept
    full = tmp_path / "s.mcap"
    write_session(full, attempts=6)
    data = bytearray(full.read_bytes())
    mid = len(data) // 2
    data[mid: mid + 64] = b"\xff" * 64
    (tmp_path / "corrupt.mcap").write_bytes(bytes(data))
    log = read_session(tmp_path / "corrupt.mcap")
    assert log.notes and len(log.captures()) >= 1


def test_unknown_schema_is_skipped_with_note(tmp_path):
    p = tmp_path / "u.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("pkg/Weird", "ros2msg", b"int32 x")
        ch = w.register_channel("/weird", "cdr", sid)
        w.add_message(ch, log_time=1, data=b"\x00\x01\x00\x00\x05\x00\x00\x00", publish_time=1)
        w.finish()
    log = read_session(p)
    assert log.messages == []
    assert any("/weird" in n for n in log.notes)


def test_foxglove_helpers_round_trip():
    rng = np.random.default_rng(1)
    d = rng.uniform(0.5, 2.0, (6, 8)).astype(np.float32)
    np.testing.assert_array_equal(fx.decode_image(fx.depth_image(d, 1, "f")), d)
    mm = fx.decode_image(fx.depth_image(d, 1, "f", encoding="16UC1"))
    np.testing.assert_allclose(mm / 1000.0, d, atol=5e-4)
    pts = rng.normal(size=(20, 3)).astype(np.float32)
    np.testing.assert_array_equal(fx.decode_point_cloud(fx.point_cloud(pts, 1, "b")), pts)
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(fx.transform_matrix(fx.frame_transform(T, 1, parent="a", child="b")), T, atol=1e-12)
    with pytest.raises(ValueError, match="depth encoding"):
        fx.depth_image(d, 1, "f", encoding="8UC1")


def test_schema_files_in_repository_match_code(tmp_path):
    written = write_schema_files(tmp_path)
    assert len(written) == len(SCHEMAS)
    repo_schemas = REPO / "schemas"
    for p in written:
        assert (repo_schemas / p.name).read_bytes() == p.read_bytes(), f"schemas/{p.name} is out of date"
    shutil.rmtree(tmp_path)


# ---------------------------------------------------------------- recovery past damaged chunks
def _count_in(seg: bytes) -> int:
    import io

    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n, it = 0, StreamReader(io.BytesIO(seg), skip_magic=True).records
    try:
        for r in it:
            n += isinstance(r, Message)
    except Exception:  # end of the one-record slice
        pass
    return n


@pytest.mark.parametrize("where", ["payload", "length"])
def test_damaged_middle_chunk_is_skipped_through_the_chunk_index(tmp_path, where):
    full = tmp_path / "s.mcap"
    write_session(full, attempts=13, flush_each=True)
    data = bytearray(full.read_bytes())
    with open(full, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    ci = chunks[len(chunks) // 2]
    if where == "payload":
        o = ci.chunk_start_offset + ci.chunk_length // 2
        data[o:o + 16] = bytes(b ^ 0xA5 for b in data[o:o + 16])
    else:  # the record's length field: a linear reader loses its footing here
        data[ci.chunk_start_offset + 1:ci.chunk_start_offset + 9] = (10**12).to_bytes(8, "little")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    ref, log = read_session(full), read_session(bad)
    assert not log.complete and log.footer and len(log.lost) == 1
    lost = log.lost[0]
    assert (lost.offset, lost.start_ns, lost.end_ns) == (ci.chunk_start_offset, ci.message_start_time,
                                                       ci.message_end_time)
    assert len(log.messages) == len(ref.messages) - _count_in(bytes(full.read_bytes()[
        ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]))
    assert len(log.captures()) >= len(ref.captures()) - 1  # one chunk holds at most one capture's images
    assert any(f"t={ci.message_start_time}..{ci.message_end_time}" in n for n in log.notes)


def test_damage_without_a_summary_scans_forward_to_the_next_chunk(tmp_path):
    full = tmp_path / "s.mcap"
    write_session(full, attempts=13, flush_each=True)
    data = full.read_bytes()
    with open(full, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    ci = chunks[len(chunks) // 3]
    cut = bytearray(data[:chunks[-2].chunk_start_offset])  # truncated: no summary, no footer
    o = ci.chunk_start_offset
    cut[o + 1:o + 9] = (7).to_bytes(8, "little")  # a wrong length field
    (tmp_path / "cut.mcap").write_bytes(bytes(cut))
    log = read_session(tmp_path / "cut.mcap")
    assert not log.complete and not log.footer and len(log.lost) == 1 and log.lost[0].offset == o
    kept = [c for c in chunks if c.chunk_start_offset < chunks[-2].chunk_start_offset and c is not ci]
    assert any(c.chunk_start_offset > o for c in kept)
    # every message of every intact chunk before the cut is read: only the damaged chunk's are lost
    assert len(log.messages) == sum(_count_in(data[c.chunk_start_offset:c.chunk_start_offset + c.chunk_length])
                                    for c in kept)


def test_replay_of_an_incomplete_session_exits_nonzero_with_a_partial_table(tmp_path, capsys):
    from gtg_data.cli.main import main
    from gtg_data.cli.replay import EXIT_INCOMPLETE

    full = tmp_path / "s.mcap"
    write_session(full, attempts=6)
    assert main(["replay", str(full), "--summary-only"]) == 0
    out = capsys.readouterr()
    assert "PARTIAL" not in out.out and "Completion Rate" in out.out
    data = full.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    assert main(["replay", str(tmp_path / "cut.mcap"), "--summary-only"]) == EXIT_INCOMPLETE == 3
    out = capsys.readouterr()
    assert "PARTIAL" in out.out and "n/a (session incomplete)" in out.out and "note:" not in out.out
    assert "warning" in out.err and "incomplete" in out.err and "stopped at byte" in out.err
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert main(["replay", str(tmp_path / "empty.mcap"), "--summary-only"]) == 2
    assert "not an MCAP file" in capsys.readouterr().err


def _chunk_holding(path: Path, log_time: int):
    with open(path, "rb") as fh:
        return next(c for c in make_reader(fh).get_summary().chunk_indexes if c.message_start_time == log_time)


def test_export_scene_of_an_incomplete_session_exits_nonzero_naming_what_was_written(tmp_path, capsys):
    from gtg_data.cli.main import main
    from gtg_data.graspnet import GraspNetRoot

    full = tmp_path / "s.mcap"
    write_session(full, attempts=3, scenes=3)  # one capture per scene
    assert main(["export-scene", str(full), str(tmp_path / "whole"), "--fit", "native"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert GraspNetRoot(tmp_path / "whole").scene_ids == [0, 1, 2]
    # the chunk holding the second capture's images damaged in the middle of the file
    ci = _chunk_holding(full, random_capture(1, np.random.default_rng(0)).timestamp_ns)
    data = bytearray(full.read_bytes())
    data[ci.chunk_start_offset + 60] ^= 0xFF
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    assert main(["export-scene", str(tmp_path / "bad.mcap"), str(tmp_path / "bad"), "--fit", "native"]) == 3
    err = capsys.readouterr().err
    assert "incomplete (damaged)" in err and "2 frame(s) in 2 scene(s)" in err
    assert f"bytes {ci.chunk_start_offset}.." in err
    # the third capture stays in the third scene (not shifted into the second by the lost one)
    root = GraspNetRoot(tmp_path / "bad")
    assert root.scene_ids == [0, 2]
    png = "scenes/scene_0002/kinect/depth/0000.png"
    assert (tmp_path / "bad" / png).read_bytes() == (tmp_path / "whole" / png).read_bytes()
    # a truncated copy: the intact captures before the cut, exit 3
    (tmp_path / "cut.mcap").write_bytes(bytes(full.read_bytes()[:ci.chunk_start_offset + 100]))
    assert main(["export-scene", str(tmp_path / "cut.mcap"), str(tmp_path / "cut"), "--fit", "native"]) == 3
    err = capsys.readouterr().err
    assert "is incomplete" in err and "1 frame(s) in 1 scene(s)" in err and "stopped at byte" in err
