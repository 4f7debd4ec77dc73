"""The GtG 2.0 GNN scorer (dense, gather-based), its ensemble and checkpoints."""

from gtg_data.model.checkpoint import (
                                       CHECKPOINT_FORMAT,
                                       CHECKPOINT_VERSION,
                                       CheckpointError,
                                       load_ensemble,
                                       load_model,
                                       read_checkpoint,
                                       save_checkpoint,
)
from gtg_data.model.ensemble import Ensemble
from gtg_data.model.fused import FusedEnsemble, fold_bn
from gtg_data.model.net import DenseSAGEMax, GtGNet, GtGNetConfig, flat_neighbours

__all__ = ["GtGNet", "GtGNetConfig", "DenseSAGEMax", "flat_neighbours", "Ensemble", "FusedEnsemble", "fold_bn", "save_checkpoint",
           "read_checkpoint", "load_model", "load_ensemble", "CheckpointError", "CHECKPOINT_FORMAT",
           "CHECKPOINT_VERSION"]
