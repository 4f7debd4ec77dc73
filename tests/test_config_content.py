"""Content hashes skip exactly the fields declared non_content(); every other field, new ones too, is hashed."""

from __future__ import annotations

import dataclasses

import pytest

from gtg_data.config import config_hash, non_content, non_content_fields, override, to_dict
from gtg_data.graphs import GraphConfig
from gtg_data.pipeline import PipelineConfig

# the memory/speed-only fields of the recipe's hashed tables (what NON_CONTENT_FIELDS named before metadata)
NON_CONTENT = {
    "candidates.gpg.chunk_samples", "candidates.gpg.hood_cell",
    "graph.batch_size", "graph.max_batch_points", "graph.crop_cell", "graph.crop_slots", "graph.knn_batch",
    "graph.threads", "graph.crop_chunk",
    "label.chunk", "label.sdf.chunk",
}


def test_every_speed_only_field_is_marked():
    marked = non_content_fields(PipelineConfig)
    assert set(marked) == NON_CONTENT
    assert all(why for why in marked.values())


@pytest.mark.parametrize("name", sorted(NON_CONTENT))
def test_a_marked_field_does_not_change_the_hashes(name):
    base = PipelineConfig()
    sub = base
    for part in name.split(".")[:-1]:
        sub = getattr(sub, part)
    value = getattr(sub, name.split(".")[-1])
    changed = override(base, {name: value * 2})
    assert to_dict(changed) != to_dict(base)
    assert changed.candidate_config_hash() == base.candidate_config_hash()
    assert changed.label_config_hash() == base.label_config_hash()


@dataclasses.dataclass(frozen=True, kw_only=True)
class _GraphWithKnobs(GraphConfig):
    chunk: int = 1  # named like a speed-only field elsewhere, but not marked: content
    new_knob: float = 0.5  # a new content setting
    new_speed: int = non_content(4, why="speed only")


def test_a_new_unmarked_field_changes_the_hash_even_with_a_speed_only_name():
    def h(**kw):
        return PipelineConfig(graph=_GraphWithKnobs(**kw)).candidate_config_hash()

    assert h(new_knob=0.25) != h()
    assert h(chunk=2) != h()  # a field name alone never drops a field from the hash
    assert h(new_speed=8) == h()
    assert "new_speed" not in to_dict(_GraphWithKnobs(), content_only=True)
    assert to_dict(_GraphWithKnobs(), content_only=True)["chunk"] == 1


def test_non_content_needs_a_reason():
    with pytest.raises(ValueError, match="reason"):
        non_content(1, why="")


def test_config_hash_of_content_dict_is_plain_json():
    d = to_dict(GraphConfig(), content_only=True)
    assert "batch_size" not in d and "k" in d
    assert config_hash(d) == config_hash(dict(d))
