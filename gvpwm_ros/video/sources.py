"""Named video-plan sources: where the plan that GVP-WM grounds (and UniPi follows) comes from.

Every source makes the env-step frames of a task's segment (frame 0 the start observation, frame T * k the goal,
k the task's frame skip) and `make_video_plan` aligns them to the model's frame skip. Sources:

- oracle: the expert's own frames, replayed in the simulator (the paper's ORACLE, in-distribution).
- mb3, mb5, mb10: the oracle frames with motion blur MB-k (`blur.motion_blur`: centred window of k env-step frames,
  before subsampling; start and goal kept sharp).
- teleport, bilocation, morph, rigid_violation: synthetic stand-ins for the zero-shot generator's failure modes,
  rendered from edited expert states (`corrupt`); each takes a severity in [0, 1], default 0.5. Wall has no block,
  so morph is Push-T only, and Wall's rigid violation is the dot passing through the wall.
- generated: the plan of a first-last-frame video diffusion model trained here (gvpwm_ros.video.generator), made
  from the task's start observation and goal image only, never from its expert segment; `generator` names the
  checkpoint (empty: the shipped gvpwm_ros/checkpoints/<env>_videogen.pt), the seed its noise. Its F frames
  (start and goal exact) are blended to env-step frames by align.temporal_align like any generated video.

Externally generated videos (e.g. Wan2.1) enter through `gvpwm_ros.video.io.load_video_plan` instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from gvpwm_ros.data.tasks import Task
from gvpwm_ros.video.align import temporal_align
from gvpwm_ros.video.blur import motion_blur
from gvpwm_ros.video.corrupt import CORRUPTIONS, check_severity
from gvpwm_ros.video.render import render_scenes, scenes_from_states

DEFAULT_SEVERITY = 0.5


@dataclass
class VideoPlan:
    """A video plan for one task, aligned to the model's frame skip, with the frames it was made from."""

    frames: np.ndarray
    """(T + 1, R, R, 3) uint8, one per model step from start to goal: PlanningProblem.video_plan."""
    raw_frames: np.ndarray
    """(N, R, R, 3) uint8 as the source made them (env-step frames for the built-in sources), for publishing."""
    frame_stride: float
    """Env steps between consecutive raw frames (1 for the built-in sources)."""
    frameskip: int
    """Env steps between consecutive aligned frames (the world model's frame skip)."""
    source: str
    """Source name (a SOURCES key, or file:<name> for an imported video)."""
    severity: float | None = None
    """Corruption severity in [0, 1]; None for sources without one."""
    seed: int = 0
    """Seed the source drew its random choices from."""
    task_id: str = ""

    @property
    def horizon(self) -> int:
        """T, model steps from the first aligned frame to the last."""
        return len(self.frames) - 1


@dataclass(frozen=True)
class VideoSource:
    """One entry of SOURCES."""

    name: str
    description: str
    envs: tuple[str, ...]
    """Envs the source applies to."""
    uses_severity: bool
    make: Callable[..., np.ndarray]
    """(task, resolution, severity, rng) -> (T * k + 1, R, R, 3) uint8 env-step frames; a generator source also
    takes generator= (a checkpoint path, empty for the shipped one)."""
    uses_generator: bool = False


def _oracle(task: Task, resolution: int, severity: float, rng: np.random.Generator) -> np.ndarray:
    return task.replay(resolution)[0]


def _blurred(k: int) -> Callable[[Task, int, float, np.random.Generator], np.ndarray]:
    def make(task: Task, resolution: int, severity: float, rng: np.random.Generator) -> np.ndarray:
        return motion_blur(task.replay(resolution)[0], k)
    return make


def _corrupted(name: str) -> Callable[[Task, int, float, np.random.Generator], np.ndarray]:
    fn = CORRUPTIONS[name][0]

    def make(task: Task, resolution: int, severity: float, rng: np.random.Generator) -> np.ndarray:
        _, states = task.replay(resolution)
        scenes = fn(task.env, scenes_from_states(task.env, states), severity, rng)
        return render_scenes(task.env, scenes, resolution, task.layout if task.env == "wall" else None)
    return make


