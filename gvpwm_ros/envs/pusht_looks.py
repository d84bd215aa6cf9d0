"""Camera looks for Push-T: the same physics and tasks drawn the way another renderer or a real camera would.

A world model whose encoder has only seen one renderer fails on another (a real camera always looks different).
A `Look` says how a state is drawn: the colours of background, walls, block and agent, the wall line width, an
agent outline (a second tone), a goal region drawn into the scene, and the camera's blur and noise. `LOOKS` names
the project's own renderer ("default", pixel-identical to what the world models were trained on) and four
others that training never draws: "studio" and "workshop" (used for validation while distilling and for choices
on the val split; workshop draws a filled goal region, studio none) and "lab" and "night" (held out for
reporting). `training_look` draws the random looks an appearance-robust
encoder is distilled on (world_model/blur_robust.py); it rejects any look near a named one, so those stay unseen.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import cv2
import numpy as np

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class Look:
    """How a Push-T state is drawn. Colours are RGB; widths are in arena units (512 across) unless stated."""

    background: RGB = (255, 255, 255)
    wall: RGB = (211, 211, 211)
    block: RGB = (119, 136, 153)
    agent: RGB = (65, 105, 225)
    wall_width: float = 1.0
    """Wall line width as a multiple of the project's own (2 * wall radius = 4 units)."""
    agent_outline: RGB | None = None
    """A ring of this colour around the agent (a second tone), or None."""
    outline_width: float = 0.0
    """The ring's width, arena units (the agent's radius is 15)."""
    goal: RGB | None = None
    """The goal pose's T drawn under the block in this colour (a target marked on the table), or None."""
    goal_filled: bool = True
    """Goal region filled (True) or drawn as an outline (False)."""
    blur_sigma: float = 0.0
    """Camera blur: Gaussian sigma in pixels at the observation resolution."""
    noise_std: float = 0.0
    """Camera noise: per-pixel Gaussian std in grey levels (seeded by the state, so a render is reproducible)."""

    def __post_init__(self) -> None:
        for name in ("background", "wall", "block", "agent", "agent_outline", "goal"):
            colour = getattr(self, name)
            if colour is not None and (len(colour) != 3 or not all(0 <= int(c) <= 255 for c in colour)):
                raise ValueError(f"Look.{name} must be three ints in [0, 255], got {colour!r}")
        for name in ("wall_width", "outline_width", "blur_sigma", "noise_std"):
            if not 0.0 <= getattr(self, name) <= 20.0:
                raise ValueError(f"Look.{name} must be in [0, 20], got {getattr(self, name)!r}")


LOOKS: dict[str, Look] = {
    "default": Look(),
    "studio": Look(background=(236, 226, 200), wall=(120, 100, 80), block=(60, 60, 72), agent=(232, 120, 30),
                   wall_width=2.0, blur_sigma=0.5, noise_std=3.0),
    "workshop": Look(background=(60, 84, 62), wall=(235, 235, 235), block=(214, 72, 58), agent=(250, 212, 48),
                     wall_width=1.2, goal=(110, 150, 215), blur_sigma=0.4, noise_std=4.0),
    "lab": Look(background=(150, 150, 150), wall=(20, 20, 20), block=(40, 112, 60), agent=(205, 40, 40),
                wall_width=1.5, agent_outline=(255, 255, 255), outline_width=4.0, goal=(240, 230, 140),
                blur_sigma=0.7, noise_std=5.0),
    "night": Look(background=(20, 24, 48), wall=(200, 200, 200), block=(255, 170, 60), agent=(90, 220, 255),
                  goal=(200, 60, 200), goal_filled=False, noise_std=6.0),
}
"""Named looks: "default" is the project's renderer; the others are never drawn in training (`training_look`)."""
VALIDATION_LOOKS = ("studio", "workshop")
"""Looks for choices (distillation's validation, the val task split); "lab" and "night" are for reporting only."""
HELD_OUT_LOOKS = ("lab", "night")
_NEAR = 100.0  # RGB distance under which a training colour counts as a named look's


def get_look(name: str) -> Look:
    if name not in LOOKS:
        raise ValueError(f"unknown look {name!r}: expected one of {', '.join(LOOKS)}")
    return LOOKS[name]


def _distance(a: RGB, b: RGB) -> float:
    return float(np.linalg.norm(np.subtract(a, b, dtype=np.float64)))


def _colour(rng: np.random.Generator) -> RGB:
    return tuple(int(c) for c in rng.integers(0, 256, size=3))


def near_named_look(look: Look) -> str | None:
    """The named non-default look whose background, block and agent colours are all near this look's, or None."""
    for name, other in LOOKS.items():
        if name != "default" and all(_distance(getattr(look, p), getattr(other, p)) < _NEAR
                                     for p in ("background", "block", "agent")):
            return name
    return None


def training_look(rng: np.random.Generator) -> Look:
    """A random look for appearance-robust training: colours anywhere in RGB with enough contrast to see the block
    and agent (a third of the time near the project's own palette), random wall widths, an outline on half the
    agents, a goal region on half the scenes, camera blur and noise on half. Never near a named look."""
    own = Look()
    while True:
        if rng.random() < 1 / 3:
            jitter = lambda c: tuple(int(v) for v in np.clip(np.add(c, rng.integers(-40, 41, size=3)), 0, 255))
            background, wall, block, agent = (jitter(own.background), jitter(own.wall), jitter(own.block),
                                              jitter(own.agent))
        else:
            background, wall, block, agent = _colour(rng), _colour(rng), _colour(rng), _colour(rng)
        if min(_distance(background, block), _distance(background, agent), _distance(block, agent)) < 80:
            continue
        outline = _colour(rng) if rng.random() < 0.5 else None
        goal = _colour(rng) if rng.random() < 0.5 else None
        if goal is not None and min(_distance(goal, block), _distance(goal, background)) < 60:
            continue
        look = Look(background=background, wall=wall, block=block, agent=agent,
                    wall_width=float(rng.uniform(0.5, 3.0)), agent_outline=outline,
                    outline_width=float(rng.uniform(2.0, 6.0)) if outline is not None else 0.0,
                    goal=goal, goal_filled=bool(rng.random() < 0.5),
                    blur_sigma=float(rng.uniform(0.0, 1.0)) if rng.random() < 0.5 else 0.0,
                    noise_std=float(rng.uniform(0.0, 8.0)) if rng.random() < 0.5 else 0.0)
        if near_named_look(look) is None:
            return look


def camera(img: np.ndarray, look: Look, seed_bytes: bytes) -> np.ndarray:
    """The look's camera blur and noise on a drawn uint8 frame (noise seeded by `seed_bytes`: reproducible)."""
    if look.blur_sigma == 0 and look.noise_std == 0:
        return img
    if look.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), look.blur_sigma)
    if look.noise_std > 0:
        rng = np.random.default_rng(zlib.crc32(seed_bytes))
        img = np.clip(img + rng.normal(0.0, look.noise_std, img.shape), 0, 255).round().astype(np.uint8)
    return img
