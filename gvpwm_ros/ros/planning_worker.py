"""planner_node's machinery without ROS: the observation history it keeps and the thread its solves run in.

The node's executor only converts and validates messages; a solve (seconds with the paper's settings) runs in
``PlanningWorker``'s thread, so shutdown, a new task or a new video plan are handled while it runs. A job names
the problem generation it was made for: a result that arrives after the task or the plan changed is dropped.
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from gvpwm_ros.envs import ENV_NAMES
from gvpwm_ros.planning.base import History, PlanningProblem, PlanResult

HISTORY = 3  # observations the planner is given, as gvpwm_ros.eval.episode.run_episode gives them


class StampPairs:
    """Observation images and proprioception meet here, matched by their header stamp (nanoseconds).

    At most ``keep`` halves wait for their partner; beyond that the one that arrived first goes (by arrival, not by
    stamp: halves stamped far in the future or the past must not stay and push out the current ones)."""

    def __init__(self, keep: int = 8) -> None:
        self.keep, self.halves = keep, {}

    def add(self, stamp_ns: int, kind: str, value) -> dict | None:
        """Add one half; the pair ({kind: value} of both kinds) once both arrived, else None."""
        half = self.halves.pop(stamp_ns, {})  # re-inserted: the newest arrival
        half[kind] = value
        if len(half) == 2:
            return half
        self.halves[stamp_ns] = half
        while len(self.halves) > self.keep:  # halves whose partner never came, oldest arrival first
            del self.halves[next(iter(self.halves))]
        return None


def align_plan(frames: np.ndarray, stride: int, horizon: int, frameskip: int) -> np.ndarray:
    """A received video plan as PlanningProblem.video_plan: (T + 1) frames at the frame skip. It must span the task
    exactly, start to goal (T x frameskip env steps); ValueError otherwise."""
    from gvpwm_ros.ros.limits import check_plan_size
    from gvpwm_ros.video.align import temporal_align

    check_plan_size(len(frames), stride, horizon, frameskip)
    return temporal_align(frames, stride, frameskip, horizon)


def imagined_frames(planner) -> np.ndarray | None:
    """The last solve's imagined latents z_{t+1..T}, decoded to (n, R, R, 3) uint8 images, where the planner keeps
    them (GVP-WM) and its world model has a decoder; else None."""
    solution, model = getattr(planner, "solution", None), getattr(planner, "world_model", None)
    if solution is None or not hasattr(model, "decode"):
        return None
    return model.decode(solution["Z"]).cpu().numpy()


class ObservationHistory:
    """The observations received and the action chunks sent for one task, by model step.

    ``history(step)`` is what run_episode passes to the planner at that step: the last (up to 3) observations
    ending at ``step`` and the chunks executed between them, taken only over consecutive steps whose chunk is
    known (after a planner restart mid-episode the history starts again at the first observation seen).
    """

    def __init__(self, frameskip: int, keep: int = HISTORY) -> None:
        self.frameskip, self.keep = frameskip, keep
        self.pixels: dict[int, np.ndarray] = {}
        self.proprio: dict[int, np.ndarray] = {}
        self.actions: dict[int, np.ndarray] = {}

    def add_observation(self, step: int, pixels: np.ndarray, proprio: np.ndarray) -> None:
        """Keep the observation of ``step``; ValueError (nothing kept) when its image or proprioception has another
        shape than those already held (they could not be stacked into one History)."""
        pixels, proprio = np.array(pixels), np.asarray(proprio, dtype=np.float64)
        for name, table, value in (("image", self.pixels, pixels), ("proprioception", self.proprio, proprio)):
            other = next((v for s, v in table.items() if s != step), None)
            if other is not None and other.shape != value.shape:
                raise ValueError(f"{name} of step {step} has shape {value.shape}, the history holds {other.shape}")
        self.pixels[step], self.proprio[step] = pixels, proprio
        self._forget(step)

    def add_action(self, step: int, chunk: np.ndarray) -> None:
        """The chunk sent for ``step`` (what the simulator executes between observations step and step + 1)."""
        self.actions[step] = np.asarray(chunk, dtype=np.float64)
        self._forget(step)

    def _forget(self, newest: int) -> None:
        for table in (self.pixels, self.proprio, self.actions):
            for old in [s for s in table if s <= newest - self.keep - 1]:
                del table[old]

    def history(self, step: int) -> History:
        steps = [step]
        while len(steps) < self.keep and steps[0] - 1 in self.pixels and steps[0] - 1 in self.actions:
            steps.insert(0, steps[0] - 1)
        k_actions = [self.actions[s] for s in steps[:-1]]
        actions = np.stack(k_actions) if k_actions else np.zeros((0, self.frameskip, 2))
        return History(np.stack([self.pixels[s] for s in steps]), np.stack([self.proprio[s] for s in steps]), actions)


@dataclass
class ProblemSpec:
    """What the worker builds a planner for: the task's env and horizon, and the planning problem."""

    generation: int
    env: str
    horizon: int
    problem: PlanningProblem


