"""Plan quality read from the pixels: does a video plan keep its ends and obey the scene's physics?

Each detector looks at a plan's frames at the model step (what the planner is given) with the simulators' own
colours (envs/pusht.py, envs/wall.py), and fires on what the paper's generated plans get wrong:
  - fidelity: the first and last frames against the start observation o_0 and the goal image o_g (mean absolute
    error, grey levels);
  - agent: one blob of the agent's colour per frame; none is a lost agent, two or more are bilocation;
  - teleport: the agent's centroid moves further in one model step than the expert ever does (TELEPORT_PX, 1.25 x
    the largest step of the oracle plans on the validation split: Push-T 10.2 px, Wall 4.3 px at 64 px);
  - morph (Push-T): the block's area leaves [0.75, 1.33] x its first frame's, or its mean colour drifts more than
    30 grey levels from it;
  - rigid: Push-T, the block moves (centroid by more than 1 px) while the agent touches it in neither frame, or the
    agent sits inside the block; Wall, the agent is inside the wall outside the door.
A plan is flagged by a detector when it fires on any frame. The same detectors on the synthetic corruptions check
that they fire, on the oracle that they stay quiet (`gvpwm video quality`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TELEPORT_PX = {"pusht": 12.5, "wall": 5.4}
MIN_BLOB_PX = 3
DETECTORS = ("agent_missing", "bilocation", "teleport", "morph", "rigid")


def agent_mask(frame: np.ndarray, env: str) -> np.ndarray:
    f = frame.astype(np.int16)
    if env == "pusht":  # RoyalBlue (65, 105, 225) on white, grey block and walls
        return (f[..., 2] - f[..., 0] > 90) & (f[..., 2] > 150)
    return (f[..., 0] - f[..., 1] > 80) & (f[..., 0] > 120)  # Wall: the red dot on white and black


def block_mask(frame: np.ndarray) -> np.ndarray:
    """Push-T's LightSlateGray (119, 136, 153) block, anti-aliased edges included."""
    d = np.abs(frame.astype(np.int16) - np.array([119, 136, 153], dtype=np.int16)).max(-1)
    return d < 40


