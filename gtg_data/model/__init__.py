"""The GtG 2.0 GNN scorer (dense, gather-based), its ensemble and checkpoints.

The names load on first use (PEP 562), so the torch-free modules of this package (flat, export, scorer,
run) import without torch."""

from __future__ import annotations

import importlib

_WHERE = {"GtGNet": "net", "GtGNetConfig": "net", "DenseSAGEMax": "net", "flat_neighbours": "net",
          "Ensemble": "ensemble", "FusedEnsemble": "fused", "fold_bn": "fused", "save_checkpoint": "checkpoint",
          "read_checkpoint": "checkpoint", "load_model": "checkpoint", "load_ensemble": "checkpoint",
          "CheckpointError": "checkpoint", "CHECKPOINT_FORMAT": "checkpoint", "CHECKPOINT_VERSION": "checkpoint"}

__all__ = ["GtGNet", "GtGNetConfig", "DenseSAGEMax", "flat_neighbours", "Ensemble", "FusedEnsemble", "fold_bn", "save_checkpoint",
           "read_checkpoint", "load_model", "load_ensemble", "CheckpointError", "CHECKPOINT_FORMAT",
           "CHECKPOINT_VERSION"]


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f"gtg_data.model.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gtg_data.model' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