@dataclass
class Job:
    generation: int
    task_id: str
    step: int
    history: History
    observation_stamp: object  # builtin_interfaces/Time, echoed in the command
    received_s: float = field(default_factory=time.perf_counter)
    replay: tuple = ()
    """(step, History, executed chunk) of the steps before `step`, solved first in order by a planner that starts
    mid-episode (recover_history): its warm starts and random draws then are the uninterrupted planner's."""


def recover_history(frameskip: int, pixels: list[np.ndarray], proprio: list[np.ndarray],
                    executed: list[np.ndarray]) -> tuple[ObservationHistory, tuple]:
    """A mid-episode start's history and replay from an episode's observations of steps 0..n and the chunks executed
    in steps 0..n-1 (sim_node's episode_history): the ObservationHistory as it stands at step n, and the
    (step, History, executed chunk) of steps 0..n-1, each the history the planner had at that step."""
    if len(pixels) != len(proprio) or len(executed) != len(pixels) - 1 or not pixels:
        raise ValueError(f"an episode history needs n + 1 observations and n executed chunks, got {len(pixels)} "
                         f"images, {len(proprio)} proprioception and {len(executed)} chunks")
    history, replay = ObservationHistory(frameskip), []
    for step, (image, values) in enumerate(zip(pixels, proprio)):
        history.add_observation(step, image, values)
        if step < len(executed):
            chunk = np.asarray(executed[step], dtype=np.float64)
            if chunk.shape != (frameskip, 2):
                raise ValueError(f"executed chunk of step {step} has shape {chunk.shape}, expected ({frameskip}, 2)")
            replay.append((step, history.history(step), chunk))
            history.add_action(step, chunk)
    return history, tuple(replay)


def method_uses_video(method: str, ablation: str = "", overrides: dict | None = None, preset: str = "tuned") -> bool:
    """Whether a planner configuration needs the video plan (gvpwm unless its video guidance is ablated; unipi).
    An unknown preset is a ValueError here, when the node starts, not at its first task."""
    from gvpwm_ros.planning.config import check_preset

    check_preset(preset)
    if method == "unipi":
        return True
    if method != "gvpwm":
        return False
    import dataclasses

    from gvpwm_ros.planning.config import GVPWMConfig, with_ablation

    config = with_ablation(GVPWMConfig(), ablation) if ablation else GVPWMConfig()  # presets keep the video terms
    known = {f.name for f in dataclasses.fields(config)}
    return dataclasses.replace(config, **{k: v for k, v in (overrides or {}).items() if k in known}).uses_video


def parse_prepare(text: str) -> tuple[str, int] | None:
    """planner_node's prepare parameter, "env:horizon", as (env, horizon); None when empty; ValueError otherwise."""
    if not text:
        return None
    env, sep, horizon = text.partition(":")
    if not sep or env not in ENV_NAMES or not horizon.isdigit() or int(horizon) < 1:
        raise ValueError(f"prepare must be env:horizon with env one of {', '.join(ENV_NAMES)} and a positive "
                         f"horizon, e.g. pusht:25; got {text!r}")
    return env, int(horizon)


