"""Random but well-formed graphs, store units and stores (seeded), for tests and benchmarks."""

from __future__ import annotations

import contextlib

import numpy as np

from gtg_data.graphs.csr import CSRGraphs
from gtg_data.grasp import GraspArray
from gtg_data.label_classes import class_of_score


def random_csr(n_graphs: int, seed: int = 0, *, min_nodes: int = 6, max_nodes: int = 140, k: int = 5):
    """Random CSRGraphs (n_inside derived): inside nodes first, then outside; neighbours are random other nodes
    of the same graph."""

    rng = np.random.default_rng(seed)
    counts = rng.integers(min_nodes, max_nodes + 1, n_graphs)
    ptr = np.zeros(n_graphs + 1, np.int64)
    np.cumsum(counts, out=ptr[1:])
    m = int(ptr[-1])
    gid = np.repeat(np.arange(n_graphs), counts)
    local = np.arange(m) - ptr[gid]
    n_in = (counts * rng.uniform(0.2, 0.8, n_graphs)).astype(np.int64)
    region = (local >= n_in[gid]).astype(np.uint8)
    nbr = ((local[:, None] + rng.integers(1, 1 << 20, (m, k))) % counts[gid][:, None]).astype(np.uint8)
    xyz = rng.normal(0, 0.03, (m, 3)).astype(np.float32)
    return CSRGraphs(node_xyz=xyz, node_region=region, nbr=nbr, node_ptr=ptr)


def random_scores(rng, n: int, *, feasible: float, low: float) -> np.ndarray:
    """float32 scores: a share `feasible` in [0, 1), `low` at -0.5 (low quality), the rest -1 (collision)."""
    u = rng.random(n)
    return np.where(u < feasible, rng.uniform(0, 1, n), np.where(u < feasible + low, -0.5, -1.0)).astype(np.float32)


def labels_of_scores(score: np.ndarray) -> dict[str, np.ndarray]:
    """The seven label columns of a store unit for given scores (no friction, no object, no part)."""
    n = len(score)
    return {"score": score, "cls": class_of_score(score), "mu_min": np.full(n, np.inf, np.float32),
            "object_id": np.zeros(n, np.int32), "collision": score == -1.0, "empty": np.zeros(n, bool),
            "part": np.full(n, -1, np.int8)}


UNIT_ARRAYS = ("grasps", "provenance", "labels", "graphs")  # StoreWriter.write_unit's data keywords


def as_unit(data) -> dict:
    """The (grasps, provenance, labels, graphs) tuple of random_unit as StoreWriter.write_unit's keywords."""
    return dict(zip(UNIT_ARRAYS, data, strict=True))


def random_unit(rng, n: int, min_nodes: int = 0):
    """Random but well-formed candidates, provenance, labels and graphs of n candidates (a store unit):
    (grasps, provenance, labels, graphs); as_unit() makes them StoreWriter.write_unit's keywords."""
    sizes = rng.integers(min_nodes, 141, n)
    n_in = np.minimum(sizes, rng.integers(0, 71, n))
    ptr = np.concatenate([[0], np.cumsum(sizes)])
    m = int(ptr[-1])
    local = np.arange(m) - np.repeat(ptr[:-1], sizes)
    region = (local >= np.repeat(n_in, sizes)).astype(np.uint8)
    graphs = CSRGraphs(node_xyz=rng.normal(size=(m, 3)), node_region=region, nbr=rng.integers(0, 140, (m, 5)), node_ptr=ptr, n_inside=n_in)
    grasps = GraspArray(rng.normal(size=(n, 17)).astype(np.float32))
    score = rng.choice([-1.0, -0.5, 0.25, 0.9], n).astype(np.float32)
    cls = np.where(score < -0.75, 0, np.where(score < -0.25, 1, 2))
    labels = {"score": score, "cls": cls, "mu_min": rng.uniform(0.1, 1, n), "object_id": rng.integers(0, 88, n),
              "collision": score == -1, "empty": np.zeros(n, bool), "part": np.full(n, -1)}
    prov = {"source": rng.integers(0, 2, n), "sample_index": rng.integers(0, 1000, n),
            "antipodal_full": rng.random(n) < 0.5, "object_width": rng.random(n)}
    return grasps, prov, labels, graphs


