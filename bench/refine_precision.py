"""bfloat16 rollouts (GVPWMConfig.refine_precision, CEMConfig.precision) on the shipped Push-T world model.

The refinement's 500 candidates rolled out 5 model steps, and CEM's 300 samples over its 5-step horizon, are the
planners' large-batch, compute-bound rollouts, and these CPUs have AMX and AVX512-BF16. In one process, call by
call (so a host whose speed drifts slows both precisions alike), on latents of real Push-T frames (the first
task's oracle video), this measures:
  - the time of one refinement rollout (C = 500, h = 5) and of one CEM iteration's rollout (300 x 5) in float32
    and in bfloat16;
  - how far the bfloat16 ranking of the refinement's candidates departs from float32's: the correlation of their
    costs, how often both pick the same winner, and the float32 rank and cost excess of bfloat16's pick;
and writes results/bench/refine_precision.json.

    .venv/bin/python bench/refine_precision.py              # about a minute on 2 cores
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from tqdm import tqdm

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.eval.episode import make_problem
from gvpwm_ros.eval.machine import cpu_jiffies, steal_share
from gvpwm_ros.planning.common import encode_frames, goal_cost, rollout, squash
from gvpwm_ros.planning.config import PRECISIONS
from gvpwm_ros.planning.factory import default_checkpoint, make_planner
from gvpwm_ros.planning.gvpwm import Subproblem


def solve_like(planner, z_video: torch.Tensor, n: int, seed: int) -> tuple[Subproblem, torch.Tensor, torch.Tensor]:
    """A subproblem with n steps left and a solution like a solve's: the video's latents as Z (plus noise), random
    bounded actions."""
    D, A, H = planner.world_model.latent_dim, planner.world_model.action_dim, planner.world_model.history
    g = torch.Generator().manual_seed(seed)
    T = len(z_video) - 1
    t = T - n
    z_full = torch.cat([z_video, torch.zeros(len(z_video), D - z_video.shape[1])], dim=1)
    z_hist = z_full[max(t - H + 1, 0) : t + 1]
    z_hist = torch.cat([z_hist[:1].expand(H - len(z_hist), -1), z_hist])
    sub = Subproblem(z_hist, torch.zeros(H - 1, A), z_video[t + 1 : T], z_video[T])
    Z = z_full[t + 1 :] + 0.01 * torch.randn(n, D, generator=g)
    return sub, Z, squash(0.5 * torch.randn(n, A, generator=g), planner.low, planner.high)


def timed_rollout(wm, sub: Subproblem, actions: torch.Tensor, precision: str) -> tuple[torch.Tensor, float]:
    t0 = time.perf_counter()
    z = rollout(wm, sub.z_hist, sub.a_hist, actions, precision)
    return z, (time.perf_counter() - t0) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=20, help="refinement problems (and CEM rollouts) timed")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (an eval worker uses 1)")
    parser.add_argument("--out", default="results/bench/refine_precision.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    planner = make_planner("gvpwm", "pusht", 25, preset="tuned")
    cfg, wm = planner.config, planner.world_model
    tasks, _ = load_taskset("pusht", 25, verify=0)
    z_video = encode_frames(wm, make_problem(tasks[0], "oracle", 64).video_plan, planner.device, planner.dtype)
    before = cpu_jiffies()
    results: dict = {"world_model": str(default_checkpoint("pusht")), "threads": args.threads,
                     "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                                 "torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability()}}

    # ---- the refinement: C candidates around A*, rolled out h steps, ranked against the plan's z*_{t+h}
    h, C = cfg.refine_horizon or 5, cfg.C
    g = torch.Generator().manual_seed(0)
    agree, ranks, excess, corr, times = 0, [], [], [], {p: [] for p in PRECISIONS}
    with torch.no_grad():
        for s in tqdm(range(args.states), desc="refinement"):
            t = s % (len(z_video) - h - 1)
            sub, Z, actions = solve_like(planner, z_video, len(z_video) - 1 - t, seed=100 + s)
            head = actions[:h]
            noise = torch.randn((C - 1, *head.shape), generator=g)
            heads = torch.cat([head[None], (head + math.sqrt(cfg.sigma2) * noise).clamp(planner.low, planner.high)])
            costs = {}
            for precision in PRECISIONS:
                z, ms = timed_rollout(wm, sub, heads, precision)
                times[precision].append(ms)
                costs[precision] = goal_cost(z[:, -1, : wm.visual_dim], Z[h - 1, : wm.visual_dim])
            full, half = costs["float32"], costs["bfloat16"]
            pick = int(half.argmin())
            agree += pick == int(full.argmin())
            ranks.append(int((full < full[pick]).sum()))  # 0: bfloat16's pick is float32's best too
            excess.append(float((full[pick] - full.min()) / (full.median() - full.min())))
            corr.append(float(torch.corrcoef(torch.stack([full, half]))[0, 1]))
    med = {k: statistics.median(v[1:]) for k, v in times.items()}  # each precision's first call warms up
    results["refinement"] = {"C": C, "h": h, "ms_median": med, "ms_calls": times,
                             "speedup": med["float32"] / med["bfloat16"], "states": args.states,
                             "same_winner": agree / args.states, "float32_rank_of_bf16_pick": ranks,
                             "cost_excess_of_bf16_pick": excess,
                             "cost_correlation_min": min(corr), "cost_correlation_median": statistics.median(corr)}
    print(f"refinement C={C} h={h}: float32 {med['float32']:.1f} ms, bfloat16 {med['bfloat16']:.1f} ms "
          f"({med['float32'] / med['bfloat16']:.2f}x); same winner {agree}/{args.states}, float32 rank of the "
          f"bfloat16 pick median {statistics.median(ranks)} max {max(ranks)}, cost correlation min {min(corr):.5f}",
          flush=True)

    # ---- CEM: one iteration's 300 samples over its 5-step horizon
    cem = {p: [] for p in PRECISIONS}
    with torch.no_grad():
        sub, _, _ = solve_like(planner, z_video, 25, seed=0)
        samples = torch.randn((300, 5, wm.action_dim), generator=g).clamp(planner.low, planner.high)
        for _ in tqdm(range(args.states), desc="cem"):
            for precision in PRECISIONS:
                cem[precision].append(timed_rollout(wm, sub, samples, precision)[1])
    med = {k: statistics.median(v[1:]) for k, v in cem.items()}
    results["cem"] = {"samples": 300, "horizon": 5, "ms_median": med, "ms_calls": cem,
                      "speedup": med["float32"] / med["bfloat16"]}
    print(f"CEM iteration rollout 300 x 5: float32 {med['float32']:.1f} ms, bfloat16 {med['bfloat16']:.1f} ms "
          f"({med['float32'] / med['bfloat16']:.2f}x)", flush=True)

    results["steal_share"] = steal_share(before, cpu_jiffies())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"steal {results['steal_share']}; wrote {out}")


if __name__ == "__main__":
    main()
