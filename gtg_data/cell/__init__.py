"""The simulated (or real) 4-DoF grasping cell: clearing sessions, replay, export to the GraspNet layout."""

from gtg_data.cell.export import export_scene
from gtg_data.cell.judge import Judgement, judge_grasp
from gtg_data.cell.pipeline import AttemptPlan, PolicyConfig, choose, plan_attempt
from gtg_data.cell.replay import ReplayReport, ReplayTolerance, format_replay, replay_session
from gtg_data.cell.scene import Catalogue, CellScene, CellSceneConfig, SimObject
from gtg_data.cell.scoring import EnsembleScorer, HeuristicConfig, HeuristicScorer, Scorer, make_scorer
from gtg_data.cell.session import CellConfig, CellReport, SceneResult, format_table, run_cell

__all__ = [
    "export_scene", "Judgement", "judge_grasp", "AttemptPlan", "PolicyConfig", "choose", "plan_attempt",
    "ReplayReport", "ReplayTolerance", "format_replay", "replay_session", "Catalogue", "CellScene",
    "CellSceneConfig", "SimObject", "EnsembleScorer", "HeuristicConfig", "HeuristicScorer", "Scorer", "make_scorer",
    "CellConfig", "CellReport", "SceneResult", "format_table", "run_cell",
]
