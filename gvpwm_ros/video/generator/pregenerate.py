"""`gvpwm video generate`: a task set's plans generated once, as files, as the paper generated its plans offline.

The folder's format is files.py's: OUT/<task_id>.npz (the generator's F frames, read by io.read_video and aligned
by io.load_video_plan, as the file source and video_node's video_file do) and OUT/index.json. Every task's noise
comes from the seed alone, as the generated source's does (make_video_plan(task, "generated", seed=K) makes the
same frames), so a file and an on-line plan of one seed agree. Resumable: files already there for the same
settings are kept.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gvpwm_ros.video.generator.checkpoint import cached_generator, generator_path
from gvpwm_ros.video.generator.files import FORMAT, INDEX, noise_seed
from gvpwm_ros.video.generator.plan import generate_frames
from gvpwm_ros.video.generator.schedulers import DEFAULT_SAMPLER, DEFAULT_STEPS


@functools.lru_cache(maxsize=4)
def _tasks(env: str, horizon: int, split: str) -> dict:
    from gvpwm_ros.data.tasks import load_taskset

    return {t.task_id: t for t in load_taskset(env, horizon, verify=0, split=split)[0]}


def _plan(env: str, horizon: int, split: str, task_id: str, generator: str, seed: int, steps: int,
          resolution: int, threads: int | None = None) -> tuple[np.ndarray, float]:
    """One task's frames and the seconds the generation took (what a Ray task of --backend ray runs, with as many
    torch threads as it reserved CPUs: a plan's floats depend on the thread count)."""
    if threads:
        import torch

        torch.set_num_threads(threads)
    task = _tasks(env, horizon, split)[task_id]
    start = task.make_env(resolution).observe()["pixels"]
    t0 = time.perf_counter()
    frames = generate_frames(start, task.goal_image(resolution), task.horizon, task.frameskip, env, generator,
                             noise_seed(seed), steps)
    return frames, time.perf_counter() - t0


def pregenerate(env: str, horizon: int, out: str | Path, split: str = "val", seed: int = 0, generator: str = "",
                n: int | None = None, steps: int = DEFAULT_STEPS, resolution: int = 64,
                progress: bool = True, backend: str = "local", ray_options=None) -> dict:
    """Generate the first n tasks' plans of the shipped task set <env>_T<horizon> of `split` into `out`; returns
    the index written to out/index.json. backend "ray": one plan per Ray task (ray_options: an
    eval.ray_backend.RayOptions; the checkpoint must be at the same path on every node), written here as they come."""
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be local or ray, got {backend!r}")
    from gvpwm_ros.data.tasks import load_taskset

    path = generator_path(generator, env)
    tasks, _ = load_taskset(env, horizon, verify=0, split=split)
    if n is not None:
        if not 1 <= n <= len(tasks):
            raise ValueError(f"n must be in [1, {len(tasks)}], got {n}")
        tasks = tasks[:n]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"env": env, "horizon": horizon, "split": split, "seed": seed, "generator": str(path),
                "generator_sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "sampler": DEFAULT_SAMPLER,
                "steps": steps, "resolution": resolution}
    index_path = out / INDEX
    files = {}
    if index_path.exists():
        old = json.loads(index_path.read_text())
        if old.get("settings") != settings:
            raise ValueError(f"{out} holds plans made with other settings ({index_path}); give a new --out")
        files = dict(old.get("files", {}))
    index = {"format": FORMAT, "version": 1, "settings": settings, "frames": cached_generator(path).cfg.frames,
             "files": files, "seconds_this_run": 0.0}
    index_path.write_text(json.dumps(index, indent=1) + "\n")  # before any file: a resumed run checks against it
    seconds = 0.0
    todo = []
    for task in tasks:
        files[task.task_id] = f"{task.task_id}.npz"
        if not (out / files[task.task_id]).exists():
            todo.append(task.task_id)
    args = (env, horizon, split)
    options = (str(path), seed, steps, resolution)
    if backend == "ray" and todo:
        import ray

        from gvpwm_ros.eval.ray_backend import RayOptions, connect

        ray_options = ray_options or RayOptions()
        connect(ray_options)
        remote = ray.remote(num_cpus=ray_options.cpus_per_task, num_gpus=ray_options.gpus_per_task)(_plan)
        threads = max(1, int(ray_options.cpus_per_task))
        pending = {remote.remote(*args, task_id, *options, threads): task_id for task_id in todo}
        results = _as_completed(pending)
    else:
        results = ((task_id, _plan(*args, task_id, *options)) for task_id in todo)
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=f"generate {env} T{horizon} seed {seed}",
               unit="plan", disable=not progress)
    for task_id, (frames, took) in results:
        seconds += took
        file = out / files[task_id]
        tmp = file.with_name(file.stem + ".tmp.npz")
        np.savez(tmp, frames=frames)
        tmp.replace(file)
        bar.update(1)
    bar.close()
    index.update(files=files, seconds_this_run=round(seconds, 2))  # generation time, summed over the workers
    index_path.write_text(json.dumps(index, indent=1) + "\n")
    return index



def _as_completed(pending: dict):
    """(task_id, result) of Ray object refs as they finish."""
    import ray

    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        yield pending.pop(done[0]), ray.get(done[0])
