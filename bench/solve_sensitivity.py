"""How much GVP-WM's first solve moves under perturbations far below the model's accuracy.

For the first Push-T T = 25 tasks (oracle video, tuned preset, shipped model, one thread), the first MPC step's
solution A* is computed three ways: eager; eager with the observed latent z_t moved by Gaussian noise of std eps
(1e-7 by default, under float32's resolution of the latent's scale); and with GVPWMConfig.compile, whose gradient
differs from the eager one only in rounding. If the perturbed and compiled solutions move about as far from the
eager one, the compiled planner is another draw of the same solve, as a run on another CPU is, and single
episodes of the two cannot be compared, only success rates over tasks and seeds.

    .venv/bin/python bench/solve_sensitivity.py            # writes results/bench/solve_sensitivity.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.eval.episode import make_problem
from gvpwm_ros.planning import gvpwm as gvpwm_module
from gvpwm_ros.planning.base import History
from gvpwm_ros.planning.factory import make_planner


def first_solve(planner, problem, obs, eps: float = 0.0) -> torch.Tensor:
    """A* of the first MPC step, with the observed latent moved by N(0, eps^2) noise (seeded) when eps > 0."""
    encode = gvpwm_module.encode_history

    def perturbed(*args, **kwargs):
        z, a = encode(*args, **kwargs)
        return z + eps * torch.randn(z.shape, generator=torch.Generator().manual_seed(1)), a

    planner.reset(problem)
    gvpwm_module.encode_history = perturbed if eps > 0 else encode
    try:
        planner.plan(History(obs["pixels"][None], obs["proprio"][None], np.zeros((0, 5, 2))), 0)
    finally:
        gvpwm_module.encode_history = encode
    return planner.solution["actions"].clone()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", type=int, default=5)
    parser.add_argument("--eps", type=float, default=1e-7)
    parser.add_argument("--out", type=Path, default=Path("results/bench/solve_sensitivity.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    tasks, _ = load_taskset("pusht", 25, verify=0)
    eager = make_planner("gvpwm", "pusht", 25, preset="tuned")
    compiled = make_planner("gvpwm", "pusht", 25, preset="tuned", overrides={"compile": True})
    rows = []
    for task in tasks[: args.tasks]:
        problem, obs = make_problem(task, "oracle", 64), task.make_env(64).observe()
        a_eager = first_solve(eager, problem, obs)
        row = {"task_id": task.task_id, "max_abs_action": float(a_eager.abs().max()),
               "eager_again": float((first_solve(eager, problem, obs) - a_eager).abs().max()),
               "latent_perturbed": float((first_solve(eager, problem, obs, args.eps) - a_eager).abs().max()),
               "compiled": float((first_solve(compiled, problem, obs) - a_eager).abs().max())}
        rows.append(row)
        print(f"{task.task_id}: |A*| <= {row['max_abs_action']:.2f}; max change of A*: eager again "
              f"{row['eager_again']:.1e}, z_t + {args.eps:g} noise {row['latent_perturbed']:.3f}, "
              f"compiled {row['compiled']:.3f}", flush=True)
    out = {"eps": args.eps, "compiled_in_use": compiled.compiled is not None, "threads": 1, "tasks": rows,
           "median": {k: float(np.median([r[k] for r in rows])) for k in ("latent_perturbed", "compiled")}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"median max change: perturbed latent {out['median']['latent_perturbed']:.3f}, compiled "
          f"{out['median']['compiled']:.3f}; wrote {args.out}")


if __name__ == "__main__":
    main()
