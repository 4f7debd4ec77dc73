"""Atomic writes (gtg_data.files): the final name appears only complete; a failed write leaves no trace."""

from __future__ import annotations

import json

import pytest

from gtg_data.files import atomic_path, write_json


def test_write_json_replaces_atomically(tmp_path):
    p = tmp_path / "out.json"
    write_json(p, {"a": 1}, indent=1)
    write_json(p, {"a": 2})
    assert json.loads(p.read_text()) == {"a": 2}
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.json"]


def test_failed_write_keeps_the_old_file_and_no_tmp(tmp_path):
    p = tmp_path / "model.pt"
    p.write_text("old")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert p.read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["model.pt"]
