"""Geometry of the Push-T block: its outline, its pose, and the published success and coverage tests.

Kept apart from the simulator so that evaluation, the scripted expert and the tests can score poses without pymunk.
Conventions follow the diffusion-policy Push-T (see docs/reference-setups.md):
body coordinates with the bar at y in [0, 30] and the stem at y in [30, 120], scale 30;
the pose (x, y, angle) is the pymunk body's origin and rotation, in arena units (512 x 512, y down in images).
"""

from __future__ import annotations

import numpy as np

SCALE = 30.0
# The T as two convex boxes in body coordinates (counter-clockwise in a y-up frame).
BAR = np.array([[-2 * SCALE, 0.0], [2 * SCALE, 0.0], [2 * SCALE, SCALE], [-2 * SCALE, SCALE]])
STEM = np.array([[-SCALE / 2, SCALE], [SCALE / 2, SCALE], [SCALE / 2, 4 * SCALE], [-SCALE / 2, 4 * SCALE]])
# Centre of gravity as the published env sets it: the mean of the two boxes' centroids.
COG = (BAR.mean(axis=0) + STEM.mean(axis=0)) / 2.0  # (0, 45)
# The non-convex outline (8 vertices), for the expert's contact points and for drawing.
OUTLINE = np.array([
    [-60.0, 0.0], [60.0, 0.0], [60.0, 30.0], [15.0, 30.0],
    [15.0, 120.0], [-15.0, 120.0], [-15.0, 30.0], [-60.0, 30.0],
])
T_AREA = 120.0 * 30.0 + 30.0 * 90.0  # 6300 square units

# The published success test (DINO-WM's Push-T eval_state).
POSITION_TOLERANCE = 20.0
ANGLE_TOLERANCE = np.pi / 9
COVERAGE_SUCCESS = 0.95


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def to_world(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Body-frame points (N, 2) to world coordinates for a block pose (x, y, angle)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    return points @ rot.T + np.asarray(pose[:2])


def cog_world(pose: np.ndarray) -> np.ndarray:
    """World position of the block's centre of gravity."""
    return to_world(COG[None], pose)[0]


def _clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the intersection of two convex polygons (both counter-clockwise in a y-up frame)."""
    out = subject
    for i in range(len(clip)):
        if len(out) == 0:
            break
        a, b = clip[i], clip[(i + 1) % len(clip)]
        edge = b - a
        side = edge[0] * (out[:, 1] - a[1]) - edge[1] * (out[:, 0] - a[0])  # >= 0: inside
        kept = []
        for j in range(len(out)):
            p, q = out[j], out[(j + 1) % len(out)]
            sp, sq = side[j], side[(j + 1) % len(out)]
            if sp >= 0:
                kept.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                kept.append(p + t * (q - p))
        out = np.array(kept) if kept else np.zeros((0, 2))
    return out


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def coverage(pose: np.ndarray, goal_pose: np.ndarray) -> float:
    """Area of the block's T inside the goal pose's T, over the T's area (diffusion-policy coverage), in [0, 1].

    The T is two boxes with disjoint interiors, so the union's overlap is the sum of the four box-box overlaps.
    A rotation keeps the boxes' winding, so the convex clipper applies in world coordinates as well.
    """
    pose = np.asarray(pose, dtype=np.float64)
    goal_pose = np.asarray(goal_pose, dtype=np.float64)
    total = 0.0
    for part in (BAR, STEM):
        subject = to_world(part, pose)
        for goal_part in (BAR, STEM):
            total += _area(_clip_convex(subject, to_world(goal_part, goal_pose)))
    return float(min(total / T_AREA, 1.0))


def pusht_errors(state: np.ndarray, goal_state: np.ndarray) -> tuple[float, float]:
    """(joint position error over agent xy and block xy, wrapped block-angle error in radians)."""
    state = np.asarray(state, dtype=np.float64)
    goal_state = np.asarray(goal_state, dtype=np.float64)
    pos_err = float(np.linalg.norm(goal_state[:4] - state[:4]))
    ang_err = float(abs(wrap_angle(goal_state[4] - state[4])))
    return pos_err, ang_err


def pusht_success(state: np.ndarray, goal_state: np.ndarray) -> bool:
    """The published test: ||goal[:4] - state[:4]|| < 20 and |wrapped angle difference| < pi/9."""
    pos_err, ang_err = pusht_errors(state, goal_state)
    return pos_err < POSITION_TOLERANCE and ang_err < ANGLE_TOLERANCE
