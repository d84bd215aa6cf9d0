"""Which library Task a node runs or a Task message names: from a task set file, or made from a seed.

sim_node picks tasks (``pick_task``); video_node finds the task of a Task message by its id (``find_task``) to
replay its expert segment. Task ids are ``<env>_T<horizon>_<seed>`` (gvpwm_ros.data.tasks), so a task made from
a seed is found again by re-making it.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

from gvpwm_ros.data.tasks import Task, load_taskset

_ID = re.compile(r"^(?P<env>[a-z]+)_T(?P<horizon>\d+)_(?P<seed>\d+)$")


@lru_cache(maxsize=8)
def _taskset(env: str, horizon: int, taskset_dir: str, split: str = "val") -> tuple[Task, ...]:
    tasks, _ = load_taskset(env, horizon, Path(taskset_dir) if taskset_dir else None, split=split)
    return tuple(tasks)


def task_from_seed(env: str, horizon: int, seed: int, frameskip: int = 5) -> Task:
    """The expert segment of ``seed`` as a task (what the task sets are made of); ValueError if unsuitable."""
    from gvpwm_ros.data.tasks import expert_segment  # the task sets' own maker

    task = expert_segment(env, horizon, frameskip, seed)
    if task is None:
        raise ValueError(f"seed {seed} gives no suitable {env} T={horizon} task (the block barely moves or the "
                         f"goal is already reached); try another seed")
    return task


def taskset_size(env: str, horizon: int, taskset_dir: str = "", split: str = "val") -> int:
    """The number of tasks in the task set <env>_T<horizon>; ValueError when there is no such set."""
    try:
        return len(_taskset(env, horizon, taskset_dir, split))
    except FileNotFoundError as exc:
        raise ValueError(f"no task set {env}_T{horizon} ({split} split{', ' + taskset_dir if taskset_dir else ''}): "
                         f"{exc}") from None


def task_set_index(episode: int, task_index: int, size: int, wrap: bool = False) -> int:
    """The task set index of episode ``episode`` (0-based) from ``task_index``: ``task_index + episode``, modulo the
    set's ``size`` with ``wrap`` (no episode limit: the set starts again), else ValueError beyond the set."""
    index = task_index + episode
    if wrap and size > 0 and 0 <= task_index < size:
        return index % size
    if not 0 <= index < size:
        raise ValueError(f"task index {index} is outside the task set ({size} tasks)")
    return index


def pick_task(env: str, horizon: int, episode: int, taskset_dir: str = "", task_index: int = 0,
              seed: int = -1, split: str = "val", wrap: bool = False) -> Task:
    """Episode ``episode`` (0-based): task ``task_index + episode`` of the set (with ``wrap``, modulo its size:
    past its end the set starts again), or made from ``seed + episode`` (the next suitable seed when one is
    unsuitable)."""
    if seed >= 0:
        s = seed + episode
        for candidate in range(s, s + 50):
            try:
                return task_from_seed(env, horizon, candidate)
            except ValueError:
                continue
        raise ValueError(f"no suitable {env} T={horizon} task in seeds {s}..{s + 49}")
    tasks = _taskset(env, horizon, taskset_dir, split)
    try:
        return tasks[task_set_index(episode, task_index, len(tasks), wrap)]
    except ValueError as exc:
        raise ValueError(f"{env}_T{horizon}: {exc}") from None


def find_task(task_id: str, env: str, horizon: int, taskset_dir: str = "", split: str = "val") -> Task:
    """The library Task of a Task message: looked up in the task set, else re-made from the seed in its id."""
    try:
        for task in _taskset(env, horizon, taskset_dir, split):
            if task.task_id == task_id:
                return task
    except FileNotFoundError:
        pass
    match = _ID.match(task_id)
    if not match or match["env"] != env or int(match["horizon"]) != horizon:
        raise ValueError(f"task {task_id!r} is not in the task set {env}_T{horizon} and its id does not name a "
                         f"seed (<env>_T<horizon>_<seed>)")
    return task_from_seed(env, horizon, int(match["seed"]))
