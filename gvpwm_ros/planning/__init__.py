"""Planners behind one interface (base.Planner): GVP-WM (video-guided latent collocation) and the CEM / GD baselines.

    planner = GVPWMPlanner(world_model, paper_config("pusht", 25))
    planner.reset(PlanningProblem(goal_image, horizon=25, video_plan=frames))
    result = planner.plan(history, step)  # result.actions: (frameskip, 2) raw env actions, result.info: costs
"""

from gvpwm_ros.planning.base import History, Planner, PlanningProblem, PlanResult
from gvpwm_ros.planning.cem import CEMPlanner
from gvpwm_ros.planning.config import ABLATIONS, CEMConfig, GDConfig, GVPWMConfig, paper_config, with_ablation
from gvpwm_ros.planning.gd import GDPlanner
from gvpwm_ros.planning.gvpwm import GVPWMPlanner, augmented_lagrangian_terms, dual_update

__all__ = ["ABLATIONS", "CEMConfig", "CEMPlanner", "GDConfig", "GDPlanner", "GVPWMConfig", "GVPWMPlanner", "History",
           "Planner", "PlanningProblem", "PlanResult", "augmented_lagrangian_terms", "dual_update", "paper_config",
           "with_ablation"]
