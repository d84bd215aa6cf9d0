"""The first-last-frame video generator trained here (issue 33 part 1; docs/video-generation.md).

    frames = generate_frames(o_0, o_g, horizon=25, frameskip=5, env="pusht", generator="runs/vg/model.pt", seed=0)

Parts, swappable as in diffusers: config.VideoGenConfig (architecture, frames, noise schedule), model (the UNet2DModel
denoiser), schedulers (DDPM for training, DPM-Solver++ or DDIM for sampling), pipeline (model + sampler -> frames),
checkpoint (save, load, the shipped path), clips and demos (training data), train (`gvpwm video train`), plan (a plan
from a checkpoint), pregenerate (`gvpwm video generate`). Heavy imports (torch, diffusers) load with the submodules.
"""
