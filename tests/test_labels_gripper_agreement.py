"""The gripper travels as LabelConfig.gripper; a gripper passed already loaded must be the one it names."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.labels import LabelConfig, gripper_for, label_metadata, load_gripper, relabel
from gtg_data.pipeline import PipelineConfig
from gtg_data.testing.scenes import box_on_table_scene, grasps


def _one_grasp():
    a = (-np.sqrt(0.5), 0, np.sqrt(0.5))
    return grasps([(a, (0, 1, 0), (0.02, 0, 0.04), 0.1, 0.01)])


def test_relabel_refuses_a_loaded_gripper_the_config_does_not_name():
    scene, g = box_on_table_scene(), _one_grasp()
    full = load_gripper("full_body")
    with pytest.raises(ValueError, match="full_body.*evaluator"):
        relabel(g, scene, LabelConfig(contacts="mesh"), gripper=full)  # config: evaluator
    ok = relabel(g, scene, LabelConfig(gripper="full_body", contacts="mesh"), gripper=full)
    assert ok.collision[0] and ok.part[0] == 3  # labelled with the full-body gripper, as both name it
    with pytest.raises(ValueError, match="evaluator"):
        label_metadata(LabelConfig(), gripper=full)
    with pytest.raises(TypeError, match="loaded Gripper"):
        relabel(g, scene, LabelConfig(contacts="mesh"), gripper="evaluator")


def test_a_copied_gripper_file_agrees_by_content(tmp_path):
    copy = tmp_path / "mine.toml"
    copy.write_bytes(open(load_gripper("baseline").source, "rb").read())
    loaded = load_gripper(str(copy))
    assert gripper_for("baseline", loaded) is loaded  # same bytes, another path
    assert gripper_for(str(copy), load_gripper("baseline")).name == loaded.name
    with pytest.raises(ValueError, match="not the gripper"):
        gripper_for("evaluator", loaded)


def test_the_label_hash_refuses_a_gripper_the_recipe_does_not_name():
    cfg = PipelineConfig()
    assert cfg.label_config_hash(load_gripper("evaluator")) == cfg.label_config_hash()
    with pytest.raises(ValueError, match="full_body"):
        cfg.label_config_hash(load_gripper("full_body"))