STORE_UNITS = [(3, "realsense", 1), (0, "kinect", 2), (0, "kinect", 0), (1, "realsense", 0), (0, "realsense", 0)]


def fill_store(url, *, seed: int = 0, layout=None, sizes=(40, 0, 75, 33, 21)):
    """A writer over a new store (layout default small_layout()) with the units STORE_UNITS (written out of
    order, one empty) of random_unit data; returns (writer, {unit: data}). Not finalized."""
    from gtg_data.store import StoreWriter

    rng = np.random.default_rng(seed)
    w = StoreWriter(url, pipeline_config={"graphs": {"k": 5}}, source={"root": "/data/graspnet", "kind": "real"},
                    layout=layout if layout is not None else small_layout())
    written = {}
    for unit, n in zip(STORE_UNITS, sizes):
        data = random_unit(rng, n)
        w.write_unit(unit, **as_unit(data), config_hashes={"graphs": "abc"}, timings={"graphs_s": 0.5})
        written[unit] = data
    return w, written


def small_layout():
    """A StoreLayout with many small chunks and shards (exercises chunk and shard boundaries)."""
    from gtg_data.store import StoreLayout

    return StoreLayout(node_chunk=256, node_shard=1024, graph_chunk=16, graph_shard=64)


def random_store(n_graphs: int = 3000, seed: int = 0, *, n_scenes: int = 6, frames_per_scene: int = 2,
                 chunk_graphs: int = 64, feasible: float = 0.1, low: float = 0.3, **kw):
    """An InMemoryStore with classes drawn at the given fractions and contiguous (scene, frame) units."""
    from gtg_data.loader import InMemoryStore

    rng = np.random.default_rng(seed + 1)
    csr = random_csr(n_graphs, seed, **kw)
    score = random_scores(rng, n_graphs, feasible=feasible, low=low)
    unit = np.sort(rng.integers(0, n_scenes * frames_per_scene, n_graphs))
    return InMemoryStore(csr, {"score": score, "scene": (unit // frames_per_scene).astype(np.int32),
                               "frame": (unit % frames_per_scene).astype(np.int32)}, chunk_graphs=chunk_graphs)


def write_random_store(path, *, units: int = 3, per_unit: int = 400, seed: int = 0, layout=None,
                       feasible: float = 0.2, low: float = 0.3, finalize: bool = False):
    """A real gtg_data.store zarr store of random graphs (10..140 nodes, k = 5; scenes 0..units-1, kinect
    frame 0; class shares `feasible` / `low` / rest collision), opened for reading."""
    from gtg_data.store import StoreWriter, open_store

    rng = np.random.default_rng(seed)
    w = StoreWriter(str(path), layout=layout, source={"root": "", "kind": "synthetic"})
    eye = np.zeros((per_unit, 17), np.float32)
    eye[:, 4], eye[:, 8], eye[:, 12] = 1, 1, 1  # identity rotations
    for s in range(units):
        c = random_csr(per_unit, seed + s, min_nodes=10, max_nodes=140)
        n_in = np.bincount(np.repeat(np.arange(per_unit), np.diff(c.node_ptr)), weights=c.node_region == 0,
                           minlength=per_unit)
        g = CSRGraphs(node_xyz=c.node_xyz, node_region=c.node_region, nbr=c.nbr, node_ptr=c.node_ptr, n_inside=n_in)
        w.write_unit((s, "kinect", 0), grasps=eye, provenance=None, labels=labels_of_scores(random_scores(rng, per_unit, feasible=feasible, low=low)), graphs=g)
    if finalize:
        w.finalize(show_progress=False)
    return open_store(str(path))


@contextlib.contextmanager
def torch_single_thread():
    """One intra-op thread: on a small, shared CI machine torch's thread pool only adds contention."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)
