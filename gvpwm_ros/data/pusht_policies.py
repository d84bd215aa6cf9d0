"""Scripted Push-T data policies: a pushing expert (demonstration-like segments, the task sets) and an explorer.

Both read the simulator's true state: they collect data, they never plan. Actions are the env's relative actions
(the PD target moves to agent + 100 * a), so the agent's steady speed is about 50 * |a| units per env step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gvpwm_ros.envs import pusht_geometry as geo
from gvpwm_ros.envs.pusht import AGENT_RADIUS

GYRATION = float(np.sqrt(3000.0))  # radius of gyration of the block about its centre (moment 3000, mass 1)


def _contact_candidates(spacing: float = 7.5) -> tuple[np.ndarray, np.ndarray]:
    """Points on the T's outline (body frame) that a radius-15 agent can touch, with their outward normals."""
    points, normals = [], []
    n = len(geo.OUTLINE)
    concave = {3, 6}  # (15, 30) and (-15, 30): the agent cannot reach into these corners
    for i in range(n):
        a, b = geo.OUTLINE[i], geo.OUTLINE[(i + 1) % n]
        edge = b - a
        length = float(np.linalg.norm(edge))
        normal = np.array([edge[1], -edge[0]]) / length  # outward for this (counter-clockwise, y-up) outline
        start = AGENT_RADIUS if i in concave else 4.0
        end = length - (AGENT_RADIUS if (i + 1) % n in concave else 4.0)
        for s in np.arange(start, end + 1e-6, spacing):
            points.append(a + edge * s / length)
            normals.append(normal)
    return np.array(points), np.array(normals)




def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return v @ np.array([[c, -s], [s, c]]).T


