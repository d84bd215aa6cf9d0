#!/usr/bin/env python3
"""Data-collection speed: env steps per second of one worker, per env and episode kind, rendering at 64 x 64.

    .venv/bin/python bench/collect_speed.py            # writes results/bench/collect_speed.json
    .venv/bin/python bench/collect_speed.py --seconds 2 --out /tmp/collect_speed.json

Run it on an idle machine: `gvpwm data collect` runs one such worker per process (default 2).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from gvpwm_ros.data.collect import rollout_episode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=8.0, help="time per env and episode kind (default 8)")
    parser.add_argument("--out", type=Path, default=Path("results/bench/collect_speed.json"),
                        help="(default %(default)s)")
    args = parser.parse_args()
    out = {"load_avg_before": os.getloadavg(), "resolution": 64, "runs": {}}
    for env, steps in (("pusht", 400), ("wall", 120)):
        for kind, fraction in (("expert", 1.0), ("exploration", 0.0)):
            t0, n, seed = time.perf_counter(), 0, 9_000_000
            while time.perf_counter() - t0 < args.seconds:
                ep = rollout_episode(env, seed, steps, fraction, 64)
                n += len(ep["action"]) - 1
                seed += 1
            rate = n / (time.perf_counter() - t0)
            out["runs"][f"{env}/{kind}"] = {"env_steps": n, "env_steps_per_s": round(rate, 1)}
            print(f"{env:5s} {kind:11s} {rate:8.0f} env steps/s (one worker)")
    frame = 64 * 64 * 3
    out["bytes_per_env_step"] = {"pusht": frame + 4 * 4 + 7 * 8 + 2 * 4, "wall": frame + 2 * 4 + 2 * 8 + 2 * 4}
    path = args.out
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
