"""Does closing the loop faster at the end of a Push-T episode help? Re-rank the refinement after every m env steps.

GVP-WM executes one model step (frameskip = 5 env steps) per MPC step, and the last five model steps decide most
T=25 failures (session 21): the block is lost there by pushes the model mispredicts. Running more of the plan open
loop is worse (commit_final: 0.59 against 0.75). This bench tries the other direction. In the last --E model steps,
after every --m env steps (off the model-step grid), it re-runs the sampling refinement alone from the real history
at that instant. That history is the frames at j - 10, j - 5 and j env steps, with the executed actions between them
(the predictor is time-invariant, so an off-grid window is as valid an input as an on-grid one). The candidates are
the current plan's remaining actions, cut into chunks from now on, with the last, partial chunk padded with raw
zero actions. They are drawn from N(plan, sigma2) as the refinement's are, and ranked by the terminal goal cost.
The full solve (ALM and refinement) runs as usual at every grid step. With --E 0 the episodes are the preset's own,
bit for bit (checked against run `compiled`: the same final errors).

Two processes split the tasks (2 cores):

    .venv/bin/python bench/substep_refine.py --tasks $(seq -s, 0 24) --E 5 --m 1 --out A.jsonl &
    .venv/bin/python bench/substep_refine.py --tasks $(seq -s, 25 49) --E 5 --m 1 --out B.jsonl
    .venv/bin/python bench/substep_refine.py --compare A.jsonl B.jsonl [--baseline TAG]

--compare pairs the episodes with an eval run of the same planner seed (`--baseline TAG` names the run
results/eval/runs/pusht_T25_gvpwm_oracle_tuned_TAG.jsonl) and prints the paired counts and the sign test.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.eval.episode import make_problem
from gvpwm_ros.eval.stats import sign_test_p
from gvpwm_ros.planning.base import History
from gvpwm_ros.planning.common import encode_history
from gvpwm_ros.planning.factory import make_planner
from gvpwm_ros.planning.gvpwm import Subproblem

RUNS = Path("results/eval/runs")


def history_at(j: int, pixels: list, proprio: list, actions: list, k: int) -> History:
    """The real window ending at env step j: frames j - 2k, j - k, j (those that exist) and the chunks between."""
    idx = [i for i in (j - 2 * k, j - k, j) if i >= 0]
    chunks = [np.stack(actions[i: i + k]) for i in idx[:-1]]
    return History(np.stack([pixels[i] for i in idx]), np.stack([proprio[i] for i in idx]),
                   np.stack(chunks) if chunks else np.zeros((0, k, 2)))


def run_task(planner, task, index: int, args: argparse.Namespace) -> dict:
    wm, k = planner.world_model, planner.world_model.frameskip
    env = task.make_env(64)
    planner.reset(make_problem(task, "oracle", 64))
    gen = torch.Generator().manual_seed(1000 + args.seed * 100 + index)
    obs = env.observe()
    pixels, proprio, actions = [obs["pixels"]], [obs["proprio"]], []  # every env step
    T, L = task.horizon, task.horizon * k
    seq, j, info, plan_s, substeps = None, 0, {}, 0.0, 0
    while j < L:
        t0 = time.perf_counter()
        if j % k == 0:  # on the grid: the planner's own solve and refinement
            step = j // k
            result = planner.plan(history_at(j, pixels, proprio, actions, k), step)
            with torch.no_grad():
                seq = wm.denormalize_actions(planner.executed[step:]).reshape(-1, 2).cpu().numpy()
            seq[:k] = result.actions
        else:  # off the grid (only in the last E model steps): the refinement alone, from the real state
            r = L - j
            n = math.ceil(r / k)
            padded = np.zeros((n * k, 2))
            padded[:r] = seq[:r]
            z_hist, a_hist = encode_history(wm, history_at(j, pixels, proprio, actions, k), planner.device,
                                            planner.dtype)
            sub = Subproblem(z_hist, a_hist, planner.video_targets[:1].clone(), planner.z_goal)
            with torch.no_grad():
                head = wm.normalize_actions(torch.from_numpy(padded.reshape(n, k, 2)).float()).to(planner.dtype)
                noise = torch.randn((args.C - 1, *head.shape), generator=gen).to(planner.dtype)
                heads = torch.cat([head[None],
                                   (head + math.sqrt(args.sigma2) * noise).clamp(planner.low, planner.high)])
                costs = planner._candidate_costs(wm, sub, heads, planner.z_goal)
                seq = wm.denormalize_actions(heads[int(costs.argmin())]).reshape(-1, 2).cpu().numpy()[:r]
            substeps += 1
        plan_s += time.perf_counter() - t0
        near_end = T - (j // k) <= args.E
        m = min(args.m if near_end else k, k - j % k)  # never past the next grid point
        for a in seq[:m]:
            obs, _, _, _, info = env.step(a)
            pixels.append(obs["pixels"])
            proprio.append(obs["proprio"])
            actions.append(np.asarray(a))
        seq, j = seq[m:], j + m
    return {"task": index, "task_id": task.task_id, "seed": args.seed, "E": args.E, "m": args.m,
            "sigma2": args.sigma2, "success": bool(info["success"]), "position_error": float(info["position_error"]),
            "plan_s": plan_s, "substeps": substeps}


def compare(files: list[str], baseline: str) -> None:
    records = [json.loads(line) for f in files for line in open(f)]
    base = {json.loads(line)["task_id"]: json.loads(line)["success"]
            for line in open(RUNS / ("pusht_T25_gvpwm_oracle_tuned" + (f"_{baseline}" if baseline else "") + ".jsonl"))}
    wins = sum(r["success"] and not base[r["task_id"]] for r in records)
    losses = sum(base[r["task_id"]] and not r["success"] for r in records)
    print(f"{len(records)} episodes: {sum(r['success'] for r in records)} solved against "
          f"{sum(base[r['task_id']] for r in records)} in run {baseline}; {wins} won, {losses} lost, "
          f"sign test p = {sign_test_p(wins, losses):.3f}; {np.mean([r['plan_s'] for r in records]):.2f} s per episode")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", default="0", help="task indices in the shipped Push-T T=25 task set")
    parser.add_argument("--seed", type=int, default=0, help="the planner's seed (and the bench's draws)")
    parser.add_argument("--E", type=int, default=5, help="re-rank off the grid in the last E model steps")
    parser.add_argument("--m", type=int, default=1, help="env steps between re-rankings there")
    parser.add_argument("--sigma2", type=float, default=0.3, help="the off-grid draws' variance (normalised)")
    parser.add_argument("--C", type=int, default=500, help="candidates per off-grid re-ranking")
    parser.add_argument("--out", help="JSON lines, one record per episode")
    parser.add_argument("--compare", nargs="+", help="record files to pair with --baseline instead of running")
    parser.add_argument("--baseline", default="", help="eval run tag to pair with (same planner seed; default: "
                        "the untagged run, compiled since session 29 retagged the runs)")
    args = parser.parse_args()
    if args.compare:
        compare(args.compare, args.baseline)
        return
    if not args.out:
        parser.error("--out is required when running")
    torch.set_num_threads(1)
    tasks, _ = load_taskset("pusht", 25, verify=0)
    planner = make_planner("gvpwm", "pusht", 25, preset="tuned", overrides={"compile": True, "seed": args.seed})
    with open(args.out, "w") as out:
        for index in (int(x) for x in args.tasks.split(",")):
            record = run_task(planner, tasks[index], index, args)
            out.write(json.dumps(record) + "\n")
            out.flush()
            print(record, flush=True)


if __name__ == "__main__":
    main()
