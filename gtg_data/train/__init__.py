"""Ensemble training stage: scene folds, rebalanced streaming, Adam + MSE, best-checkpoint selection, resume."""

from gtg_data.train.config import TrainConfig
from gtg_data.train.folds import Fold, scene_folds
from gtg_data.train.trainer import (
                                    MANIFEST_FILE,
                                    load_trained_ensemble,
                                    read_manifest,
                                    resolve_device,
                                    store_hash,
                                    train_ensemble,
                                    train_member,
)

__all__ = ["TrainConfig", "Fold", "scene_folds", "train_ensemble", "train_member", "load_trained_ensemble",
           "read_manifest", "resolve_device", "store_hash", "MANIFEST_FILE"]
