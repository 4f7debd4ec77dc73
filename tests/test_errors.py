"""Errors must survive pickling: dask workers send them back to the client."""

import pickle

import numpy as np

from gtg_data.errors import (
    CameraError,
    CheckpointError,
    DumpFormatError,
    FileError,
    GraspNetFormatError,
    GtgDataError,
    McapRecordError,
    NotMcapError,
    ObjectsError,
    ReachabilityError,
    SchemaError,
    SessionLogError,
    StoreError,
    WhereError,
)


def test_errors_round_trip_through_pickle():
    for err in (
        GraspNetFormatError("scenes/scene_0000/kinect/depth/0000.png", "wrong size (640, 480)"),
        GraspNetFormatError(None, "no path"),
        FileError("some/file.bin", "truncated"),
        SchemaError("grippers/x.toml", "boxes[0].x_min missing"),
        DumpFormatError("dump/scene_0100/kinect/0000.npy", "NaN in column 3", row=7),
        StoreError("store is locked by host a pid 1"),
        CheckpointError("runs/a/best.pt", "hidden: checkpoint 32 vs expected 64"),
        SessionLogError("cell/session.mcap", "not an MCAP file (bad magic)"),
        ReachabilityError([0.01, -0.02, -0.25], "arm 2 cannot reach"),
        ObjectsError("meshes", 3, ["a.stl: not watertight", "b.obj: largest extent 45 cm"]),
        CameraError("Kinect v1 #0: freenect returned no RGB frame"),
        NotMcapError("no MCAP magic at the start of the file"),
        McapRecordError(4096, "record length 99 runs past the end of the file"),
        WhereError("score >> 1", "not a valid expression (invalid syntax)"),
    ):
        assert isinstance(err, GtgDataError)
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err)
        assert str(back) == str(err)
        for attr in ("path", "problem", "row", "source", "offset", "expr"):
            if hasattr(err, attr):
                assert getattr(back, attr) == getattr(err, attr)


def test_reachability_error_keeps_its_target_through_pickle():
    err = ReachabilityError(np.array([0.1, 0.2, -0.3]), "outside the workspace")
    back = pickle.loads(pickle.dumps(err))
    np.testing.assert_array_equal(back.target, err.target)
    assert back.problem == "outside the workspace"


def test_mcap_errors_keep_their_place_in_the_tree():
    """A file that is not MCAP stays a ValueError (recover's callers catch it so); a damaged record's text is
    its problem alone (the lost range quotes it) and it keeps the offset through pickle."""
    assert issubclass(NotMcapError, ValueError)
    err = McapRecordError(4096, "chunk holds no readable records")
    assert str(err) == "chunk holds no readable records"
    assert pickle.loads(pickle.dumps(err)).offset == 4096
