"""Errors must survive pickling: dask workers send them back to the client."""

import pickle

from gtg_data.errors import DumpFormatError, GraspNetFormatError, SchemaError, StoreError


def test_errors_round_trip_through_pickle():
    for err in (
        GraspNetFormatError("scenes/scene_0000/kinect/depth/0000.png", "wrong size (640, 480)"),
        GraspNetFormatError(None, "no path"),
        SchemaError("grippers/x.toml", "boxes[0].x_min missing"),
        DumpFormatError("dump/scene_0100/kinect/0000.npy", "NaN in column 3", row=7),
        StoreError("store is locked by host a pid 1"),
    ):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err)
        assert str(back) == str(err)
