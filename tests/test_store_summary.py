"""`gtg-data info`'s statistics (store.tools.summary.current_stats): stats.json when it is current, else
computed from the commit records; a damaged stats.json is reported, any other failure is not hidden."""

from __future__ import annotations

import json
import logging

import pytest

from gtg_data.store import open_store
from gtg_data.store.tools.summary import current_stats
from gtg_data.testing.graphs import as_unit, fill_store


@pytest.fixture()
def store_dir(tmp_path):
    w, _ = fill_store(tmp_path / "s")
    w.finalize(show_progress=False)
    return tmp_path / "s"


def _computed(store_dir):
    return open_store(store_dir).current_stats()


def test_current_stats_json_is_read_from_file(store_dir, caplog):
    stats, from_file = current_stats(open_store(store_dir))
    assert from_file and stats == json.loads((store_dir / "stats.json").read_text())
    assert not caplog.records


def test_absent_stats_json_is_computed_quietly(store_dir, caplog):
    (store_dir / "stats.json").unlink()
    with caplog.at_level(logging.WARNING):
        stats, from_file = current_stats(open_store(store_dir))
    assert not from_file and stats == _computed(store_dir) and stats["graphs"] == 40 + 75 + 33 + 21
    assert not caplog.records


def test_outdated_stats_json_is_recomputed_quietly(store_dir, caplog):
    import numpy as np

    from gtg_data.store import StoreWriter
    from gtg_data.testing.graphs import random_unit

    with StoreWriter(str(store_dir)) as w:
        w.write_unit((9, "kinect", 0), **as_unit(random_unit(np.random.default_rng(5), 12)))
    with caplog.at_level(logging.WARNING):
        stats, from_file = current_stats(open_store(store_dir))
    assert not from_file and stats["graphs"] == 40 + 75 + 33 + 21 + 12
    assert not caplog.records


@pytest.mark.parametrize("damage", [b"{not json", b"\xff\xfe", b"[1, 2]", b'{"graphs": 3}',
                                    b'{"graphs": 3, "units": {}, "class_counts": {}, "nodes_per_graph": {}}'])
def test_damaged_stats_json_is_recomputed_and_reported(store_dir, caplog, damage):
    (store_dir / "stats.json").write_bytes(damage)
    with caplog.at_level(logging.WARNING, logger="gtg_data.store.tools.summary"):
        stats, from_file = current_stats(open_store(store_dir, verify=False))
    assert not from_file and stats == _computed(store_dir)
    assert len(caplog.records) == 1 and "stats.json is damaged" in caplog.records[0].getMessage()


def test_checksum_mismatch_is_reported(store_dir, caplog):
    doc = json.loads((store_dir / "stats.json").read_text())
    doc["nodes_per_graph"]["min"] += 1  # still a valid, current stats document, but not the one finalize wrote
    (store_dir / "stats.json").write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING, logger="gtg_data.store.tools.summary"):
        _stats, from_file = current_stats(open_store(store_dir))
    assert not from_file
    msg = caplog.records[0].getMessage()
    assert "stats.json is damaged" in msg and "gtg_meta.json records" in msg  # its recorded size and checksum


def test_an_unexpected_error_is_not_swallowed(store_dir, monkeypatch):
    store = open_store(store_dir)

    def broken():
        raise OSError("connection reset")

    monkeypatch.setattr(store, "stats", broken)
    with pytest.raises(OSError, match="connection reset"):
        current_stats(store)
