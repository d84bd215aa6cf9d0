"""A plan from a checkpoint: what the `generated` source, video_node and `gvpwm video generate` call."""

from __future__ import annotations

import numpy as np

from gvpwm_ros.video.generator.checkpoint import cached_generator, generator_path
from gvpwm_ros.video.generator.pipeline import FirstLastFramePipeline, align_to_steps
from gvpwm_ros.video.generator.schedulers import DEFAULT_STEPS


def generate_frames(start: np.ndarray, goal: np.ndarray, horizon: int, frameskip: int, env: str,
                    generator: str = "", seed: int = 0, steps: int = DEFAULT_STEPS) -> np.ndarray:
    """(F, R, R, 3) uint8: the generator's frames from `start` to `goal` over horizon x frameskip env steps.
    `generator`: a checkpoint path, empty for the shipped gvpwm_ros/checkpoints/<env>_videogen.pt."""
    path = generator_path(generator, env)
    model = cached_generator(path)
    if model.cfg.env != env:
        raise ValueError(f"{path} generates {model.cfg.env} plans, not {env}")
    return FirstLastFramePipeline(model)(start, goal, horizon, frameskip, seed, steps)


def generate_env_step_frames(start: np.ndarray, goal: np.ndarray, horizon: int, frameskip: int, env: str,
                             generator: str = "", seed: int = 0, steps: int = DEFAULT_STEPS) -> np.ndarray:
    """(T x frameskip + 1, R, R, 3) uint8: generate_frames blended to one frame per env step (the video sources'
    frames; subsampled at the frame skip they are align.temporal_align of the F frames)."""
    frames = generate_frames(start, goal, horizon, frameskip, env, generator, seed, steps)
    return align_to_steps(frames, horizon, frameskip, 1)


def render_state(env: str, state: np.ndarray, resolution: int, layout: np.ndarray | None = None,
                 look: str = "default") -> np.ndarray:
    """(R, R, 3) uint8: the observation a simulator reset to `state` (and Wall's `layout`) shows, as sim_node's first
    observation of a task is: the start image of a Task message, which carries the start state but no image."""
    from gvpwm_ros.envs import make

    sim = make(env, resolution=resolution, **({"look": look} if look != "default" else {}))
    state = np.asarray(state, dtype=np.float64)
    if env == "wall":
        if layout is None or len(layout) != 2:
            raise ValueError("a Wall start image needs the task's layout (wall_x, door_y)")
        sim.reset(state=state, goal=state, layout=np.asarray(layout, dtype=np.float64))
    else:
        sim.reset(state=state)
    return sim.observe()["pixels"]
