"""How good is GVP-WM's first solve? A fast proxy for tuning the solver, next to the expert's own actions.

For each of the first N tasks of a Push-T task set, solve the first MPC step (the whole horizon, from the start
observation) with each configuration and report:
  - model goal cost: MSE(z_T, z_g) of the executed action sequence rolled out open loop in the world model, over the
    entries the planner compares (what the solver minimises, up to its other terms);
  - action energy: sum ||a||^2 of that sequence (normalised units);
  - real open-loop error: the joint position error (agent + block) after executing the whole sequence in the
    simulator, without re-planning: a single number for "does this plan work outside the model".
The expert's actions (the task's own segment) give the reference row. Closed-loop success needs `gvpwm eval run`;
this takes seconds per configuration.

    python bench/first_solve_quality.py --tasks 4 --config '{}' --config '{"lr": 0.01}' \
        --out results/bench/first_solve_quality.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.tasks import Task, load_taskset
from gvpwm_ros.eval.episode import make_problem
from gvpwm_ros.planning.base import History
from gvpwm_ros.planning.common import rollout
from gvpwm_ros.planning.config import GVPWMConfig
from gvpwm_ros.planning.gvpwm import GVPWMPlanner
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint

CHECKPOINT = Path(__file__).resolve().parents[1] / "gvpwm_ros" / "checkpoints" / "pusht_wm.pt"


def open_loop_error(task: Task, raw_chunks: np.ndarray) -> float:
    """Joint position error (agent xy + block xy) after executing every chunk in the simulator."""
    env = task.make_env(64)
    info = {"state": env.get_state()}
    for chunk in raw_chunks:
        for a in chunk:
            _, _, _, _, info = env.step(a)
    return float(np.linalg.norm(info["state"][:4] - task.goal_state[:4]))


@torch.no_grad()
def score(wm: WorldModel, planner: GVPWMPlanner, sub, actions: torch.Tensor, task: Task) -> dict:
    z = rollout(wm, sub.z_hist, sub.a_hist, actions[None])[0]
    return {"model_goal_cost": float((z[-1, : planner.W] - sub.z_goal).pow(2).mean()),
            "action_energy": float(actions.pow(2).sum()),
            "real_open_loop_error": open_loop_error(task, wm.denormalize_actions(actions).numpy())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--horizon", type=int, default=25)
    parser.add_argument("--tasks", type=int, default=4, help="first N tasks of the set")
    parser.add_argument("--config", action="append", default=[], help="GVPWMConfig overrides as JSON (repeat)")
    parser.add_argument("--world-model", default=str(CHECKPOINT))
    parser.add_argument("--out", help="JSON file for the figures")
    args = parser.parse_args()
    torch.set_num_threads(1)
    wm, _ = load_checkpoint(args.world_model)
    tasks = load_taskset("pusht", args.horizon, verify=0)[0][: args.tasks]
    rows = []
    for overrides in args.config or ["{}"]:
        cfg = GVPWMConfig(**json.loads(overrides))
        per_task, expert, seconds = [], [], []
        for task in tasks:
            planner = GVPWMPlanner(wm, cfg)
            planner.reset(make_problem(task, "oracle", 64))
            obs = task.make_env(64).observe()
            history = History(obs["pixels"][None], obs["proprio"][None], np.zeros((0, wm.frameskip, 2)))
            sub = planner._subproblem(history, 0)
            t0 = time.perf_counter()
            planner.plan(history, 0)
            seconds.append(time.perf_counter() - t0)
            per_task.append(score(wm, planner, sub, planner.solution["executed"], task))
            raw = torch.from_numpy(np.asarray(task.actions, np.float32).reshape(-1, wm.frameskip, 2))
            expert.append(score(wm, planner, sub, wm.normalize_actions(raw), task))
        row = {"config": json.loads(overrides), "solve_s_mean": float(np.mean(seconds))}
        for key in per_task[0]:
            row[key] = float(np.mean([p[key] for p in per_task]))
            row[f"expert_{key}"] = float(np.mean([e[key] for e in expert]))
        rows.append(row)
        print(f"{overrides:>60}  model goal {row['model_goal_cost']:.4f} (expert {row['expert_model_goal_cost']:.4f})  "
              f"energy {row['action_energy']:6.1f} (expert {row['expert_action_energy']:.1f})  real open-loop error "
              f"{row['real_open_loop_error']:6.1f} (expert {row['expert_real_open_loop_error']:.1f})  "
              f"{row['solve_s_mean']:.1f} s", flush=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"tasks": [t.task_id for t in tasks], "world_model": args.world_model,
                                              "rows": rows}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
