"""How exactly does an appearance-robust Push-T model read frames in other cameras' looks? Latent MSE, by look.

The planner sees a frame only through E_phi, so a model that reads another camera well puts that camera's frame
where the own-look frame of the same state encodes with the shipped encoder (`pusht_wm.pt`'s, the latent space the
predictor was trained in). This bench draws sharp frames of the validation episodes' stored states in each named
look, and in a bank of random looks from the training distribution (`training_look`, drawn with a seed no training
run uses), and reports the MSE of each model's latent to that target. Every look's goal region, if it draws one,
sits where a task puts it: where the block is 0 to 80 steps later in the same episode. The bank is split by what
a look draws (filled goal region, goal outline, agent outline, camera blur and noise, background brightness), to
say what a model still reads badly. Choices are made on the validation looks (`VALIDATION_LOOKS`) and the bank;
`--looks lab night` adds the held-out looks, for reporting only.

    python bench/look_latent_error.py --models pusht_wm_anylook RUN/model.pt --out results/bench/look_latent_error.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gvpwm_ros.envs.pusht_looks import VALIDATION_LOOKS, Look, get_look, training_look
from gvpwm_ros.planning.factory import resolve_checkpoint
from gvpwm_ros.world_model.blur_robust import FrameWindows
from gvpwm_ros.world_model.model import load_checkpoint

BANK_SEED = 12345  # training runs draw their looks from seeds 0, 1, 2, ...


def _luminance(rgb: tuple[int, int, int]) -> float:
    return 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]


FEATURES = {
    "filled goal region": lambda look: look.goal is not None and look.goal_filled,
    "goal outline": lambda look: look.goal is not None and not look.goal_filled,
    "no goal region": lambda look: look.goal is None,
    "agent outline": lambda look: look.agent_outline is not None,
    "camera blur": lambda look: look.blur_sigma > 0,
    "camera noise": lambda look: look.noise_std > 0,
    "dark background (luminance < 100)": lambda look: _luminance(look.background) < 100,
}


@torch.no_grad()
def errors(models: dict, target: torch.nn.Module, windows: FrameWindows, look: Look, frames: int,
           seed: int) -> dict[str, float]:
    """Latent MSE of each model's reading of `frames` validation frames drawn in `look` (the same frames for all)."""
    x, centres = windows.sample(np.random.default_rng(seed), frames, 1, 0.0, k=1, look=look, future_goal_fraction=1.0)
    z = target.encode_visual(torch.from_numpy(windows.obs[centres]))
    return {name: float((model.encode_visual(torch.from_numpy(x)) - z).pow(2).mean()) for name, model in models.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--models", nargs="+", required=True, help="world models: shipped names or .pt paths")
    p.add_argument("--reference", default="pusht_wm", help="the model whose own-look latent is the target")
    p.add_argument("--val", default="data/pusht_val", help="validation dataset (`gvpwm data collect --split val`)")
    p.add_argument("--looks", nargs="*", default=list(VALIDATION_LOOKS), help="named looks (default: validation)")
    p.add_argument("--bank", type=int, default=200, help="random training-distribution looks (default 200)")
    p.add_argument("--frames", type=int, default=256, help="frames per named look (default 256)")
    p.add_argument("--bank-frames", type=int, default=16, help="frames per bank look (default 16)")
    p.add_argument("--out", required=True, help="JSON file for the figures")
    args = p.parse_args()
    torch.set_num_threads(2)
    target, _ = load_checkpoint(resolve_checkpoint(args.reference))
    models = {name: load_checkpoint(resolve_checkpoint(name))[0].eval() for name in args.models}
    windows = FrameWindows([args.val], 50, "pusht")
    out: dict = {"command": "python bench/" + Path(__file__).name + " " + " ".join(
                     f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
                     for k, v in vars(args).items()),
                 "looks": {}, "bank": {}}
    for i, name in enumerate(args.looks):
        out["looks"][name] = errors(models, target, windows, get_look(name), args.frames, BANK_SEED + 1 + i)
    rng = np.random.default_rng(BANK_SEED)
    bank = []
    for j in tqdm(range(args.bank), desc="random looks", unit="look"):
        look = training_look(rng)
        bank.append((look, errors(models, target, windows, look, args.bank_frames, BANK_SEED + 1000 + j)))
    for feature, has in {"all": lambda look: True, **FEATURES}.items():
        rows = [e for look, e in bank if has(look)]
        out["bank"][feature] = {"looks": len(rows)}
        for name in models if rows else ():
            values = [e[name] for e in rows]
            out["bank"][feature][name] = {"mean": float(np.mean(values)), "median": float(np.median(values))}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    labels = [Path(name).parent.name if name.endswith(".pt") else name for name in models]  # RUN/model.pt: RUN
    width = max(map(len, labels))
    print(f"{'latent MSE':44s}" + "".join(f"  {label:>{width}s}" for label in labels))
    for name, e in out["looks"].items():
        print(f"{'look ' + name:44s}" + "".join(f"  {e[m]:>{width}.5f}" for m in models))
    for feature, e in out["bank"].items():
        print(f"{'bank, ' + feature + ' (' + str(e['looks']) + ')':44s}"
              + "".join(f"  {e[m]['mean']:>{width}.5f}" if m in e else f"  {'-':>{width}s}" for m in models))
    print(f"figures: {args.out}")


if __name__ == "__main__":
    main()
