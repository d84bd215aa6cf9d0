"""`gvpwm eval run --backend ray`: one episode per Ray task on a cluster (or a local Ray instance), the same records.

Each Ray worker is an actor that builds the planner once (runner._init_worker, as a local pool process does) and
runs episodes (runner._run_one), so a record is the one the local pool makes for that task and seed. Episodes go
out as actors become free; results are yielded as they come back, for runner.run_eval to append to the JSONL file
(resumable as ever). An actor that dies (its process killed, its node lost) costs its episode one retry on a fresh
actor; a second death is yielded as a failure, which run_eval writes to the run's .failed.jsonl (not an episode:
a later run tries it again).

    ray start --head --num-cpus 16                     # on the head node; workers: ray start --address HEAD:6379
    gvpwm eval run --backend ray --address auto ...    # from any node of the cluster (docs/cluster.md)
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

RETRIES = 1  # an episode whose actor died is run once more on a fresh actor


@dataclass
class RayOptions:
    address: str | None = None
    """A running cluster ("auto", "HOST:6379", "ray://HOST:10001"); None: a local instance on this host."""
    cpus_per_task: float = 1.0
    """CPUs reserved per actor (each runs one episode at a time with one torch thread)."""
    gpus_per_task: float = 0.0
    """GPUs reserved per actor (fractions share one GPU)."""


class EpisodeWorker:
    """A Ray actor: the planner of one setting, built once, then one episode per call."""

    def __init__(self, spec_dict: dict) -> None:
        from gvpwm_ros.eval import runner

        runner._init_worker(spec_dict)

    def run(self, task_id: str) -> dict:
        from gvpwm_ros.eval import runner

        return runner._run_one(task_id)

    def pid(self) -> int:
        return os.getpid()


def connect(options: RayOptions, num_cpus: int | None = None) -> None:
    """ray.init for this process: the given cluster, else a local instance on the loopback without dashboard or
    usage reporting (nothing leaves the host)."""
    import ray

    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if options.address:
        ray.init(address=options.address, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)


def run_episodes(spec_dict: dict, task_ids: list[str], workers: int, options: RayOptions) -> Iterator[dict]:
    """Yield one record per task id (in completion order): an episode's record, or for a task whose actor died
    twice {"task_id", "failed": True, "error"}."""
    import ray
    from ray.exceptions import RayActorError

    connect(options, num_cpus=None if options.address else max(workers, 1))
    actor_class = ray.remote(num_cpus=options.cpus_per_task, num_gpus=options.gpus_per_task,
                             max_restarts=0)(EpisodeWorker)
    todo = list(reversed(task_ids))  # popped from the end: in the given order
    attempts: dict[str, int] = {}
    running: dict = {}  # ObjectRef -> (task_id, actor)
    actors = [actor_class.remote(spec_dict) for _ in range(min(workers, len(task_ids)))]
    try:
        free = list(actors)
        while todo or running:
            while todo and free:
                actor, task_id = free.pop(), todo.pop()
                running[actor.run.remote(task_id)] = (task_id, actor)
            done, _ = ray.wait(list(running), num_returns=1)
            task_id, actor = running.pop(done[0])
            try:
                record = ray.get(done[0])
            except RayActorError as exc:  # the actor is gone: a fresh one, and the episode again (once)
                attempts[task_id] = attempts.get(task_id, 0) + 1
                actors.remove(actor)
                replacement = actor_class.remote(spec_dict)
                actors.append(replacement)
                free.append(replacement)
                if attempts[task_id] <= RETRIES:
                    todo.append(task_id)
                else:
                    yield {"task_id": task_id, "failed": True, "error": f"{type(exc).__name__}: {exc}"[:2000]}
                continue
            free.append(actor)
            yield record
    finally:
        for actor in actors:
            ray.kill(actor)
