"""Episodes per minute on this host: the local process pool against Ray (a local instance), the same run.

One setting (default: UniPi on Push-T T=25 oracle, the shipped models, the first N validation tasks) is run from
scratch with each backend and the same number of workers, timed end to end (start-up included: the pool's spawn,
Ray's start and its actors' planner builds) and over the episodes alone. Ray's overhead is the difference. Writes
results/bench/eval_backends.json; load averages go in too (on a shared host the numbers are upper bounds).

    .venv/bin/python bench/eval_backends.py [--method unipi] [--n 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from gvpwm_ros.eval.ray_backend import RayOptions, connect
from gvpwm_ros.eval.runner import EvalSpec, load_records, run_eval


def timed(spec: EvalSpec, backend: str, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        path = run_eval(spec, Path(out), workers=workers, progress=False, backend=backend)
        seconds = time.perf_counter() - t0
        records = load_records(path)
    plan = sum(r["plan_s"] for r in records)
    return {"episodes": len(records), "seconds": round(seconds, 2), "episodes_per_min": round(60 * len(records) / seconds, 2),
            "successes": sum(r["success"] for r in records), "plan_s_total": round(plan, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="unipi", choices=("gvpwm", "unipi"))
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/bench/eval_backends.json"))
    args = parser.parse_args()
    spec = EvalSpec(env="pusht", horizon=25, method=args.method, source="oracle", n=args.n)
    load_before = os.getloadavg()
    local = timed(spec, "local", args.workers)
    t0 = time.perf_counter()
    connect(RayOptions(), num_cpus=args.workers)
    ray_start = time.perf_counter() - t0
    on_ray = timed(spec, "ray", args.workers)
    result = {"setting": spec.name, "workers": args.workers, "local": local, "ray": on_ray,
              "ray_start_s": round(ray_start, 2),
              "ray_overhead_s": round(on_ray["seconds"] + ray_start - local["seconds"], 2),
              "ray_over_local": round((on_ray["seconds"] + ray_start) / local["seconds"], 3),
              "same_successes": local["successes"] == on_ray["successes"],
              "load_avg_before": load_before, "load_avg_after": os.getloadavg(), "cpus": os.cpu_count()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
