"""One evaluation episode: T model steps (T * frameskip env steps) from the task's start, scored on the final state.

The planner gets observations, proprioception, the goal image and the video plan through the Planner interface,
never the simulator: the runner owns the env and only passes pixels and proprio on.
"""

from __future__ import annotations

import time

import numpy as np

from gvpwm_ros.data.tasks import Task
from gvpwm_ros.planning.base import History, Planner, PlanningProblem

HISTORY = 3


def make_problem(task: Task, source: str, resolution: int, severity: float | None = None,
                 seed: int = 0, generator: str = "", video_plan: np.ndarray | None = None) -> PlanningProblem:
    """The planner's view of a task: goal image, horizon and (unless source is 'none') a video plan; `generator`:
    the checkpoint of source 'generated' (empty: the shipped one); `video_plan`: the plan's frames at the model
    step, made beforehand (a pre-generated file), instead of the source's."""
    video = video_plan
    if video is not None and len(video) != task.horizon + 1:
        raise ValueError(f"a video plan for {task.task_id} needs {task.horizon + 1} frames, got {len(video)}")
    if source != "none" and video is None:
        from gvpwm_ros.video.sources import make_video_plan

        video = make_video_plan(task, source, resolution, task.frameskip, severity=severity, seed=seed,
                                generator=generator).frames
    return PlanningProblem(goal_image=task.goal_image(resolution), horizon=task.horizon, video_plan=video,
                           task_id=task.task_id)


def run_episode(task: Task, planner: Planner, source: str = "oracle", resolution: int = 64,
                severity: float | None = None, seed: int = 0, keep_frames: bool = False,
                method: str | None = None, generator: str = "", video_plan: np.ndarray | None = None) -> dict:
    """Execute the planner for task.horizon model steps and return the episode's record (JSON-ready)."""
    env = task.make_env(resolution)
    k = task.frameskip
    problem = make_problem(task, source, resolution, severity, seed, generator, video_plan)
    planner.reset(problem)
    obs = env.observe()
    pixels, proprio, actions = [obs["pixels"]], [obs["proprio"]], []
    frames = [obs["pixels"]] if keep_frames else []
    plan_seconds, violation, info = [], float("nan"), {}
    for step in range(task.horizon):
        history = History(np.stack(pixels[-HISTORY:]), np.stack(proprio[-HISTORY:]),
                          np.stack(actions[-(HISTORY - 1):]) if len(pixels) > 1 else np.zeros((0, k, 2)))
        t0 = time.perf_counter()
        result = planner.plan(history, step)
        plan_seconds.append(time.perf_counter() - t0)
        chunk = np.asarray(result.actions, dtype=np.float64)
        if chunk.shape != (k, 2) or not np.all(np.isfinite(chunk)):
            raise RuntimeError(f"{planner.name} returned actions of shape {chunk.shape} (finite: "
                               f"{np.all(np.isfinite(chunk))}); expected ({k}, 2) finite")
        for a in chunk:
            obs, _, _, _, info = env.step(a)
            if keep_frames:
                frames.append(obs["pixels"])
        pixels.append(obs["pixels"])
        proprio.append(obs["proprio"])
        actions.append(chunk)
        violation = float(result.info.get("dynamics_violation", float("nan")))
    state = env.get_state()
    record = {
        "task_id": task.task_id, "env": task.env, "horizon": task.horizon, "method": method or planner.name, "source": source,
        "severity": severity, "success": bool(info["success"]), "position_error": float(info["position_error"]),
        "plan_s": float(np.sum(plan_seconds)), "plan_s_max_step": float(np.max(plan_seconds)),
        "dynamics_violation": violation, "final_state": state.tolist(),
        "actions": np.stack(actions).reshape(-1, 2).tolist(),
    }
    if task.env == "pusht":
        from gvpwm_ros.envs.pusht_geometry import coverage

        record["angle_error_deg"] = float(np.rad2deg(info["angle_error"]))
        record["coverage"] = coverage(state[2:5], task.goal_state[2:5])
    if keep_frames:
        record["frames"] = np.stack(frames)
    return record
