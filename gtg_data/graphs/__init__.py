"""Candidate graphs (paper subsec:m2): gripper-frame inside/outside points, FPS 70+70, kNN k=5, CSR layout."""

from gtg_data.graphs.build import build_graph_single, build_graphs, build_graphs_reference
from gtg_data.graphs.config import GraphConfig
from gtg_data.graphs.csr import (
    REGION_INSIDE,
    REGION_OUTSIDE,
    CSRGraphs,
    GraphView,
    densify,
    node_features,
    ragged_arange,
)

__all__ = [
    "GraphConfig", "build_graphs", "build_graph_single", "build_graphs_reference", "CSRGraphs", "GraphView",
    "densify", "node_features", "ragged_arange", "REGION_INSIDE", "REGION_OUTSIDE",
]
