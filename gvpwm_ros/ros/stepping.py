"""sim_node's episode logic without ROS: which command runs, when a command is stale, and what was executed.

``Episode`` owns the simulator of one task. Lockstep: ``execute(chunk)`` runs one model step (frameskip env
steps) of exactly the float32 actions of the command, converted to float64 as run_episode converts the planner's
float32 output, so the trajectory is the in-process evaluation's. Real time: ``tick()`` runs one env step with
the action of the latest command (its next action, or its last one held when it has run out).
"""

from __future__ import annotations

import numpy as np

from gvpwm_ros.data.tasks import Task
from gvpwm_ros.ros.convert import EpisodeStatusData


class Episode:
    def __init__(self, task: Task, resolution: int) -> None:
        self.task, self.k = task, task.frameskip
        self.env = task.make_env(resolution)
        self.step = 0  # model steps executed
        self.env_step = 0
        self.info: dict = {}
        self.command: np.ndarray | None = None  # real time: the latest accepted chunk, and the env step it began
        self.command_start = 0
        self.command_stamps = None
        self.executed: list[np.ndarray] = []  # real time: the env actions of the running model step
        self.held = 0
        self.ended = False  # set by sim_node when the episode is over (done, or aborted by a reset)
        # What a planner that starts mid-episode needs (sim_node's episode_history service): each model step's
        # observation as published (stamp, pixels, proprio) and each executed chunk. At most max_horizon + 1 of
        # 64 px frames: bounded by the task's checked horizon.
        self.observations: list[tuple[object, np.ndarray, np.ndarray]] = []
        self.executed_chunks: list[np.ndarray] = []

    @property
    def done(self) -> bool:
        return self.step >= self.task.horizon

    def observe(self) -> dict:
        return self.env.observe()

    def execute(self, chunk: np.ndarray) -> None:
        """Lockstep: one model step of the command's actions."""
        assert not self.done and chunk.shape == (self.k, 2)
        for action in np.asarray(chunk, dtype=np.float64):
            _, _, _, _, self.info = self.env.step(action)
        self.executed_chunks.append(np.array(chunk, dtype=np.float32))
        self.step += 1
        self.env_step += self.k

    # --- real time -------------------------------------------------------------------------------------
    def accept(self, chunk: np.ndarray, stamps=None) -> None:
        """Real time: ``chunk`` is the command from now on; ``stamps`` (anything, e.g. the observation it answers
        and when it was taken up) is kept with it as ``command_stamps``."""
        self.command, self.command_start = np.asarray(chunk, dtype=np.float64), self.env_step
        self.command_stamps = stamps

    def tick(self) -> bool:
        """Real time: one env step; True when it completed a model step (then ``executed`` holds its actions)."""
        j = self.env_step - self.command_start
        if self.command is not None and j < len(self.command):
            action = self.command[j]
        else:  # no fresh action: hold the latest command's last one (standing still before any command)
            action = self.command[-1] if self.command is not None else np.zeros(2)
            self.held += 1
        _, _, _, _, self.info = self.env.step(action)
        self.executed.append(action)
        self.env_step += 1
        if self.env_step % self.k == 0:
            self.step += 1
            return True
        return False

    def take_executed(self) -> np.ndarray:
        chunk, self.executed = np.stack(self.executed), []
        self.executed_chunks.append(chunk.astype(np.float32))
        return chunk

    def log_observation(self, stamp, obs: dict) -> None:
        """The observation of the current step, as published (once per step; re-sends are the same)."""
        self.observations.append((stamp, obs["pixels"].copy(), np.asarray(obs["proprio"], dtype=np.float64)))

    def status(self, rejected: int = 0, last_rejection: str = "", stale: int = 0, held: int = 0) -> EpisodeStatusData:
        info = self.info
        coverage = float(info.get("coverage", 0.0))
        return EpisodeStatusData(
            task_id=self.task.task_id, step_index=self.step, done=self.done, success=bool(info.get("success", False)),
            position_error=float(info.get("position_error", 0.0)), angle_error_rad=float(info.get("angle_error", 0.0)),
            coverage=coverage, rejected_messages=rejected, last_rejection=last_rejection, stale_commands=stale,
            held_actions=held)
