"""Push-T: a circular agent pushes a T-shaped block to a goal pose (pymunk), after the diffusion-policy / DINO-WM set-up."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
import pymunk

from gvpwm_ros.envs import pusht_geometry as geo
from gvpwm_ros.envs.pusht_looks import Look, camera, get_look
from gvpwm_ros.envs.validation import check_action

ARENA = 512.0
AGENT_RADIUS = 15.0
WALL_RADIUS = 2.0
WALL_FACES = (5.0 + WALL_RADIUS, 506.0 - WALL_RADIUS)  # inner faces of the walls
PENETRATION_TOLERANCE = 1.0  # units a block may sink into a wall before the squeezing substep is undone
DEFAULT_GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])  # the published env's fixed goal

BACKGROUND = (255, 255, 255)
BLOCK_COLOR = (119, 136, 153)  # LightSlateGray
AGENT_COLOR = (65, 105, 225)  # RoyalBlue
WALL_COLOR = (211, 211, 211)  # LightGray
GOAL_COLOR = (144, 238, 144)  # LightGreen, drawn only on request (figures)
DEFAULT_LOOK = Look(BACKGROUND, WALL_COLOR, BLOCK_COLOR, AGENT_COLOR)


@dataclass
class PushTConfig:
    """Push-T constants; the defaults are the published ones (reference-setups.md)."""

    resolution: int = 64
    """Side of the square RGB observation, pixels (the world model's input; 224 as in the paper)."""
    sim_hz: int = 100
    """Physics rate: one env step is sim_hz / control_hz substeps of 1 / sim_hz seconds."""
    control_hz: int = 10
    """Control rate (env steps per second)."""
    k_p: float = 100.0
    """PD gain on the position error toward the target."""
    k_v: float = 20.0
    """PD gain on the agent velocity (toward 0)."""
    action_scale: float = 100.0
    """Relative actions: the PD target is agent position + action_scale * action."""
    target_margin: float = AGENT_RADIUS
    """The PD target is clipped to [margin, 512 - margin]^2 so the kinematic agent stays in the arena."""
    reward: bool = True
    """Compute the coverage reward at every step (about 0.3 ms); data collection turns it off."""
    look: str = "default"
    """How the camera draws the scene (envs/pusht_looks.py LOOKS): "default" is the renderer the world models were
    trained on; "studio", "workshop", "lab" and "night" are other cameras' looks, for testing appearance robustness."""

    def __post_init__(self) -> None:
        if not 8 <= self.resolution <= 1024:
            raise ValueError(f"resolution must be in [8, 1024] pixels, got {self.resolution}")
        if self.sim_hz % self.control_hz:
            raise ValueError(f"sim_hz ({self.sim_hz}) must be a multiple of control_hz ({self.control_hz})")
        get_look(self.look)  # a clear error for an unknown name


class PushTEnv(gym.Env):
    """
    ## Description
    The diffusion-policy Push-T task as DINO-WM and GVP-WM use it: a kinematic circular agent (radius 15) under PD
    velocity control pushes a T block (mass 1) on a frictionless, fully damped plane (quasi-static pushing), inside a
    512 x 512 arena with four walls.

    Two documented departures keep episodes physical (the published env lets both happen): the walls keep their inner
    faces (7 and 504) but are thick, and a substep in which the unstoppable kinematic agent would squeeze the block
    more than 1 unit into a wall is undone, the agent halted. Contact behaviour is otherwise the published one.

    ## Action space
    `Box(-1, 1, (2,), float32)`: relative; the PD target moves to agent position + 100 * action.
    Rule for out-of-range input: actions are clipped to [-1, 1] per dimension, and the resulting PD target to
    [15, 497]^2 (the agent is kinematic and would otherwise leave the arena). NaN, inf or a wrong shape raise ValueError.

    ## Observation space
    `Dict(pixels=Box(0, 255, (R, R, 3), uint8), proprio=Box(4,))`: the RGB render and the agent position and velocity.

    ## State
    `get_state()` is the full state, float64 (7,): agent x, y, block x, y (body origin), block angle (rad),
    agent vx, vy. The plane is fully damped, so the block keeps no velocity between steps and this is all there is.
    `set_state` rebuilds the physics space, so the future depends on the state alone (no solver cache carries over).

    ## Reward and termination
    Reward is the coverage of the goal pose's T by the block (in [0, 1]). Episodes never terminate by themselves:
    evaluation runs a fixed number of steps and scores the final state (`info["success"]`, the published test).

    ## Starting state
    Agent uniform in [50, 450]^2, block in [100, 400]^2, angle uniform in [-pi, pi); redrawn while the agent overlaps
    the block or the block reaches into a wall (the published reset allows both). `reset(state=...)` starts from a given state, `reset(goal=...)` sets the goal (a 7-D state or a 3-D block
    pose; default the published (256, 256, pi/4)).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = "rgb_array", **config: Any) -> None:
        self.config = PushTConfig(**config)
        self.render_mode = render_mode
        r = self.config.resolution
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict({
            "pixels": gym.spaces.Box(0, 255, shape=(r, r, 3), dtype=np.uint8),
            "proprio": gym.spaces.Box(np.array([0, 0, -5e3, -5e3], np.float32), np.array([ARENA, ARENA, 5e3, 5e3], np.float32),
                                      dtype=np.float32),
        })
        self.goal_state = np.concatenate([[256.0, 256.0], DEFAULT_GOAL_POSE, [0.0, 0.0]])
        self._build(np.array([256.0, 400.0, 256.0, 300.0, 0.0, 0.0, 0.0]))

    # ----- physics -----
    def _build(self, state: np.ndarray) -> None:
        """A fresh space at `state`: walls, the kinematic agent and the T block."""
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 0.0  # bodies lose all velocity every step: quasi-static pushing
        # The published walls are segments of radius 2 from (5, 5) to (506, 506): inner faces at 7 and 504. We keep
        # those faces but make the walls 100 units thick, so a block squeezed by the (kinematic, unstoppable) agent
        # is pushed back into the arena instead of tunnelling through a 4-unit segment.
        lo, hi, t = 5.0 + WALL_RADIUS, 506.0 - WALL_RADIUS, 100.0
        for x0, y0, x1, y1 in [(lo - t, lo - t, lo, hi + t), (hi, lo - t, hi + t, hi + t),
                               (lo - t, lo - t, hi + t, lo), (lo - t, hi, hi + t, hi + t)]:
            space.add(pymunk.Poly(space.static_body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))

        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent_shape = pymunk.Circle(agent, AGENT_RADIUS)
        space.add(agent, agent_shape)

        # The published moment is twice the bar's (the stem's term reuses the bar's vertices): matched on purpose.
        block = pymunk.Body(1.0, 2.0 * pymunk.moment_for_poly(1.0, geo.BAR.tolist()))
        bar = pymunk.Poly(block, geo.BAR.tolist())
        stem = pymunk.Poly(block, geo.STEM.tolist())
        block.center_of_gravity = tuple(geo.COG)
        space.add(block, bar, stem)

        self._space, self._agent, self._block = space, agent, block
        self._apply_state(state)

    def _apply_state(self, state: np.ndarray) -> None:
        self._agent.position = (float(state[0]), float(state[1]))
        self._agent.velocity = (float(state[5]), float(state[6]))
        # pymunk 7 rotates about the centre of gravity when the angle is set: angle first, then position.
        self._block.angle = float(state[4])
        self._block.position = (float(state[2]), float(state[3]))
        self._block.velocity = (0.0, 0.0)
        self._block.angular_velocity = 0.0

    def _wall_penetration(self) -> float:
        """How deep (units) the block's outline reaches past the walls' inner faces; <= 0 when clear."""
        b = self._block
        pose = np.array([b.position.x, b.position.y, b.angle])
        v = geo.to_world(geo.OUTLINE, pose)
        lo, hi = WALL_FACES
        return float(max((lo - v).max(), (v - hi).max()))

    def get_state(self) -> np.ndarray:
        a, b = self._agent, self._block
        return np.array([a.position.x, a.position.y, b.position.x, b.position.y, b.angle,
                         a.velocity.x, a.velocity.y], dtype=np.float64)

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (7,) or not np.all(np.isfinite(state)):
            raise ValueError(f"Push-T state must be 7 finite floats (agent xy, block xy, angle, agent vxy), got {state!r}")
        self._build(state)

    # ----- gymnasium API -----
    def reset(self, *, seed: int | None = None, options: dict | None = None,
              state: np.ndarray | None = None, goal: np.ndarray | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        state = options.get("state", state)
        goal = options.get("goal", goal)
        if state is None:
            state = self._sample_start()
        self.set_state(state)
        if goal is not None:
            goal = np.asarray(goal, dtype=np.float64)
            if goal.shape == (3,):  # a block pose: no agent goal
                goal = np.concatenate([[np.nan, np.nan], goal, [0.0, 0.0]])
            if goal.shape != (7,):
                raise ValueError(f"goal must be a 7-D state or a 3-D block pose, got shape {goal.shape}")
            self.goal_state = goal
        return self.observe(), self._info()

    def _sample_start(self) -> np.ndarray:
        rng = self.np_random
        while True:
            agent = rng.uniform(50, 450, size=2)
            block = rng.uniform(100, 400, size=2)
            angle = rng.uniform(-np.pi, np.pi)
            outline = geo.to_world(geo.OUTLINE, np.array([*block, angle]))
            inside = outline.min() > WALL_FACES[0] + 2.0 and outline.max() < WALL_FACES[1] - 2.0
            if inside and _distance_to_polygon(agent, outline) > AGENT_RADIUS + 2.0:
                return np.array([*agent, *block, angle, 0.0, 0.0])

    def step(self, action: np.ndarray):
        a = check_action(action, 2)
        a = np.clip(a, -1.0, 1.0)
        pos = np.array(self._agent.position)
        m = self.config.target_margin
        target = np.clip(pos + self.config.action_scale * a, m, ARENA - m)
        dt = 1.0 / self.config.sim_hz
        depth = self._wall_penetration()  # the block's depth before each substep: the last kept substep's
        for _ in range(self.config.sim_hz // self.config.control_hz):
            p, v = self._agent.position, self._agent.velocity
            ax = self.config.k_p * (target[0] - p.x) - self.config.k_v * v.x
            ay = self.config.k_p * (target[1] - p.y) - self.config.k_v * v.y
            self._agent.velocity = (v.x + ax * dt, v.y + ay * dt)
            before = self.get_state()
            self._space.step(dt)
            # The kinematic agent is unstoppable and would squeeze the block through a wall. Such a substep is
            # undone and the agent halted: a block against a wall blocks the agent, as it would in the real world.
            after = self._wall_penetration()
            if after > max(PENETRATION_TOLERANCE, depth):
                before[5:7] = 0.0
                self._apply_state(before)  # the block back where it was, so `depth` still holds
            else:
                depth = after
        info = self._info(with_coverage=self.config.reward)
        return self.observe(), info.get("coverage", 0.0), False, False, info

    def observe(self) -> dict:
        """The current observation (as reset and step return it), without stepping."""
        a = self._agent
        proprio = np.array([a.position.x, a.position.y, a.velocity.x, a.velocity.y], dtype=np.float32)
        return {"pixels": self.render_at(self.config.resolution), "proprio": proprio}

    def _info(self, with_coverage: bool = True) -> dict:
        state = self.get_state()
        info: dict[str, Any] = {"state": state}
        if with_coverage or not np.all(np.isfinite(self.goal_state[:2])):
            info["coverage"] = geo.coverage(state[2:5], self.goal_state[2:5])
        if np.all(np.isfinite(self.goal_state[:2])):
            pos_err, ang_err = geo.pusht_errors(state, self.goal_state)
            info.update(position_error=pos_err, angle_error=ang_err, success=geo.pusht_success(state, self.goal_state))
        else:  # block-pose goal only: the coverage test
            info["success"] = info["coverage"] > geo.COVERAGE_SUCCESS
        return info

    # ----- rendering -----
    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.render_at(self.config.resolution)

    def render_at(self, resolution: int, draw_goal: bool = False) -> np.ndarray:
        """RGB uint8 (resolution, resolution, 3) image of the arena (y down), drawn with sub-pixel anti-aliasing."""
        return render_pusht(self.get_state(), resolution, self.goal_state[2:5] if draw_goal else None,
                            look=get_look(self.config.look), goal_region=self.goal_state[2:5])


SHIFT = 4  # cv2 fixed-point bits: 1/16-pixel vertex precision


def render_pusht(state: np.ndarray, resolution: int, goal_pose: np.ndarray | None = None,
                 look: Look | None = None, goal_region: np.ndarray | None = None) -> np.ndarray:
    """Render a Push-T state without a simulator (also used for synthetic video plans). `goal_pose`: a thin goal
    outline for figures; `look`: another camera's look (envs/pusht_looks.py; None: the project's own renderer),
    whose goal region, if it has one, is drawn at `goal_region` (a block pose)."""
    look = look or DEFAULT_LOOK
    img = np.full((resolution, resolution, 3), look.background, dtype=np.uint8)
    k = resolution / ARENA * (1 << SHIFT)

    def pts(world: np.ndarray) -> np.ndarray:
        return np.round(world * k).astype(np.int32).reshape(-1, 1, 2)

    wall = max(1, int(round(2 * WALL_RADIUS * look.wall_width * resolution / ARENA)))
    lo, hi = 5.0, 506.0
    cv2.rectangle(img, tuple(pts(np.array([lo, lo]))[0, 0]), tuple(pts(np.array([hi, hi]))[0, 0]), look.wall,
                  wall, cv2.LINE_AA, SHIFT)
    if look.goal is not None and goal_region is not None:
        region = np.asarray(goal_region, dtype=np.float64)
        if look.goal_filled:
            cv2.fillPoly(img, [pts(geo.to_world(geo.BAR, region)), pts(geo.to_world(geo.STEM, region))], look.goal,
                         cv2.LINE_AA, SHIFT)
        else:
            cv2.polylines(img, [pts(geo.to_world(geo.OUTLINE, region))], True, look.goal,
                          max(1, resolution // 64), cv2.LINE_AA, SHIFT)
    if goal_pose is not None:
        cv2.polylines(img, [pts(geo.to_world(geo.OUTLINE, goal_pose))], True, GOAL_COLOR,
                      max(1, resolution // 128), cv2.LINE_AA, SHIFT)
    pose = np.asarray(state[2:5], dtype=np.float64)
    cv2.fillPoly(img, [pts(geo.to_world(geo.BAR, pose)), pts(geo.to_world(geo.STEM, pose))], look.block,
                 cv2.LINE_AA, SHIFT)
    centre = tuple(int(c) for c in pts(np.asarray(state[:2], dtype=np.float64))[0, 0])
    radius = int(round(AGENT_RADIUS * k))
    if look.agent_outline is not None and look.outline_width > 0:
        cv2.circle(img, centre, radius, look.agent_outline, -1, cv2.LINE_AA, SHIFT)
        radius = max(1, int(round((AGENT_RADIUS - look.outline_width) * k)))
    cv2.circle(img, centre, radius, look.agent, -1, cv2.LINE_AA, SHIFT)
    return camera(img, look, np.asarray(state, dtype=np.float64).tobytes())  # a no-op without blur and noise


def _distance_to_polygon(p: np.ndarray, poly: np.ndarray) -> float:
    """Distance from p to a closed polygon's boundary, 0 when inside."""
    inside = cv2.pointPolygonTest(poly.astype(np.float32).reshape(-1, 1, 2), (float(p[0]), float(p[1])), True)
    return 0.0 if inside >= 0 else float(-inside)
