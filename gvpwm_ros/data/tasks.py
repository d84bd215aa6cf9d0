"""Fixed evaluation task sets: held-out expert segments of frameskip * T env steps (reference-setups.md).

A task is a start state and the segment's T * frameskip raw actions. Replaying the actions from the start state in a
fresh simulator gives the goal state, the goal image and the segment's own frames (the oracle video plan), so the
goal is reachable in T model steps by construction. Files hold states and actions only (small, resolution-free);
images are rendered on demand at any resolution, and loading checks that the replay reproduces the stored goal.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gvpwm_ros.data.collect import SPLIT_SEED_BASE, make_policy
from gvpwm_ros.envs import make, pusht_geometry as geo

TASKSET_DIR = Path(__file__).resolve().parent.parent / "tasksets"
TASK_SEED_BASE = SPLIT_SEED_BASE["test"] + 500_000
TASK_SPLITS = {"val": TASK_SEED_BASE, "test": TASK_SEED_BASE + 200_000}
"""Task set splits and the first seed of each (plus 1000 * T): every choice of preset, model or option is made on
"val"; "test" is for reporting only. Both lie in the test split's seed range of data collection (never a training
or validation episode) and are disjoint from each other."""
SHIPPED = {"pusht": (25, 50, 80), "wall": (25, 50)}
# Push-T segments must change the pose measurably (a task whose goal equals its start measures nothing).
MIN_BLOCK_MOTION = (15.0, np.deg2rad(10.0))  # cog displacement (units) OR rotation (rad)


@dataclass
class Task:
    """One evaluation task. States are the simulator's full state (Push-T 7-D, Wall 2-D)."""

    task_id: str
    env: str
    horizon: int  # T, model steps
    frameskip: int
    seed: int
    start_state: np.ndarray
    goal_state: np.ndarray
    actions: np.ndarray  # (T * frameskip, 2) float32: the expert's raw actions, replayed to make the goal
    layout: np.ndarray = field(default_factory=lambda: np.zeros(0))  # Wall: wall_x, door_y
    look: str = "default"
    """The camera look its images are drawn in (Push-T: envs/pusht_looks.py LOOKS): start, goal and replay alike.
    Not part of the task set: `seen_through` gives the same task through another camera."""

    def seen_through(self, look: str) -> "Task":
        """The same task with its images drawn in `look` (Push-T only; "default" is the project's renderer)."""
        if look != "default" and self.env != "pusht":
            raise ValueError(f"camera looks are Push-T's; a {self.env} task has only the look 'default'")
        return dataclasses.replace(self, look=look)

    def make_env(self, resolution: int = 64):
        """A simulator reset to this task's start, layout and goal, drawing in the task's look."""
        env = make(self.env, resolution=resolution, **({"look": self.look} if self.look != "default" else {}))
        kwargs = {"layout": self.layout} if self.env == "wall" else {}
        env.reset(seed=self.seed, state=self.start_state, goal=self.goal_state, **kwargs)
        return env

    def replay(self, resolution: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """(frames (T*k + 1, R, R, 3) uint8, states (T*k + 1, S)) of the expert segment: the oracle video plan."""
        env = self.make_env(resolution)
        frames, states = [env.render_at(resolution)], [env.get_state()]
        for a in self.actions:
            obs, _, _, _, info = env.step(a)
            frames.append(obs["pixels"])
            states.append(info["state"])
        return np.stack(frames), np.stack(states)

    def goal_image(self, resolution: int = 64) -> np.ndarray:
        env = self.make_env(resolution)
        env.set_state(self.goal_state)
        return env.render_at(resolution)


def check_split(split: str) -> None:
    if split not in TASK_SPLITS:
        raise ValueError(f"unknown task split {split!r}: expected one of {', '.join(TASK_SPLITS)}")


def taskset_path(env: str, horizon: int, directory: Path | None = None, split: str = "val") -> Path:
    """A task set's file: the shipped one of `split` (tasksets/<split>/<env>_T<horizon>.npz), or <env>_T<horizon>.npz
    in a folder of one's own."""
    check_split(split)
    return (TASKSET_DIR / split if directory is None else Path(directory)) / f"{env}_T{horizon}.npz"


def expert_segment(env_name: str, horizon: int, frameskip: int, seed: int) -> Task | None:
    """Run the expert from a seeded start and cut a segment of horizon * frameskip steps, or None if unsuitable."""
    rng = np.random.default_rng(seed)
    steps = horizon * frameskip
    env = make(env_name, resolution=16, **({"reward": False} if env_name == "pusht" else {}))
    env.reset(seed=seed)
    if env_name == "wall":
        # An expert demonstration that crosses the door in exactly T model steps (start to goal).
        from gvpwm_ros.data.wall_policies import WallExpert

        policy = WallExpert(rng, env.layout, env.goal_state, steps=steps)
        warmup = 0
    else:
        policy = make_policy(env_name, "expert", env, rng)
        warmup = int(rng.integers(0, 60))  # start mid-demonstration
    state = env.get_state()
    policy.reset(state)
    for _ in range(warmup):
        state = env.step(policy.act(state))[4]["state"]
    start = state.copy()
    actions = []
    for _ in range(steps):
        action = policy.act(state).astype(np.float32)
        actions.append(action)
        state = env.step(action)[4]["state"]
    task = Task(f"{env_name}_T{horizon}_{seed}", env_name, horizon, frameskip, seed, start,
                np.zeros_like(start), np.stack(actions), np.asarray(getattr(env, "layout", np.zeros(0)), float))
    # The goal is what the stored (float32) actions reach from the start in a fresh simulator.
    _, states = task.replay(resolution=16)
    task.goal_state = states[-1]
    if env_name == "pusht":
        disp, rot = block_motion(task.start_state, task.goal_state)
        if (disp < MIN_BLOCK_MOTION[0] and rot < MIN_BLOCK_MOTION[1]) or geo.pusht_success(task.start_state,
                                                                                          task.goal_state):
            return None
    elif np.sign(task.start_state[0] - task.layout[0]) == np.sign(task.goal_state[0] - task.layout[0]):
        return None  # the expert must have crossed the wall
    return task


def block_motion(start: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """Push-T: (block cog displacement in units, |block rotation| in radians) from start to goal."""
    disp = float(np.linalg.norm(geo.cog_world(goal[2:5]) - geo.cog_world(start[2:5])))
    return disp, float(abs(geo.wrap_angle(goal[4] - start[4])))


def difficulty(tasks: list[Task]) -> dict:
    """Distribution (p10/p50/p90) of how far each task moves things: what makes one set harder than another."""
    def pct(x: list[float]) -> dict:
        return {f"p{q}": round(float(np.percentile(x, q)), 2) for q in (10, 50, 90)}

    agent = [float(np.linalg.norm(t.goal_state[:2] - t.start_state[:2])) for t in tasks]
    out = {"agent_displacement": pct(agent)}
    if tasks and tasks[0].env == "pusht":
        motion = [block_motion(t.start_state, t.goal_state) for t in tasks]
        out["block_displacement"] = pct([m[0] for m in motion])
        out["block_rotation_deg"] = pct([float(np.rad2deg(m[1])) for m in motion])
        out["start_goal_success"] = int(sum(geo.pusht_success(t.start_state, t.goal_state) for t in tasks))
    else:
        path = [float(np.linalg.norm(np.diff(t.replay(16)[1], axis=0), axis=1).sum()) for t in tasks]
        out["path_length"] = pct(path)
    return out


def make_taskset(env: str, horizon: int, n: int = 50, frameskip: int = 5, progress: bool = True,
                 split: str = "val") -> list[Task]:
    """The first n suitable expert segments from the seed range of (split, env, horizon)."""
    check_split(split)
    tasks: list[Task] = []
    first = seed = TASK_SPLITS[split] + 1000 * horizon
    bar = tqdm(total=n, desc=f"tasks {split} {env} T={horizon}", unit="task", disable=not progress)
    while len(tasks) < n:
        task = expert_segment(env, horizon, frameskip, seed)
        seed += 1
        if task is not None:
            tasks.append(task)
            bar.update(1)
        if seed > first + 50 * n:
            raise RuntimeError(f"too few suitable segments for {env} T={horizon}")
    bar.close()
    return tasks


def save_taskset(tasks: list[Task], path: Path, split: str = "val") -> dict:
    meta = {"format": "gvpwm-taskset", "version": 1, "env": tasks[0].env, "horizon": tasks[0].horizon,
            "frameskip": tasks[0].frameskip, "n": len(tasks), "split": split, "difficulty": difficulty(tasks)}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, meta=np.array(json.dumps(meta)), task_id=np.array([t.task_id for t in tasks]),
        seed=np.array([t.seed for t in tasks]), start_state=np.stack([t.start_state for t in tasks]),
        goal_state=np.stack([t.goal_state for t in tasks]), actions=np.stack([t.actions for t in tasks]),
        layout=np.stack([t.layout for t in tasks]),
    )
    return meta


def load_taskset(env: str, horizon: int, directory: Path | None = None, verify: int = 1,
                 split: str = "val") -> tuple[list[Task], dict]:
    """Load a task set (the shipped one of `split` unless `directory` is given); replay the first `verify` tasks to
    check this machine's physics."""
    path = taskset_path(env, horizon, directory, split)
    if not path.exists():
        raise FileNotFoundError(f"task set {path} not found: make it with `gvpwm data tasks --env {env} "
                                f"--horizon {horizon} --split {split}` (shipped: {SHIPPED} for {list(TASK_SPLITS)})")
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        tasks = [Task(str(z["task_id"][i]), meta["env"], meta["horizon"], meta["frameskip"], int(z["seed"][i]),
                      z["start_state"][i], z["goal_state"][i], z["actions"][i], z["layout"][i])
                 for i in range(meta["n"])]
    for task in tasks[:verify]:
        _, states = task.replay(resolution=16)
        if not np.allclose(states[-1], task.goal_state, atol=1e-6):
            raise RuntimeError(f"{path}: replaying {task.task_id} ends at {states[-1]} instead of the stored goal "
                               f"{task.goal_state}: this machine's physics differs from the one that made the set")
    return tasks, meta
