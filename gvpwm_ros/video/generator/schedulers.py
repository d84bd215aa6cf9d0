"""The noise schedule the generator trains with and the samplers that generate with it (diffusers schedulers).

Training adds noise with DDPMScheduler; sampling runs a multistep solver built from the same schedule's config
(`from_config`), so a sampler is swapped without retraining: DPM-Solver++ (2nd order, the default: ~20 steps) or
DDIM (1st order, for comparison).
"""

from __future__ import annotations

from diffusers import DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler
from diffusers.schedulers.scheduling_utils import SchedulerMixin

from gvpwm_ros.video.generator.config import VideoGenConfig

SAMPLERS = {"dpmsolver++": DPMSolverMultistepScheduler, "ddim": DDIMScheduler}
DEFAULT_SAMPLER = "dpmsolver++"
DEFAULT_STEPS = 20


def noise_scheduler(cfg: VideoGenConfig) -> DDPMScheduler:
    """The training schedule: cfg.train_timesteps noise levels of cfg.beta_schedule, predicting cfg.prediction_type."""
    return DDPMScheduler(num_train_timesteps=cfg.train_timesteps, beta_schedule=cfg.beta_schedule,
                         prediction_type=cfg.prediction_type, clip_sample=False)


def sampler(cfg: VideoGenConfig, name: str = DEFAULT_SAMPLER) -> SchedulerMixin:
    """A sampler (a SAMPLERS key) over the training schedule."""
    if name not in SAMPLERS:
        raise ValueError(f"unknown sampler {name!r}: expected one of {', '.join(SAMPLERS)}")
    return SAMPLERS[name].from_config(noise_scheduler(cfg).config)
