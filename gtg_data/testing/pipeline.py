"""Fast fake pipeline stages (importable by dask workers, as they live in the package), fake roots and recipes,
and a content hash of a store.

The fake stages keep the real data types (CandidateSet, LabelResult-like dict, CSRGraphs) and the real
store, but replace GPG/relabel/graph maths by seeded numpy so a unit takes milliseconds. A fake root is a
folder `scenes/scene_XXXX/` per scene; marker files inject faults:
  scenes/scene_XXXX/CORRUPT           -> the load stage raises GraspNetFormatError (a corrupt/missing file)
  scenes/scene_XXXX/CRASH_<cam>_<f>   -> the worker process dies (os._exit) while running that unit
  SLOW                                -> every unit sleeps that many seconds (for the kill-midway test)
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from gtg_data.candidates.candidate_set import PROVENANCE_DTYPES, CandidateSet
from gtg_data.errors import GraspNetFormatError
from gtg_data.graphs.csr import CSRGraphs
from gtg_data.grasp import GraspArray
from gtg_data.labels import LabelResult
from gtg_data.pipeline import StageFunctions


def make_fake_root(path: Path, scenes=(0, 1, 2)) -> Path:
    for s in scenes:
        (path / "scenes" / f"scene_{s:04d}").mkdir(parents=True, exist_ok=True)
    return path


def fake_load(root, scene, camera, frame):
    d = Path(root) / "scenes" / f"scene_{scene:04d}"
    if not d.is_dir():
        raise GraspNetFormatError(d, "scene folder missing")
    if (d / "CORRUPT").exists():
        raise GraspNetFormatError(d / "meta" / f"{frame:04d}.mat", "corrupt file (injected)")
    if (d / f"CRASH_{camera}_{frame}").exists():
        os._exit(13)  # a hard worker crash, as a segfault in a native library would be
    slow = Path(root) / "SLOW"
    if slow.exists():
        time.sleep(float(slow.read_text() or 0.2))
    return SimpleNamespace(scene_id=scene, camera=camera, frame_id=frame)


def fake_candidates(frame, cfg, seed):
    rng = np.random.default_rng(seed)
    n = int(cfg.candidates.gpg.num_samples) // 10 + int(rng.integers(0, 12))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    rot = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1).reshape(n, 3, 3)
    g = GraspArray.from_components(
        rotations=rot, translations=rng.uniform(-0.2, 0.2, (n, 3)) + [0, 0, 0.6], widths=rng.uniform(0.02, 0.1, n),
        depths=np.full(n, 0.02), heights=np.full(n, 0.02), scores=np.zeros(n), object_ids=rng.integers(0, 5, n))
    prov = {k: np.zeros(n, dt) for k, dt in PROVENANCE_DTYPES.items()}
    prov["sample_index"] = np.arange(n, dtype=np.int32)
    prov["source"] = rng.integers(0, 2, n).astype(np.uint8)
    return CandidateSet(g, prov)


def fake_labels(grasps, frame, root, cfg, gripper):
    t = np.asarray(grasps.translations, np.float64)
    h = np.abs(np.sin(1e3 * t.sum(axis=1)))  # deterministic function of the candidates only
    if not cfg.label.quantize:  # a label setting the relabel test changes
        h = 1.0 - h
    cls = np.where(h < 0.3, 0, np.where(h < 0.5, 1, 2)).astype(np.int8)
    score = np.where(cls == 0, -1.0, np.where(cls == 1, -0.5, h)).astype(np.float32)
    n = len(h)
    return LabelResult(score=score, cls=cls, mu_min=np.where(cls == 2, 1.2 - h, np.inf).astype(np.float32),
                       object_id=np.asarray(grasps.object_ids, np.int32), collision=cls == 0, empty=np.zeros(n, bool),
                       part=np.where(cls == 0, 0, -1).astype(np.int8))


def fake_points(frame, cfg):
    rng = np.random.default_rng([frame.scene_id, frame.frame_id, len(frame.camera)])
    return rng.uniform(-0.3, 0.3, (500, 3)).astype(np.float32)


def fake_graphs(points, grasps, cfg):
    n = len(grasps)
    t = np.asarray(grasps.translations)
    counts = (np.abs(t[:, 0] * 1e4).astype(np.int64) % 12) + 6  # 6..17 nodes, depends on the candidate only
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    m = int(ptr[-1])
    owner = np.repeat(np.arange(n), counts)
    local = np.arange(m) - ptr[owner]
    xyz = (points[(np.arange(m) * 7 + owner) % len(points)] - t[owner]).astype(np.float32)
    k = int(cfg.graph.k)
    nbr = ((local[:, None] + np.arange(1, k + 1)[None, :]) % counts[owner][:, None]).astype(np.uint8)
    n_inside = counts // 2
    region = (local >= n_inside[owner]).astype(np.uint8)
    return CSRGraphs(node_xyz=xyz, node_region=region, nbr=nbr, node_ptr=ptr, n_inside=n_inside.astype(np.int16))


FAKE_STAGES = StageFunctions(load=fake_load, candidates=fake_candidates, labels=fake_labels, points=fake_points,
                             graphs=fake_graphs)


def store_content_hash(url) -> str:
    """sha256 over every committed unit's graphs, candidates and labels in canonical order (timestamps excluded)."""
    from gtg_data.store import open_store

    store = open_store(url)
    h = hashlib.sha256()
    names = [n for n in store.column_names() if n not in ("num_nodes",)]
    for u in store.units:
        h.update(u.key.encode())
        g = store.read_graphs(u.key)
        for a in (g.node_xyz, g.node_region, g.nbr, g.node_ptr, g.n_inside):
            h.update(np.ascontiguousarray(a).tobytes())
        cols = store.read_columns(u.key, names)
        for name in names:
            h.update(name.encode())
            h.update(np.ascontiguousarray(cols[name]).tobytes())
    return h.hexdigest()


def fake_recipe(root: Path, store: Path, **tables) -> dict:
    """A small recipe dict for the fake stages (3 scenes x 2 cameras x 2 frames = 12 units)."""
    d = {"name": "test", "seed": 7, "root": str(root), "store": {"path": str(store), "graph_chunk": 64,
         "graph_shard": 256, "node_chunk": 512, "node_shard": 2048},
         "load": {"scenes": "0-2", "cameras": ["kinect", "realsense"], "frames": "0-1"},
         "candidates": {"gpg": {"num_samples": 100}},
         "run": {"workers": 2, "retries": 0, "allowed_failures": 1, "heartbeat_s": 1.0}}
    for k, v in tables.items():
        d[k] = {**d.get(k, {}), **v} if isinstance(v, dict) else v
    return d
