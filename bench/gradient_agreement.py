#!/usr/bin/env python3
"""How far the solver's two L_rho gradients are from autograd of the reference L_rho, on a real episode.

GVP-WM has two gradient paths: the eager hot path (planning.gvpwm.lagrangian_gradient: closed-form cost gradients,
autograd through the predictor only) and the compiled one (GVPWMConfig.compile: torch.compile of torch.func.grad of
augmented_lagrangian_terms). The tests check both on small models; this runs one Push-T (or Wall) episode on the
shipped world model with the eager gradient and, at every Adam step, also evaluates the compiled gradient and
autograd of the reference function on the same point (in float32, and in float64 on a float64 copy of the model),
and reports the relative errors per penalty level rho:

    .venv/bin/python bench/gradient_agreement.py --env pusht --horizon 25 --task 0 \
        --out results/bench/gradient_agreement.json

Why: over planner seeds 0 to 6 the compiled planner solved more Push-T tasks than the eager one (results/eval/
COMMANDS.md, session 27). A wrong eager gradient would explain that; this measures whether it is wrong.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import platform
from pathlib import Path

import numpy as np
import torch

import gvpwm_ros.planning.gvpwm as gvpwm
from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.eval.episode import run_episode
from gvpwm_ros.planning.factory import make_planner


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="pusht", choices=("pusht", "wall"))
    p.add_argument("--horizon", type=int, default=25)
    p.add_argument("--task", type=int, default=0, help="index into the task set")
    p.add_argument("--preset", default="tuned")
    p.add_argument("--world-model", default=None, help="checkpoint (default: shipped)")
    p.add_argument("--out", type=Path, default=None, help="JSON file for the figures")
    args = p.parse_args()
    torch.set_num_threads(1)

    tasks, _ = load_taskset(args.env, args.horizon, verify=0)
    planner = make_planner("gvpwm", args.env, args.horizon, world_model=args.world_model, preset=args.preset,
                           overrides={"compile": True})
    if planner.compiled is None:
        raise SystemExit("torch.compile failed here (see the warning above): nothing to compare")
    compiled, planner.compiled = planner.compiled, None  # plan with the eager gradient; compare the other two
    eager = gvpwm.lagrangian_gradient
    # The float64 reference (which float32 path is nearer it?): a planner on a float64 copy of the model, whose
    # action bounds and actions_of are float64 too; never solved with, only its action map is used.
    planner64 = gvpwm.GVPWMPlanner(copy.deepcopy(planner.world_model).double(),
                                   dataclasses.replace(planner.config, compile=False))
    rows: list[tuple[float, ...]] = []

    def reference(of: gvpwm.GVPWMPlanner, sub, x, lam, rho):
        n, D = lam.shape
        dtype = of.dtype
        sub = gvpwm.Subproblem(*(t.to(dtype) for t in (sub.z_hist, sub.a_hist, sub.video_target, sub.z_goal)))
        xr = x.detach().to(dtype).clone().requires_grad_(True)
        L = gvpwm.augmented_lagrangian_terms(of.world_model, of.config, sub, xr[: n * D].view(n, D),
                                             of.actions_of(xr[n * D :].view(n, -1)), lam.to(dtype), rho)["lagrangian"]
        return torch.autograd.grad(L, xr)[0]

    def probe(wm, cfg, sub, Z, actions, lam, rho, x):
        got = eager(wm, cfg, sub, Z, actions, lam, rho, x)
        ref = reference(planner, sub, x, lam, rho)
        ref64 = reference(planner64, sub, x, lam, rho)
        comp = compiled(sub, x, lam, rho)
        err = lambda a, b: float((a.double() - b).norm() / b.norm())  # noqa: E731
        rows.append((float(rho), err(got, ref.double()), err(comp, ref.double()), err(got, ref64), err(comp, ref64),
                     err(ref, ref64)))
        return got

    gvpwm.lagrangian_gradient = probe
    try:
        record = run_episode(tasks[args.task], planner, "oracle", 64, method="gvpwm")
    finally:
        gvpwm.lagrangian_gradient = eager
    table = np.array(rows)
    by_rho = []
    print(f"{len(rows)} gradients on {tasks[args.task].task_id} (success {record['success']}); relative error "
          "against autograd of the reference L_rho, median / max:")
    for rho in sorted(set(table[:, 0])):
        sel = table[table[:, 0] == rho]
        row = {"rho": rho, "gradients": len(sel)}
        for i, name in enumerate(("eager", "compiled", "eager_vs_float64", "compiled_vs_float64",
                                  "float32_reference_vs_float64"), start=1):
            row[f"{name}_median"], row[f"{name}_max"] = float(np.median(sel[:, i])), float(sel[:, i].max())
        by_rho.append(row)
        print(f"  rho {rho:9.1f}: eager {row['eager_median']:.1e} / {row['eager_max']:.1e}   "
              f"compiled {row['compiled_median']:.1e} / {row['compiled_max']:.1e}   against float64: eager "
              f"{row['eager_vs_float64_median']:.1e}, compiled {row['compiled_vs_float64_median']:.1e}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"env": args.env, "horizon": args.horizon, "task": tasks[args.task].task_id,
                                        "preset": args.preset, "world_model": args.world_model or "shipped",
                                        "success": record["success"], "by_rho": by_rho,
                                        "machine": platform.processor() or platform.machine(),
                                        "torch": torch.__version__}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
