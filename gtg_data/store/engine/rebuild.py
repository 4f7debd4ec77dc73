"""Rebuild a unit's index part and partial stats from its arrays (for migrated and crash-interrupted units).

Format 2 writers produce both at commit; this is the slow path for a 1.x unit (`gtg-data migrate`) and
for a unit whose writer died between its commit and its index part (finalize finds it through the journal).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import zarr

from gtg_data.errors import StoreError
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import candidate_array, graph_array, label_array, unit_path
from gtg_data.store.format.partials import partial_stats, unit_index_table


def _read(fs: StoreFS, path: str) -> np.ndarray:
    try:
        return zarr.open_array(store=fs.zarr_store, path=path, mode="r")[...]
    except (FileNotFoundError, KeyError, zarr.errors.NodeTypeValidationError) as exc:
        raise StoreError(f"{fs.url}: array {path} is missing (store damaged?)") from exc


def unit_part_and_stats(fs: StoreFS, entry: dict, max_nodes: int) -> tuple[pa.Table, dict, int]:
    """(index part, partial_stats, stored_bytes) of a committed unit, read from its arrays."""
    key = entry["key"]
    labels = {name: _read(fs, unit_path(key, label_array(entry["label_hash"], name)))
              for name in ("cls", "score", "mu_min", "object_id")}
    source = _read(fs, unit_path(key, candidate_array("source")))
    ptr = _read(fs, unit_path(key, graph_array("node_ptr")))
    n_inside = _read(fs, unit_path(key, graph_array("n_inside")))
    if len(ptr) != entry["num_graphs"] + 1 or len(labels["cls"]) != entry["num_graphs"]:
        raise StoreError(f"{fs.url}: unit {key} has {len(ptr) - 1} graphs / {len(labels['cls'])} labels, its "
                         f"manifest entry says {entry['num_graphs']} (store damaged?)")
    part = unit_index_table(key, labels, source=source, node_ptr=ptr, n_inside=n_inside)
    return part, partial_stats(labels["cls"], labels["score"], source=source, node_ptr=ptr, n_inside=n_inside,
                               max_nodes=max_nodes), \
        fs.size_bytes(unit_path(key))
