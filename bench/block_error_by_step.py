"""The block's pose error of open-loop predictions, step by step, on held-out episodes' windows where the block moves:
the world-model figure that decides the end of a Push-T episode (sessions 22 and 23).

For windows every 10 env steps of the val episodes (history 3 at the model's frame skip, then 5 model steps of the
recorded actions), the pose probe reads the block from: the model's open-loop rollout ("pred"), its one-step
predictions from the true history at each step ("one_step"), and the true frames' encodings ("encoded", the floor
the encoder and probe set). Medians over the windows whose block moved more than 5 units over the 5 steps.

    .venv/bin/python bench/block_error_by_step.py --data data/pusht_val \
        --models pusht_wm,pusht_wm_v4,pusht_wm_h256,pusht_wm_v4_blur,pusht_wm_v3,pusht_wm_dagger1_pose2 \
        --out results/bench/block_error_by_step_val.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.planning.factory import checkpoint_path
from gvpwm_ros.world_model.evaluate import load_probe, pose_errors
from gvpwm_ros.world_model.model import load_checkpoint


def probe_for(checkpoint: Path) -> Path:
    """The probe of the checkpoint's encoder, as its manifest (<name>.json) names it; pusht_probe without one."""
    manifest = checkpoint.with_suffix(".json")
    name = json.loads(manifest.read_text()).get("probe") if manifest.exists() else None
    return checkpoint_path(Path(name).stem if name else "pusht_probe")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default="data/pusht_val")
    parser.add_argument("--models", default="pusht_wm", help="comma list of checkpoint paths or shipped names")
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--out")
    args = parser.parse_args()
    torch.set_num_threads(2)
    data = load_dataset(args.data)
    k, H, R = 5, 3, args.steps
    starts = np.array([t for s0, n in zip(data.episode_start, data.episode_length)
                       for t in range(s0, s0 + n - k * (H + R - 1) - 1, 10)])
    frames = starts[:, None] + k * np.arange(H + R)[None]
    truth = data.state[frames[:, H:]]
    moved = np.linalg.norm(truth[:, -1, 2:4] - data.state[frames[:, H - 1], 2:4], axis=-1) > 5
    result = {"data": args.data, "windows": len(starts), "moved": int(moved.sum()), "models": {}}
    for name in args.models.split(","):
        model, _ = load_checkpoint(checkpoint_path(name))
        probe_path = probe_for(checkpoint_path(name))
        probe = load_probe(probe_path)
        V = model.visual_dim
        with torch.no_grad():
            flat = frames.reshape(-1)
            z = torch.cat([model.encode(torch.from_numpy(data.obs[flat[i: i + 1024]]),
                                        torch.from_numpy(data.proprio[flat[i: i + 1024]]))
                           for i in range(0, len(flat), 1024)]).reshape(len(starts), H + R, -1)
            steps = starts[:, None] + np.arange((H + R - 1) * k)[None]
            a = model.normalize_actions(torch.from_numpy(data.action[steps].reshape(len(starts), H + R - 1, k, 2)))
            latents = {"pred": model.rollout(z[:, :H], a[:, : H - 1], a[:, H - 1:]),
                       "one_step": torch.stack([model.predict(z[:, i: i + H], a[:, i: i + H]) for i in range(R)], 1),
                       "encoded": z[:, H:]}
        row = {}
        for kind, lat in latents.items():
            with torch.no_grad():
                pose = probe(lat[..., :V].reshape(-1, V)).numpy().reshape(len(starts), R, -1)
            err = pose_errors("pusht", pose, truth)
            row[kind] = {m: np.round(np.median(err[m][moved], axis=0), 2).tolist()
                         for m in ("block_position", "block_angle_deg", "agent_position")}
        row["probe"] = probe_path.name
        result["models"][name] = row
        print(name, "block units by step: pred", row["pred"]["block_position"], "one-step",
              row["one_step"]["block_position"], "encoded", row["encoded"]["block_position"], "| deg pred",
              row["pred"]["block_angle_deg"], "| agent pred", row["pred"]["agent_position"], flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