def blobs(mask: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """(area, centroid (x, y)) of each connected component of at least MIN_BLOB_PX pixels, largest first."""
    count, _, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    found = [(float(stats[i, cv2.CC_STAT_AREA]), centroids[i]) for i in range(1, count)
             if stats[i, cv2.CC_STAT_AREA] >= MIN_BLOB_PX]
    return sorted(found, key=lambda b: -b[0])


@dataclass
class PlanQuality:
    """One plan's findings: the end frames' errors and, per detector, the frames (or steps) it fired on."""

    start_error: float
    goal_error: float
    agent_missing: int
    bilocation: int
    teleport: int
    morph: int
    rigid: int
    frames: int

    def flags(self) -> dict[str, bool]:
        return {name: getattr(self, name) > 0 for name in DETECTORS}


def _wall_layout(frame: np.ndarray) -> tuple[float, float]:
    """(wall_x, door_y) in pixels from a Wall frame: the dark column inside the border, and the light rows in it."""
    dark = frame.astype(np.int16).sum(-1) < 200
    inner = dark[8:-8, 8:-8]
    x = int(np.argmax(inner.sum(0))) + 8
    column = dark[8:-8, x]
    open_rows = np.flatnonzero(~column) + 8
    return float(x), float(np.median(open_rows)) if len(open_rows) else -1.0


def assess(frames: np.ndarray, start: np.ndarray, goal: np.ndarray, env: str) -> PlanQuality:
    """Run every detector on a plan's frames ((F, R, R, 3) uint8, start to goal)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) < 2:
        raise ValueError(f"a plan's frames must be (F >= 2, R, R, 3), got {frames.shape}")
    scale = frames.shape[1] / 64.0
    err = lambda a, b: float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())  # noqa: E731
    agents = [blobs(agent_mask(f, env)) for f in frames]
    missing = sum(not a for a in agents)
    bilocation = sum(len(a) >= 2 for a in agents)
    centres = [a[0][1] if a else None for a in agents]
    teleport = sum(1 for p, q in zip(centres, centres[1:]) if p is not None and q is not None
                   and np.linalg.norm(q - p) > TELEPORT_PX[env] * scale)
    morph = rigid = 0
    if env == "pusht":
        masks = [block_mask(f) for f in frames]
        area0 = max(masks[0].sum(), 1)
        colour0 = frames[0][masks[0]].mean(0) if masks[0].any() else np.array([119, 136, 153])
        for f, m in zip(frames, masks):
            ratio = m.sum() / area0
            drift = np.abs(f[m].mean(0) - colour0).max() if m.any() else 255.0
            morph += not (0.75 <= ratio <= 1.33) or drift > 30
        near = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        touching = [bool((cv2.dilate(agent_mask(f, "pusht").astype(np.uint8), near).astype(bool) & m).any())
                    for f, m in zip(frames, masks)]
        block_centres = [np.argwhere(m).mean(0) if m.any() else None for m in masks]
        for i in range(len(frames) - 1):
            p, q = block_centres[i], block_centres[i + 1]
            if p is not None and q is not None and np.linalg.norm(q - p) > scale and not (touching[i] or touching[i + 1]):
                rigid += 1
        for f, m, c in zip(frames, masks, centres):  # the agent inside the block: a ring of block around it
            if c is None:
                continue
            angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
            r = 3.5 * scale
            xs = np.clip(np.round(c[0] + r * np.cos(angles)).astype(int), 0, f.shape[1] - 1)
            ys = np.clip(np.round(c[1] + r * np.sin(angles)).astype(int), 0, f.shape[0] - 1)
            rigid += m[ys, xs].mean() >= 0.7
    else:
        wall_x, door_y = _wall_layout(frames[0])
        for c in centres:
            if c is not None and abs(c[0] - wall_x) < 3.0 * scale and abs(c[1] - door_y) > 4.0 * scale:
                rigid += 1
    return PlanQuality(err(frames[0], start), err(frames[-1], goal), missing, bilocation, teleport, morph, rigid,
                       len(frames))


def summarise(qualities: list[PlanQuality]) -> dict:
    """Share of plans each detector flags, the mean frames it fired on, and the end frames' mean errors."""
    n = len(qualities)
    if n == 0:
        raise ValueError("no plans to summarise")
    out = {"plans": n, "start_error_mean": round(float(np.mean([q.start_error for q in qualities])), 2),
           "goal_error_mean": round(float(np.mean([q.goal_error for q in qualities])), 2)}
    for name in DETECTORS:
        out[f"{name}_plans"] = round(float(sum(q.flags()[name] for q in qualities)) / n, 3)
        out[f"{name}_frames_mean"] = round(float(np.mean([getattr(q, name) for q in qualities])), 2)
    return out


def score_sources(env: str, horizon: int, sources: list[str], split: str = "val", n: int = 50,
                  seeds: tuple[int, ...] = (0,), generator: str = "", progress: bool = True) -> dict[str, dict]:
    """summarise() per video source over the first n tasks of a split's task set, each source's plans made with
    every seed in `seeds` (the generated source's generation seeds; one plan per task for the others)."""
    from tqdm import tqdm

    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.video.sources import SOURCES, make_video_plan

    tasks, _ = load_taskset(env, horizon, verify=0, split=split)
    if not 1 <= n <= len(tasks):
        raise ValueError(f"n must be in [1, {len(tasks)}], got {n}")
    rows = {}
    for source in sources:
        if source not in SOURCES or env not in SOURCES[source].envs:
            raise ValueError(f"video source {source!r} does not apply to {env}")
        spec = SOURCES[source]
        source_seeds = seeds if spec.uses_generator else (0,)
        qualities = []
        for seed in source_seeds:
            for task in tqdm(tasks[:n], desc=f"quality {env} T{horizon} {source} seed {seed}", unit="plan",
                             disable=not progress):
                options = {"generator": generator} if spec.uses_generator else {}
                plan = make_video_plan(task, source, 64, task.frameskip, seed=seed, **options)
                qualities.append(assess(plan.frames, task.make_env(64).observe()["pixels"], task.goal_image(64),
                                        env))
        rows[source] = {**summarise(qualities), "seeds": list(source_seeds)}
    return rows


def sample_strip(env: str, horizon: int, split: str = "val", tasks: int = 3, seed: int = 0, generator: str = "",
                 columns: int = 8) -> np.ndarray:
    """(rows x 2 x 64, columns x 64, 3) uint8: for each of the first `tasks` tasks, the oracle plan above the
    generated one at `columns` evenly spaced model steps (start to goal)."""
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.video.sources import make_video_plan

    rows = []
    for task in load_taskset(env, horizon, verify=0, split=split)[0][:tasks]:
        for source in ("oracle", "generated"):
            options = {"generator": generator} if source == "generated" else {}
            frames = make_video_plan(task, source, 64, task.frameskip, seed=seed, **options).frames
            picks = np.linspace(0, len(frames) - 1, columns).round().astype(int)
            rows.append(np.concatenate(list(frames[picks]), axis=1))
    return np.concatenate(rows, axis=0)
