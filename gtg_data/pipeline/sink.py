"""The pipeline's side of gtg_data.store: open the writer, read the manifest, write/relabel/fail units.

The driver holds one StoreWriter (it creates the store, holds the lock, records failures, finalizes);
every task opens its own writer on the same URL with the driver's run id and writes only its unit.
The pipeline's two config hashes travel in each manifest entry's `config_hashes`
(`{"candidate": ..., "label": ...}`); the record's own `candidate_hash`/`label_hash` fields are content hashes
(of the stored arrays), a different thing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gtg_data.label_classes import CLASS_NAMES


@dataclass(frozen=True, kw_only=True)
class Entry:
    """What the planner needs of one manifest entry."""

    committed: bool
    candidate_config_hash: str | None  # the pipeline's config hash the unit was built with
    label_config_hash: str | None  # the pipeline's label-settings hash its labels were made with


def _source(cfg) -> dict:
    from gtg_data.synth.dataset import is_synthetic_root

    synthetic = cfg.synth.enabled or (not _is_url(str(cfg.root)) and is_synthetic_root(cfg.root))
    return {"root": str(cfg.root), "kind": "synthetic" if synthetic else "real"}


def _is_url(path: str) -> bool:
    return "://" in path


def open_writer(url: str, cfg):
    """The driver's StoreWriter: creates the store on first use; records the resolved recipe in its metadata.

    allow_config_change=True because the pipeline itself decides per unit (by the two hashes) what a
    changed recipe must rebuild or relabel.
    """
    from gtg_data.store import StoreWriter

    recipe = cfg.to_recipe_dict()
    recipe.pop("run", None)  # execution settings (workers, scheduler) are not part of the dataset's identity
    return StoreWriter(
        url, pipeline_config=recipe, source=_source(cfg), gripper=cfg.label.gripper, label_inputs=cfg.label_inputs(),
        layout=cfg.store_layout,
        graph_k=int(cfg.graph.k), graph_max_nodes=int(cfg.graph.max_nodes), allow_config_change=True,
        heartbeat_s=float(cfg.run.heartbeat_s), stale_after_s=float(cfg.run.stale_lock_s),
    )


def entries(writer) -> dict[str, Entry]:
    """Manifest entries keyed by unit key, reduced to what plan_units compares."""
    out = {}
    for key, e in writer.manifest().items():
        h = e.get("config_hashes") or {}
        out[key] = Entry(committed=e.get("status") == "committed", candidate_config_hash=h.get("candidate"),
                         label_config_hash=h.get("label"))
    return out


@lru_cache(maxsize=8)
def _task_writer(url: str, run_id: str | None):
    """One writer per worker process, store and run (opening reads gtg_meta.json)."""
    from gtg_data.store import StoreWriter

    return StoreWriter(url, run_id=run_id)


def write_unit(url: str, unit, *, run_id, candidates, labels, graphs, candidate_config_hash: str,
               label_config_hash: str, timings: dict | None = None) -> dict:
    """Write and commit one unit (its manifest entry is written last, after the data)."""
    return _task_writer(url, run_id).write_unit(
        unit.key, grasps=candidates, provenance=None, labels=labels, graphs=graphs,
        config_hashes={"candidate": candidate_config_hash, "label": label_config_hash}, timings=timings,
    )


def read_candidates(url: str, unit) -> np.ndarray:
    """The stored (N, 17) candidate grasps of a committed unit (for a relabel-only rerun)."""
    from gtg_data.store import open_store

    return open_store(url).read_columns(unit.key, ["grasp"])["grasp"]


def write_labels(url: str, unit, *, run_id, labels, candidate_config_hash: str, label_config_hash: str) -> dict:
    """Replace the labels of a committed unit; graphs and candidates are not touched."""
    return _task_writer(url, run_id).write_labels(
        unit.key, labels, config_hashes={"candidate": candidate_config_hash, "label": label_config_hash})


def record_failure(writer, unit, *, message: str, traceback: str | None) -> dict:
    """Record the unit as failed with its one-line error and traceback (the next run rebuilds it)."""
    return writer.write_failure(unit.key, message, traceback=traceback)


def finalize(writer, show_progress: bool | None = None) -> dict:
    """Index, stats and metadata counts of the store (after all tasks)."""
    return writer.finalize(show_progress=bool(show_progress))


def dataset_counts(url: str) -> dict[str, list[int]]:
    """Graphs per camera and class over the whole store: {camera: [n per class code 0..2]}."""
    from gtg_data.cameras import CAMERAS
    from gtg_data.store import open_store

    store = open_store(url)
    if store.num_graphs == 0:
        return {}
    cam = store.column("camera").astype(np.int64)
    cls = store.column("cls").astype(np.int64).clip(0, len(CLASS_NAMES) - 1)
    counts = np.zeros((len(CAMERAS), len(CLASS_NAMES)), np.int64)
    np.add.at(counts, (cam, cls), 1)
    return {CAMERAS[i]: [int(v) for v in counts[i]] for i in range(len(CAMERAS)) if counts[i].sum()}
