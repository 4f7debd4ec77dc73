"""Ensemble training stage: scene folds, rebalanced streaming, Adam + MSE, best-checkpoint selection, resume.

The names are loaded on first use (PEP 562), so importing a light submodule (gtg_data.train.provenance,
the config) does not import the trainer with torch, the loader and the store."""

from __future__ import annotations

import importlib

_WHERE = {"TrainConfig": "config", "Fold": "folds", "scene_folds": "folds", "ENSEMBLE_JSON": "trainer",
          "load_trained_ensemble": "trainer", "read_ensemble_json": "trainer", "resolve_device": "trainer",
          "store_hash": "trainer", "train_ensemble": "trainer", "train_member": "trainer"}

__all__ = ["TrainConfig", "Fold", "scene_folds", "train_ensemble", "train_member", "load_trained_ensemble",
           "read_ensemble_json", "resolve_device", "store_hash", "ENSEMBLE_JSON"]


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'gtg_data.train' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"gtg_data.train.{_WHERE[name]}"), name)
    globals()[name] = value  # later lookups (and monkeypatching) see a plain module attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
