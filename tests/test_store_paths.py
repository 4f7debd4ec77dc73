"""Every per-unit path of the store is spelled once, in store.format.layout: the writer, the reader, verify
and the rebuild of derived files all go through its functions (so a changed layout moves them together)."""

from __future__ import annotations

import json

import numpy as np

from gtg_data.store import open_store
from gtg_data.store.format import layout
from gtg_data.store.format.layout import (
    CANDIDATE_COLUMNS,
    GRAPH_ARRAYS,
    LABEL_COLUMNS,
    candidate_array,
    graph_array,
    label_array,
    unit_path,
)
from gtg_data.testing.graphs import fill_store, small_layout, write_random_store


def _arrays_on_disk(store_dir, key) -> set[str]:
    base = store_dir / "units" / key
    return {p.parent.relative_to(base).as_posix() for p in base.rglob("zarr.json")
            if json.loads(p.read_text())["node_type"] == "array"}


def test_the_writer_puts_every_array_where_the_layout_says(tmp_path):
    w, written = fill_store(tmp_path / "s")
    w.finalize(show_progress=False)
    store = open_store(tmp_path / "s")
    u = store.units[0]
    want = ({graph_array(a) for a in GRAPH_ARRAYS} | {candidate_array(c) for c in ("grasp", *CANDIDATE_COLUMNS)}
            | {label_array(u.label_hash, c) for c in LABEL_COLUMNS})
    assert _arrays_on_disk(tmp_path / "s", u.key) == want
    assert unit_path(u.key, label_array(u.label_hash, "score")) == f"units/{u.key}/labels/{u.label_hash}/score"


def test_writer_reader_and_verify_agree_through_the_layout(tmp_path, monkeypatch):
    """With the sub-group names changed in layout alone, a store still writes, reads back exactly, verifies
    clean and rebuilds its index parts, and nothing lands at the default paths: no user spells a unit path."""
    from gtg_data.store.engine.rebuild import unit_part_and_stats
    from gtg_data.store.format.partials import read_index_part
    from gtg_data.store.tools.verify import verify_store

    ref = write_random_store(tmp_path / "ref", units=2, per_unit=60, layout=small_layout(), finalize=True)
    names = ["grasp", *CANDIDATE_COLUMNS, *LABEL_COLUMNS]
    reference = {u.key: (ref.read_graphs(u.key), ref.read_columns(u.key, names)) for u in ref.units}
    for name, moved in (("GRAPHS_GROUP", "g"), ("CANDIDATES_GROUP", "c_arrays"), ("LABELS_GROUP", "lab")):
        monkeypatch.setattr(layout, name, moved)
    url = tmp_path / "s"
    store = write_random_store(url, units=2, per_unit=60, layout=small_layout(), finalize=True)
    assert [u.key for u in store.units] == list(reference)
    for u in store.units:
        graphs, columns = reference[u.key]
        got = store.read_graphs(u.key)
        for name in GRAPH_ARRAYS:
            np.testing.assert_array_equal(getattr(got, name), getattr(graphs, name))
        got = store.read_columns(u.key, names)
        for name in names:
            np.testing.assert_array_equal(got[name], columns[name])
        assert {p.name for p in (url / "units" / u.key).iterdir() if p.is_dir()} == {"g", "c_arrays", "lab"}
        entry = store.record(u.key)
        part, _stats, _nbytes = unit_part_and_stats(store.fs, entry, 140)
        assert part.equals(read_index_part(store.fs, u.key))
    report = verify_store(str(url), deep=True, show_progress=False)
    assert report.verdicts and not report.damaged and not report.store_problems
