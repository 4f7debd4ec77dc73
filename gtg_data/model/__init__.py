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
from gtg_data.model.net import DenseSAGEMax, GtGNet, GtGNetConfig, masked_batchnorm

__all__ = ["GtGNet", "GtGNetConfig", "DenseSAGEMax", "masked_batchnorm", "Ensemble", "save_checkpoint",
           "read_checkpoint", "load_model", "load_ensemble", "CheckpointError", "CHECKPOINT_FORMAT",
           "CHECKPOINT_VERSION"]
