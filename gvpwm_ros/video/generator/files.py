"""The folder of pre-generated plans (`gvpwm video generate`) and the seed rule it shares with the generated
source; free of torch and diffusers, so video_node's other sources start without them.

OUT/<task_id>.npz holds one array `frames` (F, R, R, 3) uint8: the generator's frames from the task's start
observation to its goal image, which io.read_video reads and io.load_video_plan aligns to the frame skip.
OUT/index.json holds the settings (env, horizon, split, seed, generator and its sha256, sampler, steps), the frame
count and the files by task id.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

INDEX = "index.json"
FORMAT = "gvpwm-generated-plans"


def noise_seed(seed: int) -> int:
    """The torch seed of a plan made with source seed `seed`: what the generated source draws from
    np.random.default_rng(seed), so a pre-generated file and an on-line plan of one seed are the same plan."""
    return int(np.random.default_rng(seed).integers(2 ** 31))


def plan_file(folder: str | Path, task_id: str) -> Path:
    """The file of `task_id` in a folder of pre-generated plans; FileNotFoundError if it is not one or lacks it."""
    folder = Path(folder)
    index_path = folder / INDEX
    if not index_path.is_file():
        raise FileNotFoundError(f"{folder} has no {INDEX}: not a folder of plans written by `gvpwm video generate`")
    files = json.loads(index_path.read_text()).get("files", {})
    if task_id not in files:
        raise FileNotFoundError(f"{folder} holds no plan for task {task_id!r} ({len(files)} tasks: generate them with "
                                "`gvpwm video generate`)")
    return folder / files[task_id]


def check_plans(folder: str | Path, env: str, horizon: int, split: str, seed: int, generator_sha256: str) -> dict:
    """The index of a plans folder, checked against what an evaluation expects of it (ValueError naming the first
    difference): plans of another task set, seed or generator would be silently wrong results."""
    index_path = Path(folder) / INDEX
    if not index_path.is_file():
        raise FileNotFoundError(f"{folder} has no {INDEX}: not a folder of plans written by `gvpwm video generate`")
    index = json.loads(index_path.read_text())
    settings = index.get("settings", {})
    wanted = {"env": env, "horizon": horizon, "split": split, "seed": seed, "generator_sha256": generator_sha256}
    for key, value in wanted.items():
        if settings.get(key) != value:
            raise ValueError(f"{folder} holds plans with {key} {settings.get(key)!r}, not {value!r}")
    return index


def read_plan(folder: str | Path, task, resolution: int = 64) -> np.ndarray:
    """(T + 1, R, R, 3) uint8: the pre-generated plan of `task`, aligned to its frame skip (io.load_video_plan)."""
    from gvpwm_ros.video.io import load_video_plan

    return load_video_plan(plan_file(folder, task.task_id), task.horizon, task.frameskip, resolution,
                           task_id=task.task_id).frames
