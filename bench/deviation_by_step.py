"""When does a Push-T episode go wrong? The block's distance from the expert's path at every model step.

The oracle video is the expert's own trajectory, which ends at the goal, so an episode that follows it succeeds.
This replays each episode of evaluation runs (the executed actions are in their JSONL records) and the task's
expert actions in the simulator, and reports the block's distance (env units) from the expert's block at each model
step, as medians over the failed and over the solved episodes, and per failure the step from which the block stays
off the path by more than --off units ("late" when that is in the last --late steps). A failure that tracks the
video to the end and then loses the block is made in the last MPC steps; one that leaves the path early is not.

    .venv/bin/python bench/deviation_by_step.py results/eval/runs/pusht_T25_gvpwm_oracle_tuned_compiled*.jsonl \
        --out results/bench/deviation_by_step_T25.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gvpwm_ros.data.planner_rollouts import replay_episode
from gvpwm_ros.data.tasks import Task, load_taskset


def block_path(task: Task, actions: np.ndarray) -> np.ndarray:
    """(T + 1, 2) the block's position at every model step of executing `actions` from the task's start."""
    states = replay_episode(task, np.asarray(actions, np.float64), resolution=16)["state"]
    return states[:: task.frameskip, 2:4]


def leaves_path(deviation: np.ndarray, off: float) -> int:
    """The first model step from which the block stays more than `off` units off the expert's path (T + 1: never)."""
    within = np.flatnonzero(deviation <= off)
    return int(within[-1]) + 1 if len(within) else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="evaluation runs' JSONL files (Push-T, oracle video)")
    parser.add_argument("--off", type=float, default=10.0, help="units off the expert's block path that count as off")
    parser.add_argument("--late", type=int, default=5, help="a failure leaving the path in the last LATE steps is late")
    parser.add_argument("--out", help="JSON file for the figures")
    args = parser.parse_args()
    records = [json.loads(line) for run in args.runs for line in Path(run).read_text().splitlines() if line.strip()]
    if not records or any(r["env"] != "pusht" or r["source"] != "oracle" for r in records):
        raise SystemExit("expected Push-T episode records with the oracle video")
    horizons = {int(r["horizon"]) for r in records}
    if len(horizons) != 1:
        raise SystemExit(f"runs of one horizon at a time, got {sorted(horizons)}")
    T = horizons.pop()
    tasks = {t.task_id: t for t in load_taskset("pusht", T, verify=0)[0]}
    expert: dict[str, np.ndarray] = {}
    deviations: dict[bool, list[np.ndarray]] = {True: [], False: []}
    failures = []
    for r in records:
        task = tasks[r["task_id"]]
        if task.task_id not in expert:
            expert[task.task_id] = block_path(task, task.actions)
        d = np.linalg.norm(block_path(task, r["actions"]) - expert[task.task_id], axis=1)
        deviations[r["success"]].append(d)
        if not r["success"]:
            failures.append({"task_id": r["task_id"], "tag": r.get("tag"), "position_error": r["position_error"],
                             "leaves_path_at": leaves_path(d, args.off), "deviation": np.round(d, 1).tolist()})
    median = {("solved" if ok else "failed"): np.median(np.stack(v), axis=0).round(1).tolist()
              for ok, v in deviations.items() if v}
    late = [f for f in failures if f["leaves_path_at"] > T - args.late]
    summary = {"horizon": T, "episodes": len(records), "failures": len(failures), "late_failures": len(late),
               "off": args.off, "late": args.late, "median_deviation_by_step": median}
    for name, row in median.items():
        print(f"{name:>6} median block deviation by step: {' '.join(f'{x:.0f}' for x in row)}")
    print(f"{len(failures)} failures of {len(records)} episodes; {len(late)} leave the expert's path (> {args.off} "
          f"units, for good) only in the last {args.late} of {T} steps")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"runs": args.runs, "summary": summary, "failures": failures}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
