"""GraspNet-1Billion AP evaluation of prediction dumps (graspnet.md §c), with the evaluator's quirks mirrored."""

from gtg_data.evaluation.ap import ap_summary, precision_matrix
from gtg_data.evaluation.dump import dump_path, read_dump_file
from gtg_data.evaluation.protocol import EvalConfig, FrameResult, cut_top_k, evaluate_frame, top_per_group
from gtg_data.evaluation.runner import evaluate_dump, format_results, summarise

__all__ = [
    "EvalConfig",
    "FrameResult",
    "ap_summary",
    "cut_top_k",
    "dump_path",
    "evaluate_dump",
    "evaluate_frame",
    "format_results",
    "precision_matrix",
    "read_dump_file",
    "summarise",
    "top_per_group",
]
