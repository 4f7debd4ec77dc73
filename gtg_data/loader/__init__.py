"""Rebalanced streaming loader: sampler (seed, epoch) -> chunk-aligned block reads -> dense batches."""

from gtg_data.graphs.csr import CSRGraphs, densify
from gtg_data.loader.config import LoaderConfig
from gtg_data.loader.memory import InMemoryStore, MemoryUnit
from gtg_data.loader.sampler import EpochPlan, RebalancedSampler, store_blocks
from gtg_data.loader.stream import GraphStream, dense_batches, to_pyg_batch, to_torch

__all__ = ["LoaderConfig", "CSRGraphs", "densify", "InMemoryStore", "MemoryUnit",
           "EpochPlan", "RebalancedSampler", "store_blocks", "GraphStream", "dense_batches", "to_pyg_batch",
           "to_torch"]
