"""Synthetic zero-shot failure modes (paper, Section 4.4 and Appendix A), made by editing the expert's scenes.

Each corruption takes the true scene of every env-step frame of an expert segment (frame 0 the start, frame L the
goal, L = T * frameskip) and returns edited scenes, which `render.render_scenes` draws. A `severity` in [0, 1] sets
how much is changed; severity 0 returns the scenes unchanged (the oracle plan). The first and last frames are never
edited: a first-last-frame conditioned generator fixes them to the start and goal observations.

- teleport: the agent (or the block, or both) jumps to where it is in the goal frame, stays there for a run of
  n = round(severity * (L - 1)) frames starting at a random interior frame (the seed picks it), then snaps back to
  its true trajectory. Everything else moves as recorded. Severity 1 teleports the agent to its goal position
  right after the start, as in the paper's Appendix A ("teleporting the agent to goal state").
- bilocation: every interior frame also shows a ghost copy of the agent where the agent will be
  lag = ceil(severity * L) env steps later (clamped to the goal frame). Severity 1 shows the agent at its start
  and its goal positions at once (the paper's Wall failure: "the agent at 2 locations").
- morph (Push-T): the block's appearance drifts and comes back, u_i = severity * sin(pi * i / L) at frame i: the
  stem shrinks to 1 - 0.75 u_i of its length and the colour moves from slate grey a fraction u_i of the way to
  chocolate brown; the pose follows the expert. Severity 1 shows a quarter-length stem, in brown, mid-plan.
- rigid_violation: the agent ignores what it should collide with. Push-T: the agent's path is blended,
  (1 - severity) * true + severity * line, with a path on straight segments from its start through the block's
  centre of gravity at the middle frame to its goal position, at constant speed; the block keeps its recorded
  trajectory, so it moves without being pushed while the agent crosses it. Wall: the same blend with the straight
  line from the start to the goal position, so the dot passes through the wall instead of the door.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from gvpwm_ros.envs import pusht, pusht_geometry as geo
from gvpwm_ros.video.render import Scene

MORPH_STEM_SHRINK = 0.75  # stem length lost at full drift
MORPH_COLOR = (210, 105, 30)  # chocolate: far from the block's grey, the agent's blue and the goal's green
TELEPORT_TARGETS = ("agent", "block", "both")

Corruption = Callable[[str, list[Scene], float, np.random.Generator], list[Scene]]


def check_severity(severity: float) -> float:
    if not (np.isfinite(severity) and 0.0 <= severity <= 1.0):
        raise ValueError(f"severity must be in [0, 1], got {severity}")
    return float(severity)


def _copy(scenes: list[Scene]) -> list[Scene]:
    return [Scene([a.copy() for a in s.agents], None if s.block is None else s.block.copy(), s.block_color,
                  s.stem_scale, dict(s.extra)) for s in scenes]


def teleport(env: str, scenes: list[Scene], severity: float, rng: np.random.Generator,
             target: str = "agent") -> list[Scene]:
    """Show `target` at its goal-frame position for a seeded run of round(severity * (L - 1)) interior frames."""
    severity = check_severity(severity)
    if target not in TELEPORT_TARGETS:
        raise ValueError(f"teleport target must be one of {TELEPORT_TARGETS}, got {target!r}")
    if env == "wall" and target != "agent":
        raise ValueError("Wall has no block: only the dot (target='agent') can teleport")
    out = _copy(scenes)
    last = len(scenes) - 1
    n = int(round(severity * (last - 1)))
    if n <= 0:
        return out
    start = int(rng.integers(1, last - n + 1))  # interior frames start .. start + n - 1
    goal = scenes[-1]
    for i in range(start, start + n):
        if target in ("agent", "both"):
            out[i].agents[0] = goal.agents[0].copy()
        if target in ("block", "both"):
            out[i].block = goal.block.copy()
        out[i].extra["teleport"] = target
    return out


def bilocation(env: str, scenes: list[Scene], severity: float, rng: np.random.Generator) -> list[Scene]:
    """Add a ghost agent ceil(severity * L) env steps ahead on its own trajectory to every interior frame."""
    severity = check_severity(severity)
    out = _copy(scenes)
    last = len(scenes) - 1
    lag = int(math.ceil(severity * last - 1e-9))
    if lag <= 0:
        return out
    for i in range(1, last):
        out[i].agents.append(scenes[min(i + lag, last)].agents[0].copy())
        out[i].extra["ghost_lag"] = lag
    return out


def morph(env: str, scenes: list[Scene], severity: float, rng: np.random.Generator) -> list[Scene]:
    """Shrink the stem and shift the block's colour by u_i = severity * sin(pi i / L) (Push-T only)."""
    severity = check_severity(severity)
    if env != "pusht":
        raise ValueError(f"morph changes the Push-T block's shape and colour; {env} has no block")
    out = _copy(scenes)
    last = len(scenes) - 1
    if severity == 0.0 or last < 2:
        return out
    grey, brown = np.array(pusht.BLOCK_COLOR, float), np.array(MORPH_COLOR, float)
    for i in range(1, last):
        u = severity * math.sin(math.pi * i / last)
        out[i].stem_scale = 1.0 - MORPH_STEM_SHRINK * u
        out[i].block_color = tuple(int(c) for c in np.floor(grey + u * (brown - grey) + 0.5))
        out[i].extra["morph"] = u
    return out


def _along(points: list[np.ndarray], fractions: np.ndarray) -> np.ndarray:
    """Positions at the given fractions (0..1) of arc length along a polyline (constant speed)."""
    pts = np.stack(points)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    total = seg.sum()
    if total < 1e-12:
        return np.repeat(pts[:1], len(fractions), axis=0)
    cum = np.concatenate([[0.0], np.cumsum(seg)]) / total
    return np.stack([np.interp(fractions, cum, pts[:, d]) for d in range(pts.shape[1])], axis=1)


def rigid_violation(env: str, scenes: list[Scene], severity: float, rng: np.random.Generator) -> list[Scene]:
    """Blend the agent's path toward a straight path through the block (Push-T) or through the wall (Wall)."""
    severity = check_severity(severity)
    out = _copy(scenes)
    last = len(scenes) - 1
    if severity == 0.0 or last < 2:
        return out
    start, goal = scenes[0].agents[0], scenes[-1].agents[0]
    if env == "pusht":
        through = geo.cog_world(scenes[last // 2].block)  # the block's centre of gravity mid-plan
        line = _along([start, through, goal], np.arange(last + 1) / last)
    else:
        line = _along([start, goal], np.arange(last + 1) / last)
    for i in range(1, last):
        out[i].agents[0] = (1.0 - severity) * scenes[i].agents[0] + severity * line[i]
        out[i].extra["rigid_violation"] = severity
    return out


CORRUPTIONS: dict[str, tuple[Corruption, tuple[str, ...]]] = {
    "teleport": (teleport, ("pusht", "wall")),
    "bilocation": (bilocation, ("pusht", "wall")),
    "morph": (morph, ("pusht",)),
    "rigid_violation": (rigid_violation, ("pusht", "wall")),
}
"""name -> (function, the envs it applies to)."""
