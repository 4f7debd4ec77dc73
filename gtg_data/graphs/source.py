"""GraphSource: the read interface every graph store offers to the loader, training and inference.

Satisfied by the zarr store (gtg_data.store.Store) and the in-memory store (gtg_data.loader.InMemoryStore),
so consumers use these members directly instead of probing with getattr.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from gtg_data.graphs.csr import CSRGraphs


@runtime_checkable
class UnitRecord(Protocol):
    """One unit (scene x camera x frame) of a source: its graphs are rows row_start .. row_start + num_graphs."""

    key: str
    scene: int
    camera: str
    frame: int
    num_graphs: int
    row_start: int


@runtime_checkable
class GraphSource(Protocol):
    """Graphs with per-graph columns, addressed by global row id (units in row order)."""

    url: str  # where the graphs live ("in-memory" for a memory store)
    meta: Any  # gtg_data.store.StoreMeta: graph shape (meta.graph["k"]), recipe (meta.pipeline_config), config_hash

    @property
    def units(self) -> Sequence[UnitRecord]: ...

    @property
    def num_graphs(self) -> int: ...

    @property
    def chunk_graphs(self) -> int: ...  # rows per storage chunk: reads aligned to it are cheapest

    def column(self, name: str) -> np.ndarray: ...  # per-graph column over all graphs

    def read_rows(self, start: int, stop: int) -> CSRGraphs: ...  # graphs [start, stop) by global id

    def read_graphs(self, unit_key: str, start: int, stop: int) -> CSRGraphs: ...  # rows of one unit
