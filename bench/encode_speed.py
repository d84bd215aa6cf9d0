"""Frames per second of the frozen encoder (the predictor's training latents, gvpwm train's stage 2) in float32 and
under bf16 autocast, on this CPU: whether `gvpwm train`'s bf16 pays here (TrainConfig.bf16, cpu_has_bf16).

    .venv/bin/python bench/encode_speed.py --data data/pusht_val --frames 512 --out results/bench/encode_speed.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.world_model.model import load_checkpoint
from gvpwm_ros.world_model.train import cpu_has_bf16, encode_frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default="data/pusht_val")
    parser.add_argument("--world-model", default="gvpwm_ros/checkpoints/pusht_wm.pt")
    parser.add_argument("--frames", type=int, default=512)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, _ = load_checkpoint(args.world_model)
    obs = next(load_dataset(args.data, with_obs=False).iter_obs())[: args.frames]  # the first shard's frames
    cpuinfo = Path("/proc/cpuinfo")
    names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
             if line.startswith("model name")] if cpuinfo.exists() else []
    result = {"cpu": names[0] if names else platform.processor() or platform.machine(),
              "cpu_has_bf16": cpu_has_bf16(), "threads": args.threads, "frames": len(obs)}
    for name, bf16 in (("float32", False), ("bf16_autocast", True)):
        encode_frames(model, obs[:128], bf16=bf16)  # warm-up
        t0 = time.perf_counter()
        encode_frames(model, obs, bf16=bf16)
        result[f"{name}_frames_per_s"] = round(len(obs) / (time.perf_counter() - t0), 1)
        print(f"{name}: {result[f'{name}_frames_per_s']} frames/s", flush=True)
    print(json.dumps(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
