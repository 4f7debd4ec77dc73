"""Rebalanced streaming loader: sampler (seed, epoch) -> chunk-aligned block reads -> dense batches."""

from gtg_data.loader.config import LoaderConfig
from gtg_data.loader.csr import CSRBlock, concat_blocks, densify, slice_graphs, take_graphs
from gtg_data.loader.memory import InMemoryStore, MemoryUnit
from gtg_data.loader.sampler import EpochPlan, RebalancedSampler, store_blocks
from gtg_data.loader.stream import GraphStream, dense_batches, to_pyg_batch, to_torch

__all__ = ["LoaderConfig", "CSRBlock", "concat_blocks", "densify", "slice_graphs", "take_graphs", "InMemoryStore", "MemoryUnit",
           "EpochPlan", "RebalancedSampler", "store_blocks", "GraphStream", "dense_batches", "to_pyg_batch",
           "to_torch"]
