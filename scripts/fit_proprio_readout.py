#!/usr/bin/env python3
"""Add the proprio readout (WorldModel.proprio_position) to a checkpoint trained before `gvpwm train` fitted it.

    .venv/bin/python scripts/fit_proprio_readout.py runs/pusht_v2/model.pt --data data/pusht_train

Encodes every 10th frame of the dataset with the frozen encoder and fits the linear readout from the visual latent
to the latent's proprio position (least squares); writes the checkpoint back in place. Encoder and predictor are
untouched, so the checkpoint's wm-eval figures stay valid.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.world_model.model import load_checkpoint
from gvpwm_ros.world_model.train import Logger, add_proprio_readout, cpu_has_bf16, latent_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--data", required=True, help="the checkpoint's training dataset")
    parser.add_argument("--every", type=int, default=10, help="encode every N-th frame (default 10)")
    args = parser.parse_args()
    model, _ = load_checkpoint(args.checkpoint)
    data = load_dataset(args.data, with_obs=False)
    table = latent_table(model, data, "encode", bf16=cpu_has_bf16(), frames=np.arange(0, data.num_frames, args.every))
    log = Logger(args.checkpoint.parent / "log.jsonl")
    add_proprio_readout(args.checkpoint, torch.from_numpy(table), log)
    model, _ = load_checkpoint(args.checkpoint)
    print(f"{args.checkpoint}: proprio readout of {model.readout_dim} entries fitted; see {log.path}")


if __name__ == "__main__":
    main()
