"""The dataset pipeline: a recipe (pipelines/*.toml) run as one dask task per unit (scene x camera x frame)."""

from gtg_data.pipeline.config import (
    LoadConfig,
    PipelineConfig,
    RunConfig,
    SynthStageConfig,
    config_from_recipe_dict,
    load_recipe,
    with_overrides,
)
from gtg_data.pipeline.runner import Plan, plan_units, run_pipeline
from gtg_data.pipeline.stages import DEFAULT_STAGES, StageFunctions
from gtg_data.pipeline.summary import RunSummary
from gtg_data.pipeline.tasks import UnitJob, UnitReport, build_unit, relabel_unit
from gtg_data.pipeline.units import Unit, enumerate_units, unit_seed

__all__ = [
    "LoadConfig", "PipelineConfig", "RunConfig", "SynthStageConfig", "config_from_recipe_dict",
    "load_recipe", "with_overrides", "Plan", "plan_units", "run_pipeline", "DEFAULT_STAGES", "StageFunctions",
    "RunSummary", "UnitJob", "UnitReport", "build_unit", "relabel_unit", "Unit", "enumerate_units",
    "unit_seed",
]
