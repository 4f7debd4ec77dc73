"""GraspNet label-mismatch analysis: GraspNet's dense labels against labels recomputed by a gripper model.

Paper sub:m4 / fig:graspnet_mismatch: many grasps GraspNet labels valid collide once the full gripper
body is modelled. `run_mismatch` samples dense labels per scene, expands them into camera-frame grasps,
relabels them with gtg_data.labels and writes a Parquet table, a JSON summary and PNG figures.
"""

from gtg_data.analysis.config import MismatchConfig
from gtg_data.analysis.stats import MismatchStats

__all__ = ["MismatchConfig", "MismatchStats", "MismatchTask", "run_unit", "run_mismatch", "plan_tasks"]


def __getattr__(name):  # the heavy parts (reader, relabeller, dask) load on first use
    if name in ("MismatchTask", "run_unit"):
        from gtg_data.analysis import unit

        return getattr(unit, name)
    if name in ("run_mismatch", "plan_tasks"):
        from gtg_data.analysis import run

        return getattr(run, name)
    raise AttributeError(f"module 'gtg_data.analysis' has no attribute {name!r}")