def _generated(task: Task, resolution: int, severity: float, rng: np.random.Generator,
               generator: str = "") -> np.ndarray:
    from gvpwm_ros.video.generator.plan import generate_env_step_frames

    start = task.make_env(resolution).observe()["pixels"]  # the start observation, as the planner's first
    return generate_env_step_frames(start, task.goal_image(resolution), task.horizon, task.frameskip, task.env,
                                    generator, seed=int(rng.integers(2 ** 31)))


_DESCRIPTIONS = {
    "teleport": "the agent jumps to its goal position for a run of frames, then snaps back",
    "bilocation": "a ghost copy of the agent further along its trajectory",
    "morph": "the block's stem shrinks and its colour drifts, then returns",
    "rigid_violation": "the agent moves straight through the block (Push-T) or the wall (Wall)",
}

SOURCES: dict[str, VideoSource] = {
    "oracle": VideoSource("oracle", "the expert segment's own frames", ("pusht", "wall"), False, _oracle),
    **{f"mb{k}": VideoSource(f"mb{k}", f"oracle with motion blur over {k} env-step frames (MB-{k})",
                             ("pusht", "wall"), False, _blurred(k)) for k in (3, 5, 10)},
    **{name: VideoSource(name, _DESCRIPTIONS[name], envs, True, _corrupted(name))
       for name, (_, envs) in CORRUPTIONS.items()},
    "generated": VideoSource("generated", "a first-last-frame video diffusion model's plan from the start "
                             "observation and the goal image (gvpwm video train)", ("pusht", "wall"), False,
                             _generated, uses_generator=True),
}


LOOK_SOURCES = ("oracle", "mb3", "mb5", "mb10", "generated")
"""Sources that draw a task seen through another camera's look (Task.look): the replays, blurred or not, and the
generator (which starts from the task's start image); the synthetic corruptions redraw scenes in the own look."""


def make_video_plan(task: Task, source: str, resolution: int = 64, frameskip: int = 5,
                    severity: float | None = None, seed: int = 0, generator: str = "") -> VideoPlan:
    """The video plan of `source` for `task`, aligned to `frameskip`; deterministic given the seed. `generator`:
    the checkpoint of the generated source (empty: the shipped one)."""
    if source not in SOURCES:
        raise ValueError(f"unknown video source {source!r}: expected one of {', '.join(SOURCES)}")
    spec = SOURCES[source]
    if task.env not in spec.envs:
        raise ValueError(f"video source {source!r} applies to {', '.join(spec.envs)}, not {task.env}")
    if spec.uses_severity:
        severity = check_severity(DEFAULT_SEVERITY if severity is None else severity)
    elif severity is not None:
        raise ValueError(f"video source {source!r} has no severity (only {', '.join(_DESCRIPTIONS)} do)")
    if generator and not spec.uses_generator:
        raise ValueError(f"video source {source!r} takes no generator (only generated does)")
    if task.look != "default" and source not in LOOK_SOURCES:
        raise ValueError(f"video source {source!r} draws in the project's own look only; a task seen through the "
                         f"{task.look!r} look takes {', '.join(LOOK_SOURCES)}")
    steps = len(task.actions)
    if frameskip < 1 or steps % frameskip:
        raise ValueError(f"frameskip {frameskip} must divide the task's {steps} env steps")
    rng = np.random.default_rng(seed)
    options = {"generator": generator} if spec.uses_generator else {}
    raw = spec.make(task, resolution, 0.0 if severity is None else severity, rng, **options)
    frames = temporal_align(raw, 1, frameskip, steps // frameskip)
    return VideoPlan(frames, raw, 1.0, frameskip, source, severity, seed, task.task_id)
