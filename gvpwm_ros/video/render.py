"""Drawing synthetic video frames: the simulators' renderers, extended with what a generator hallucinates.

`render_pusht_scene` draws exactly what `gvpwm_ros.envs.pusht.render_pusht` draws (same colours, geometry and
anti-aliasing) and can add ghost agents, recolour the block and rescale its stem; `render_wall_scene` draws what
`gvpwm_ros.envs.wall.render_wall` draws, with any number of dots. With no extras both are pixel-identical to the
simulators' own renders (tested), so a corruption at severity 0 is the oracle plan itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from gvpwm_ros.envs import pusht, pusht_geometry as geo, wall


@dataclass
class Scene:
    """What one frame of a synthetic plan shows (Push-T or Wall)."""

    agents: list[np.ndarray]
    """Agent (Push-T) or dot (Wall) positions, (2,) each: the first is the agent, any others are ghost copies."""
    block: np.ndarray | None = None
    """Push-T block pose (x, y, angle); None for Wall."""
    block_color: tuple[int, int, int] = pusht.BLOCK_COLOR
    """Push-T block colour (RGB)."""
    stem_scale: float = 1.0
    """Push-T stem length as a fraction of the real one (the bar is unchanged; the stem stays attached to it)."""
    extra: dict = field(default_factory=dict)
    """Free-form notes on what was changed (kept for figures and debugging)."""


def scenes_from_states(env: str, states: np.ndarray) -> list[Scene]:
    """The true scenes of a state sequence (Push-T 7-D or Wall 2-D states)."""
    states = np.asarray(states, dtype=np.float64)
    if env == "pusht":
        return [Scene([s[:2].copy()], s[2:5].copy()) for s in states]
    if env == "wall":
        return [Scene([s[:2].copy()]) for s in states]
    raise ValueError(f"unknown env {env!r}: expected pusht or wall")


def _stem(scale: float) -> np.ndarray:
    """The stem box in body coordinates with its length scaled about the bar's edge (y = 30)."""
    stem = geo.STEM.copy()
    stem[:, 1] = geo.SCALE + (stem[:, 1] - geo.SCALE) * scale
    return stem


def render_pusht_scene(scene: Scene, resolution: int) -> np.ndarray:
    """RGB uint8 (R, R, 3) of a Push-T scene, drawn as `render_pusht` draws a state."""
    img = np.full((resolution, resolution, 3), pusht.BACKGROUND, dtype=np.uint8)
    k = resolution / pusht.ARENA * (1 << pusht.SHIFT)

    def pts(world: np.ndarray) -> np.ndarray:
        return np.round(world * k).astype(np.int32).reshape(-1, 1, 2)

    wall_px = max(1, int(round(2 * pusht.WALL_RADIUS * resolution / pusht.ARENA)))
    cv2.rectangle(img, tuple(pts(np.array([5.0, 5.0]))[0, 0]), tuple(pts(np.array([506.0, 506.0]))[0, 0]),
                  pusht.WALL_COLOR, wall_px, cv2.LINE_AA, pusht.SHIFT)
    if scene.block is not None:
        pose = np.asarray(scene.block, dtype=np.float64)
        polys = [pts(geo.to_world(geo.BAR, pose))]
        if scene.stem_scale > 0:
            polys.append(pts(geo.to_world(_stem(scene.stem_scale), pose)))
        cv2.fillPoly(img, polys, tuple(int(c) for c in scene.block_color), cv2.LINE_AA, pusht.SHIFT)
    radius = int(round(pusht.AGENT_RADIUS * k))
    for pos in scene.agents[1:] + scene.agents[:1]:  # ghosts first, the agent on top
        centre = pts(np.asarray(pos, dtype=np.float64))[0, 0]
        cv2.circle(img, tuple(int(c) for c in centre), radius, pusht.AGENT_COLOR, -1, cv2.LINE_AA, pusht.SHIFT)
    return img


def render_wall_scene(scene: Scene, layout: np.ndarray, resolution: int) -> np.ndarray:
    """RGB uint8 (R, R, 3) of a Wall scene, drawn as `render_wall` draws one dot, for every dot in turn."""
    edges = np.linspace(0.0, wall.CANVAS, resolution + 1)
    centres = (edges[:-1] + edges[1:]) / 2
    inner = wall._coverage_1d(edges, wall.BORDER, wall.CANVAS - wall.BORDER)
    free = np.outer(inner, inner)  # rows = y, cols = x
    wall_x, door_y = layout
    wall_cols = wall._coverage_1d(edges, wall_x - wall.WALL_HALF_WIDTH, wall_x + wall.WALL_HALF_WIDTH)
    door_rows = wall._coverage_1d(edges, door_y - wall.DOOR_HALF_HEIGHT, door_y + wall.DOOR_HALF_HEIGHT)
    free = free * (1 - np.outer(1 - door_rows, wall_cols))
    img = np.repeat((free * 255.0)[..., None], 3, axis=2)
    color = np.array(wall.DOT_COLOR, dtype=np.float64)
    for pos in scene.agents:
        d2 = (centres[None, :] - pos[0]) ** 2 + (centres[:, None] - pos[1]) ** 2
        dot = np.exp(-d2 / (2 * wall.DOT_SIGMA**2))[..., None]
        img = img * (1 - dot) + color * dot
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def render_scenes(env: str, scenes: list[Scene], resolution: int, layout: np.ndarray | None = None) -> np.ndarray:
    """(N, R, R, 3) uint8 frames of a scene sequence; Wall needs the task's layout (wall_x, door_y)."""
    if env == "pusht":
        return np.stack([render_pusht_scene(s, resolution) for s in scenes])
    if env == "wall":
        if layout is None or np.asarray(layout).shape != (2,):
            raise ValueError(f"Wall scenes need the layout (wall_x, door_y), got {layout!r}")
        return np.stack([render_wall_scene(s, np.asarray(layout, dtype=np.float64), resolution) for s in scenes])
    raise ValueError(f"unknown env {env!r}: expected pusht or wall")
