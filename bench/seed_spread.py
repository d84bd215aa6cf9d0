"""How often each task is solved over several runs of the same setting (planner seeds): which failures are the task's
and which the draw's.

A 50-task success rate mixes tasks a planner always fails with tasks it solves on some draws only. This counts, per
task, the runs that solved it, prints how many tasks were solved on k of the n runs, and, with --other, how often
a second method (e.g. UniPi, deterministic) solved the tasks of each count.

    .venv/bin/python bench/seed_spread.py results/eval/runs/pusht_T25_gvpwm_oracle_tuned.jsonl \
        results/eval/runs/pusht_T25_gvpwm_oracle_tuned_seed{1,2,3,4,5,6,7,8}.jsonl \
        --other results/eval/runs/pusht_T25_unipi_oracle.jsonl --out results/bench/seed_spread_T25_compiled.json
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path


def solved(path: str) -> dict[str, bool]:
    return {r["task_id"]: bool(r["success"]) for r in map(json.loads, Path(path).read_text().splitlines())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="eval run files (JSON lines) of one setting, one per seed")
    parser.add_argument("--other", help="a run of another method on the same tasks")
    parser.add_argument("--out", help="JSON file for the figures")
    args = parser.parse_args()
    runs = [solved(p) for p in args.runs]
    tasks = sorted(set.intersection(*(set(r) for r in runs)))
    if not tasks:
        raise SystemExit("the runs share no task")
    count = {t: sum(r[t] for r in runs) for t in tasks}
    other = solved(args.other) if args.other else None
    rows = []
    for k, n in sorted(Counter(count.values()).items()):
        row = {"solved_on": k, "runs": len(runs), "tasks": n}
        if other is not None:
            row["other_solves"] = sum(other.get(t, False) for t in tasks if count[t] == k)
        rows.append(row)
        print(f"solved on {k} of {len(runs)} runs: {n} tasks"
              + (f" (the other method solves {row['other_solves']} of them)" if other is not None else ""))
    mean = sum(count.values()) / (len(runs) * len(tasks))
    print(f"{len(tasks)} tasks, mean success {mean:.3f}")
    if args.out:
        Path(args.out).write_text(json.dumps({"runs": args.runs, "other": args.other, "tasks": len(tasks),
                                              "mean_success": mean, "by_count": rows, "per_task": count}, indent=1))


if __name__ == "__main__":
    main()
