"""How far does each video source move the encoded plan from the feasible one? Blur and corruptions, in pose units.

GVP-WM never sees a video source's pixels, only E_phi of its frames: the plan it grounds is the sequence of encoded
video latents. This bench encodes the aligned plan of every source for the first N tasks of a set and reads the
pose back with the shipped probe (the MLP `gvpwm wm-eval` fits on frozen train-split latents), against the expert
states the oracle frames show. It reports, over the interior frames (the first and last are the start observation
and goal, kept sharp by every source):
  - the probe's agent and block position errors (units) and block angle error (degrees), median and p90;
  - the visual latent MSE to the oracle's latent of the same frame, and that MSE in units of one model step of
    oracle motion (the mean MSE between consecutive oracle latents): how many steps of motion the source's shift
    amounts to in the space the planner's video loss measures.
The oracle row is the probe's own error, the floor of the other rows. The corruptions edit the states they render,
so their rows mix the intended edit with the encoder's error; the blur rows are the encoder's error alone (the
blurred frames show the expert's motion).

    python bench/video_latent_error.py --tasks 50 --out results/bench/video_latent_error.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.world_model.evaluate import load_probe, pose_errors
from gvpwm_ros.world_model.model import load_checkpoint
from gvpwm_ros.video.sources import SOURCES, make_video_plan

CHECKPOINTS = Path(__file__).resolve().parents[1] / "gvpwm_ros" / "checkpoints"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="pusht", choices=("pusht", "wall"))
    parser.add_argument("--horizon", type=int, default=25)
    parser.add_argument("--tasks", type=int, default=50, help="first N tasks of the set")
    parser.add_argument("--sources", nargs="+", default=None, help="default: every source of the env")
    parser.add_argument("--world-model", default=None, help="default: the shipped checkpoint of the env")
    parser.add_argument("--probe", default=None, help="default: the shipped probe of the env")
    parser.add_argument("--out", help="JSON file for the figures")
    args = parser.parse_args()
    torch.set_num_threads(1)
    wm_path = Path(args.world_model or CHECKPOINTS / f"{args.env}_wm.pt")
    wm, _ = load_checkpoint(wm_path)
    wm.eval()
    probe = load_probe(Path(args.probe or CHECKPOINTS / f"{args.env}_probe.pt"))
    tasks = load_taskset(args.env, args.horizon, verify=0)[0][: args.tasks]
    sources = args.sources or [s for s, spec in SOURCES.items() if args.env in spec.envs]

    per_source: dict[str, dict[str, list]] = {s: {"pose": [], "mse": []} for s in sources}
    step_mse, true_states = [], []
    with torch.no_grad():
        for task in tqdm(tasks, desc="tasks"):
            k = task.frameskip
            states = task.replay(64)[1][::k][1:-1]  # the interior model-step frames' expert states
            true_states.append(states)
            oracle = wm.encode_visual(torch.from_numpy(make_video_plan(task, "oracle", 64, k).frames))
            step_mse.append(float((oracle[1:] - oracle[:-1]).pow(2).mean()))
            for source in sources:
                z = oracle if source == "oracle" else \
                    wm.encode_visual(torch.from_numpy(make_video_plan(task, source, 64, k).frames))
                per_source[source]["pose"].append(probe(z[1:-1]).numpy())
                per_source[source]["mse"].append(float((z[1:-1] - oracle[1:-1]).pow(2).mean()))
    states = np.concatenate(true_states)
    step = float(np.mean(step_mse))
    rows = []
    for source in sources:
        errors = pose_errors(args.env, np.concatenate(per_source[source]["pose"]), states)
        mse = float(np.mean(per_source[source]["mse"]))
        row = {"source": source, "latent_mse_to_oracle": round(mse, 5), "in_model_steps": round(mse / step, 2)}
        for name, v in errors.items():
            row[f"{name}_median"] = round(float(np.median(v)), 2)
            row[f"{name}_p90"] = round(float(np.percentile(v, 90)), 2)
        rows.append(row)
        print("  ".join(f"{key} {val}" for key, val in row.items()), flush=True)
    print(f"one model step of oracle motion: latent MSE {step:.5f}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({
            "env": args.env, "horizon": args.horizon, "tasks": [t.task_id for t in tasks],
            "world_model": str(wm_path), "one_step_latent_mse": round(step, 5), "rows": rows}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