def parse_overrides(text: str) -> dict:
    """planner_node's planner_overrides parameter (a JSON object) as a dict; ValueError with the reason."""
    try:
        value = json.loads(text or "{}")
    except json.JSONDecodeError as exc:
        raise ValueError(f"planner_overrides must be a JSON object, got {text!r}: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"planner_overrides must be a JSON object, got {text!r}")
    return value


class BuildError(RuntimeError):
    """The planner could not be built or reset for a problem (reported to on_error like any failure)."""


class PlanningWorker:
    """One thread that owns the planner: builds it for a problem, resets it, and runs the latest job.

    ``make_planner(env, horizon)`` builds a planner (called again only when env or horizon change);
    ``on_result(job, result, seconds)`` and ``on_error(job, message, traceback_text, fatal)`` are called from the
    thread; fatal: the planner could not be built or reset for the problem (a configuration error such as a missing
    checkpoint; job may then be None). A new problem is prepared as soon as it is set, before its first job.
    Only the newest job waits: a job submitted while another waits replaces it (receding horizon plans for
    the newest observation).
    """

    def __init__(self, make_planner: Callable[[str, int], object],
                 on_result: Callable[[Job, PlanResult, float], None], on_error: Callable[[Job, str, str, bool], None],
                 name: str = "planning-worker", prebuilt: tuple[tuple[str, int], object] | None = None) -> None:
        """prebuilt: ((env, horizon), planner) already built for that setting (planner_node's prepare)."""
        self._make_planner, self._on_result, self._on_error = make_planner, on_result, on_error
        self._lock = threading.Condition()
        self._spec: ProblemSpec | None = None
        self._job: Job | None = None
        self._stopping = False
        self.busy = False
        self._planner, self._built_for, self._reset_generation, self._failed_generation = None, None, None, None
        if prebuilt is not None:
            self._built_for, self._planner = prebuilt
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # --- called from the executor ---------------------------------------------------------------------
    def set_problem(self, spec: ProblemSpec) -> None:
        with self._lock:
            self._spec, self._job = spec, None
            self._lock.notify()

    def submit(self, job: Job) -> Job | None:
        """Queue ``job``; returns the job it replaced (one that was waiting, never to be run), else None."""
        with self._lock:
            replaced, self._job = self._job, job
            self._lock.notify()
        return replaced

    def current_generation(self) -> int | None:
        with self._lock:
            return None if self._spec is None else self._spec.generation

    def stop(self, timeout: float = 0.0) -> bool:
        """Ask the thread to stop; True when it did within ``timeout`` (a running solve is not interrupted)."""
        with self._lock:
            self._stopping = True
            self._lock.notify()
        self._thread.join(timeout)
        return not self._thread.is_alive()

    # --- the thread ------------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._lock:
                while self._idle():
                    self._lock.wait()
                if self._stopping:
                    return
                job, spec, self._job = self._job, self._spec, None
                self.busy = True
            try:  # a new problem is prepared (planner built, reset) at once, before its first observation comes
                if spec.generation == self._failed_generation:
                    continue
                try:
                    self._prepare(spec)
                except Exception as exc:  # no planner for this task (e.g. no checkpoint): a configuration error
                    self._failed_generation = spec.generation
                    raise BuildError(f"cannot build or reset the planner for {spec.env} T={spec.horizon}: "
                                     f"{type(exc).__name__}: {exc}") from exc
                if job is None or job.generation != spec.generation:
                    continue  # nothing to plan yet, or a job made for an older task or plan
                t0 = time.perf_counter()
                replay_diff = 0.0
                for step, history, executed in job.replay:  # a mid-episode start: the solves it missed, in order
                    actions = np.asarray(self._planner.plan(history, step).actions, dtype=np.float64)
                    replay_diff = max(replay_diff, float(np.abs(actions - executed).max()))
                result = self._planner.plan(job.history, job.step)
                if job.replay:
                    result.info.update(recovered_steps=len(job.replay), replay_max_abs_diff=replay_diff)
                seconds = time.perf_counter() - t0
                if self.current_generation() == job.generation:  # the task or plan did not change meanwhile
                    self._on_result(job, result, seconds)
            except BuildError as exc:
                self._on_error(job, str(exc), "", True)
            except Exception as exc:  # a planner error must not kill the node: report it and wait for the next
                self._on_error(job, f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=6), False)
            finally:
                self.busy = False

    def _idle(self) -> bool:
        """Nothing to do: no problem yet, or the problem is prepared and no job waits (called under the lock)."""
        if self._stopping:
            return False
        done = (self._reset_generation, self._failed_generation)  # prepared, or tried in vain: not again
        return self._spec is None or (self._job is None and self._spec.generation in done)

    def _prepare(self, spec: ProblemSpec) -> None:
        if self._planner is None or self._built_for != (spec.env, spec.horizon):
            self._planner, self._reset_generation = None, None
            self._planner = self._make_planner(spec.env, spec.horizon)
            self._built_for = (spec.env, spec.horizon)
        if self._reset_generation != spec.generation:
            self._planner.reset(spec.problem)
            self._reset_generation = spec.generation

    @property
    def planner(self):
        return self._planner
