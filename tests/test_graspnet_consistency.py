"""Inputs agree with each other: meta cls_indexes, annotation XML and object_id_list.txt name the same objects
(else a GraspNetFormatError naming both files), and an all-65535 depth is a named error like an all-zero one."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
import scipy.io

from gtg_data.errors import GraspNetFormatError
from gtg_data.pipeline.stages import load_frame


@pytest.fixture
def root(synth_root, tmp_path):
    """A private copy of scene 0 of the synthetic root (models linked, not copied)."""
    r = tmp_path / "root"
    (r / "scenes").mkdir(parents=True)
    shutil.copytree(synth_root / "scenes" / "scene_0000", r / "scenes" / "scene_0000")
    for p in synth_root.iterdir():
        if p.name != "scenes":
            (r / p.name).symlink_to(p)
    return r


def cam(root):
    return root / "scenes" / "scene_0000" / "kinect"


def test_consistent_frame_loads(root):
    fr = load_frame(str(root), 0, "kinect", 0)
    fr.check_objects()
    assert len(fr.object_ids) >= 5


def test_meta_leaving_out_an_object_names_both_files(root):
    meta = cam(root) / "meta" / "0000.mat"
    m = scipy.io.loadmat(meta)
    keep = np.arange(m["cls_indexes"].size - 1)  # a valid .mat that leaves out the last object
    m = {k: v for k, v in m.items() if not k.startswith("__")}
    m["cls_indexes"] = m["cls_indexes"].reshape(-1)[keep].reshape(1, -1)
    m["poses"] = m["poses"][:, :, keep]
    scipy.io.savemat(meta, m)
    with pytest.raises(GraspNetFormatError) as err:
        load_frame(str(root), 0, "kinect", 0)
    msg = str(err.value)
    assert str(meta) in msg and "0000.xml" in msg and "frame 0 of scene 0" in msg and "only in annotation XML" in msg


def test_xml_missing_an_object_names_file_and_frame(root):
    xml = cam(root) / "annotations" / "0000.xml"
    tree = ET.parse(xml)
    top = tree.getroot()
    top.remove(list(top)[0])
    tree.write(xml)
    with pytest.raises(GraspNetFormatError) as err:
        load_frame(str(root), 0, "kinect", 0)
    msg = str(err.value)
    assert "0000.xml" in msg and "frame 0 of scene 0 kinect" in msg and "only in meta cls_indexes" in msg


def test_object_id_list_disagreeing_is_an_error(root):
    ids = root / "scenes" / "scene_0000" / "object_id_list.txt"
    ids.write_text(ids.read_text() + "87\n")
    with pytest.raises(GraspNetFormatError, match="object_id_list.txt"):
        load_frame(str(root), 0, "kinect", 0)


def test_all_out_of_range_depth_is_a_named_error(root):
    depth = cam(root) / "depth" / "0000.png"
    shape = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED).shape
    cv2.imwrite(str(depth), np.full(shape, 65535, np.uint16))
    with pytest.raises(GraspNetFormatError, match="65535") as err:
        load_frame(str(root), 0, "kinect", 0)
    assert "depth/0000.png" in str(err.value)