def _distance_to_outline(x: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Distance from each point x (..., 2) to the closed polyline `outline` (N, 2)."""
    x = np.asarray(x)[..., None, :]
    a, b = outline, np.roll(outline, -1, axis=0)
    ab = b - a
    t = np.clip(np.sum((x - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - x, axis=-1).min(axis=-1)


def _clear(p: np.ndarray, q: np.ndarray, outline: np.ndarray, clearance: float) -> np.ndarray:
    """Whether straight moves p -> q (broadcast over leading axes) keep `clearance` from the T's outline."""
    t = np.linspace(0.0, 1.0, 12)[:, None]
    p, q = np.broadcast_arrays(np.asarray(p, float), np.asarray(q, float))
    pts = p[..., None, :] + t * (q - p)[..., None, :]
    return _distance_to_outline(pts, outline).min(axis=-1) >= clearance


READY_OFFSET = AGENT_RADIUS + 6.0  # the agent waits this far out along the normal before it pushes


def _reachable(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Contacts whose waiting point is clear of the T itself (not in the pockets beside the stem)."""
    ready = points + normals * READY_OFFSET
    return _distance_to_outline(ready, geo.OUTLINE) >= AGENT_RADIUS + 3.0


CONTACT_POINTS, CONTACT_NORMALS = _contact_candidates()
_keep = _reachable(CONTACT_POINTS, CONTACT_NORMALS)
CONTACT_POINTS, CONTACT_NORMALS = CONTACT_POINTS[_keep], CONTACT_NORMALS[_keep]


@dataclass
class ExpertConfig:
    """How the Push-T expert pushes; the defaults give steady, purposeful pushes like demonstrations."""

    target_distance: tuple[float, float] = (40.0, 120.0)
    """Each sub-goal moves the block's centre this far (units)."""
    max_turn: float = np.deg2rad(60.0)
    """Each sub-goal turns the block by at most this (radians)."""
    speed: tuple[float, float] = (0.15, 0.4)
    """Per-episode action norm while moving (about 50 * speed units per env step)."""
    push_speed: float = 0.12
    """Action norm while pushing: slow, steady pushes."""
    noise: float = 0.02
    """Gaussian action noise (std, action units)."""
    tolerance: tuple[float, float] = (4.0, np.deg2rad(3.0))
    """A sub-goal is reached within this position (units) and angle (radians) error."""
    circle_radius: float = 108.0
    """Radius (around the block's centre) the agent circles on to change sides without touching the block."""


class PushTExpert:
    """Pushes the block toward a sequence of nearby target poses, choosing where to push from the true state.

    At each step it scores every reachable contact point by how well a frictionless push there (along the inward
    normal) moves the block toward the target pose, in translation and rotation (rotation weighed by the radius of
    gyration); it circles round the block to the best one and pushes along the normal while that stays good.
    """

    def __init__(self, rng: np.random.Generator, config: ExpertConfig | None = None) -> None:
        self.rng = rng
        self.cfg = config or ExpertConfig()
        self.speed = float(rng.uniform(*self.cfg.speed))
        self.target: np.ndarray | None = None
        self.contact: int | None = None
        self.pushing = False
        self.subgoals_reached = 0

    def reset(self, state: np.ndarray) -> None:
        self.target = self._sample_target(state)
        self.contact, self.pushing = None, False

    def _sample_target(self, state: np.ndarray) -> np.ndarray:
        pose = state[2:5]
        cog = geo.cog_world(pose)
        lo, hi = 30.0, 482.0
        for _ in range(200):
            dist = self.rng.uniform(*self.cfg.target_distance)
            heading = self.rng.uniform(-np.pi, np.pi)
            turn = self.rng.uniform(-self.cfg.max_turn, self.cfg.max_turn)
            new_cog = cog + dist * np.array([np.cos(heading), np.sin(heading)])
            angle = pose[2] + turn
            origin = new_cog - _rotate(geo.COG[None], angle)[0]
            target = np.array([origin[0], origin[1], angle])
            outline = geo.to_world(geo.OUTLINE, target)
            if outline.min() > lo and outline.max() < hi:
                return target
        return pose + np.array([0.0, 0.0, self.rng.uniform(-0.5, 0.5)])  # boxed in: turn in place

    def errors(self, state: np.ndarray) -> tuple[np.ndarray, float]:
        """(target cog - block cog, wrapped target angle - block angle)."""
        assert self.target is not None, "call reset(state) first"
        pose = state[2:5]
        return geo.cog_world(self.target) - geo.cog_world(pose), float(geo.wrap_angle(self.target[2] - pose[2]))

    def _scores(self, pose: np.ndarray, e_pos: np.ndarray, e_ang: float) -> np.ndarray:
        normals = _rotate(CONTACT_NORMALS, pose[2])
        points = geo.to_world(CONTACT_POINTS, pose)
        push = -normals
        r = points - geo.cog_world(pose)
        turn = (r[:, 0] * push[:, 1] - r[:, 1] * push[:, 0]) / GYRATION
        motion = np.concatenate([push, turn[:, None]], axis=1)
        desired = np.array([e_pos[0], e_pos[1], e_ang * GYRATION])
        return motion @ desired / (np.linalg.norm(motion, axis=1) * np.linalg.norm(desired) + 1e-9)

    def act(self, state: np.ndarray) -> np.ndarray:
        if self.target is None:
            self.reset(state)
        e_pos, e_ang = self.errors(state)
        if np.linalg.norm(e_pos) < self.cfg.tolerance[0] and abs(e_ang) < self.cfg.tolerance[1]:
            self.subgoals_reached += 1
            self.reset(state)
            e_pos, e_ang = self.errors(state)
        pose, agent = state[2:5], state[:2]
        scores = self._scores(pose, e_pos, e_ang)
        best = int(np.argmax(scores))
        if self.contact is None or scores[self.contact] < scores[best] - 0.25 or scores[self.contact] < 0.2:
            if self.contact != best:
                self.pushing = False
            self.contact = best
        point = geo.to_world(CONTACT_POINTS[self.contact][None], pose)[0]
        normal = _rotate(CONTACT_NORMALS[self.contact][None], pose[2])[0]
        outline = geo.to_world(geo.OUTLINE, pose)
        ready = point + normal * READY_OFFSET
        if self.pushing and float(_distance_to_outline(agent, outline)) > AGENT_RADIUS + 12.0:
            self.pushing = False  # lost contact
        if not self.pushing and np.linalg.norm(agent - ready) < 5.0:
            self.pushing = True
        if self.pushing:
            # Aim past the contact along the inward normal; the lateral part keeps the agent on its contact point.
            remaining = min(1.0, 0.3 + np.linalg.norm(e_pos) / 40.0 + abs(e_ang) / 0.5)
            aim = point + normal * AGENT_RADIUS - normal * 25.0 * remaining
            action = self._toward(agent, aim, self.cfg.push_speed * remaining)
        else:
            action = self._toward(agent, self._waypoint(agent, ready, outline, pose), self.speed)
        action = action + self.rng.normal(0.0, self.cfg.noise, size=2)
        return np.clip(action, -1.0, 1.0)

    def _waypoint(self, agent: np.ndarray, goal: np.ndarray, outline: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Next point on a collision-free way to `goal`: straight if clear, else via the shortest clear point on a
        circle round the block, else one step along that circle toward the goal's side."""
        clearance = AGENT_RADIUS + 3.0
        if _clear(agent, goal, outline, clearance):
            return goal
        centre = geo.cog_world(pose)
        angles = np.linspace(-np.pi, np.pi, 24, endpoint=False)
        ring = centre + self.cfg.circle_radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        ok = _clear(agent, ring, outline, clearance) & _clear(ring, goal, outline, clearance)
        if ok.any():
            cost = np.linalg.norm(ring - agent, axis=1) + np.linalg.norm(ring - goal, axis=1)
            return ring[np.argmin(np.where(ok, cost, np.inf))]
        rel = agent - centre
        radius = float(np.linalg.norm(rel))
        if radius < self.cfg.circle_radius - 10.0:  # too close: back off outward first
            return centre + rel / (radius + 1e-9) * self.cfg.circle_radius
        here = np.arctan2(rel[1], rel[0])
        there = np.arctan2(*(goal - centre)[::-1])
        step = float(np.clip(geo.wrap_angle(there - here), -0.6, 0.6))
        nxt = here + (step if abs(step) > 0.2 else 0.6)
        return centre + self.cfg.circle_radius * np.array([np.cos(nxt), np.sin(nxt)])

    @staticmethod
    def _toward(agent: np.ndarray, aim: np.ndarray, speed: float) -> np.ndarray:
        a = (aim - agent) / 100.0
        norm = float(np.linalg.norm(a))
        return a if norm <= speed else a * speed / norm


class PushTExplorer:
    """Contact-rich exploration: every 5-25 steps aim at a point of the T, overshooting 0-60 units through it
    (15% of the time a random point instead), with a random gain and noisy actions (world-model coverage data)."""

    def __init__(self, rng: np.random.Generator, noise: float = 0.15) -> None:
        self.rng = rng
        self.noise = noise
        self._left = 0
        self._aim = np.zeros(2)
        self._gain = 1.0

    def reset(self, state: np.ndarray) -> None:
        self._left = 0

    def act(self, state: np.ndarray) -> np.ndarray:
        rng = self.rng
        if self._left <= 0:
            self._left = int(rng.integers(5, 26))
            self._gain = float(rng.uniform(0.3, 1.0))
            if rng.random() < 0.15:
                self._aim = rng.uniform(30, 482, size=2)
            else:
                pose = state[2:5]
                surface = geo.to_world(CONTACT_POINTS[rng.integers(len(CONTACT_POINTS))][None], pose)[0]
                through = surface - geo.cog_world(pose)
                through /= np.linalg.norm(through) + 1e-9
                self._aim = surface - through * rng.uniform(0, 60)
        self._left -= 1
        action = self._gain * (self._aim - state[:2]) / 100.0 + rng.normal(0, self.noise, size=2)
        return np.clip(action, -1.0, 1.0)
