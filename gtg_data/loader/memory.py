"""An in-memory graph store with the read interface of gtg_data.store.Store (gtg_data.graphs.source.GraphSource).

Useful for small experiments, for graphs built on the fly (inference, tests) and as the reference the
streaming loader is tested against.
"""

from __future__ import annotations

import numpy as np

from gtg_data.cameras import CAMERAS
from gtg_data.errors import StoreError
from gtg_data.graphs.csr import CSRGraphs
from gtg_data.label_classes import class_of_score
from gtg_data.store.engine.reader import UnitInfo

MemoryUnit = UnitInfo  # the store's unit type: one unit key type for stores on disk and in memory


class InMemoryStore:
    """Graphs (CSR arrays) and per-graph columns held in memory, read through the Store interface.

    `columns` must hold "score" (float) and may hold "scene", "frame", "camera", "cls" (derived from the
    score when absent). Units are the runs of equal (scene, camera, frame), which must be contiguous.
    """

    url = "in-memory"

    def __init__(self, csr, columns: dict[str, np.ndarray], *, chunk_graphs: int = 1024, meta=None):
        n = len(csr.node_ptr) - 1
        if "score" not in columns:
            raise StoreError("InMemoryStore: columns must include 'score'")
        cols = {name: np.asarray(v) for name, v in columns.items()}
        for name, v in cols.items():
            if v.shape[:1] != (n,):
                raise StoreError(f"InMemoryStore: column {name!r} has {v.shape[0]} rows, expected {n} graphs")
        cols.setdefault("cls", class_of_score(cols["score"]))
        cols.setdefault("scene", np.zeros(n, dtype=np.int32))
        cols.setdefault("frame", np.zeros(n, dtype=np.int32))
        cols.setdefault("camera", np.full(n, "kinect"))
        if chunk_graphs < 1:
            raise ValueError(f"chunk_graphs must be >= 1, got {chunk_graphs}")
        self._csr = csr if isinstance(csr, CSRGraphs) else CSRGraphs(node_xyz=csr.node_xyz, node_region=csr.node_region, nbr=csr.nbr,
                                                                    node_ptr=csr.node_ptr)
        self._cols = cols
        self.chunk_graphs = int(chunk_graphs)
        if meta is None:  # no recipe recorded: the graph shape of the given CSR, default metadata otherwise
            from gtg_data.store.format.meta import StoreMeta

            meta = StoreMeta(graph={"k": int(self._csr.k), "max_nodes": 140})
        self.meta = meta
        self.units = self._make_units()

    def _make_units(self) -> list[UnitInfo]:
        n = self.num_graphs
        if n == 0:
            return []
        sc, fr, cam = self._cols["scene"], self._cols["frame"], self._cols["camera"]
        change = np.flatnonzero((sc[1:] != sc[:-1]) | (fr[1:] != fr[:-1]) | (cam[1:] != cam[:-1])) + 1
        starts = np.concatenate([[0], change])
        stops = np.concatenate([change, [n]])
        names = cam if cam.dtype.kind in "OSU" else np.asarray(CAMERAS)[cam.astype(np.int64)]  # codes: a store's column
        units = [UnitInfo(int(sc[a]), str(names[a]), int(fr[a]), num_graphs=int(b - a), row_start=int(a))
                 for a, b in zip(starts, stops)]
        if len({u.key for u in units}) != len(units):
            raise StoreError("InMemoryStore: graphs of one (scene, camera, frame) unit are not contiguous")
        return units

    @property
    def num_graphs(self) -> int:
        return len(self._csr.node_ptr) - 1

    def column(self, name: str) -> np.ndarray:
        """Per-graph column `name` over all graphs."""
        if name not in self._cols:
            raise StoreError(f"InMemoryStore: no column {name!r}; columns: {sorted(self._cols)}")
        return self._cols[name]

    def read_rows(self, start: int, stop: int) -> CSRGraphs:
        """Graphs [start, stop) by global id, as a compact CSRGraphs."""
        if not 0 <= start <= stop <= self.num_graphs:
            raise StoreError(f"InMemoryStore: rows [{start}, {stop}) outside [0, {self.num_graphs})")
        return self._csr.take(np.arange(start, stop))

    def read_rows_columns(self, start: int, stop: int, names) -> dict[str, np.ndarray]:
        """Per-graph columns (and "num_nodes") of global rows [start, stop), as Store.read_rows_columns."""
        if not 0 <= start <= stop <= self.num_graphs:
            raise StoreError(f"InMemoryStore: rows [{start}, {stop}) outside [0, {self.num_graphs})")
        return {name: np.diff(self._csr.node_ptr[start:stop + 1]) if name == "num_nodes"
                else self.column(name)[start:stop] for name in names}

    def read_graphs(self, unit_key: str, start: int, stop: int) -> CSRGraphs:
        """Graphs [start, stop) of one unit."""
        for u in self.units:
            if u.key == unit_key:
                if not 0 <= start <= stop <= u.num_graphs:
                    raise StoreError(f"InMemoryStore: rows [{start}, {stop}) outside unit {unit_key} of {u.num_graphs}")
                return self.read_rows(u.row_start + start, u.row_start + stop)
        raise StoreError(f"InMemoryStore: no unit {unit_key!r}")
