"""What each node reports on /diagnostics, decided without ROS: the level (OK / WARN / ERROR), the reason and the
counters of one DiagnosticStatus per node.

The nodes fill a plain health record (``SimHealth``, ``VideoHealth``, ``PlannerHealth``) and publish what
``sim_report`` / ``video_report`` / ``planner_report`` return (gvpwm_ros.ros.node.Diagnostics turns a ``Report``
into a diagnostic_msgs/DiagnosticArray, once a second on a steady clock). The worst condition sets the level; the
message names every condition at that level, "; "-separated. Rejected inputs and stale commands are a WARN while
the last one is under RECENT_S old; the counters stay in the key-values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels (bytes)
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
RECENT_S = 10.0
"""A rejection or a stale command this many seconds old or less makes the status WARN."""
STALL_S = 30.0
"""Lockstep sim_node: no command for the latest observation for this long is a WARN (a stalled planner)."""
CONTROL_HZ = 10.0
"""Env steps per simulated second, Push-T and Wall (their metadata render_fps): a model step is frameskip / 10 s."""


@dataclass
class Report:
    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES[self.level]


def combine(conditions: list[tuple[int, str]], ok_message: str, values: dict) -> Report:
    """The worst of ``conditions`` (level, reason); every reason at that level in the message. None: OK."""
    worst = max((level for level, _ in conditions), default=OK)
    reasons = [reason for level, reason in conditions if level == worst]
    message = "; ".join(reasons) if worst != OK and reasons else ok_message
    return Report(worst, message, {k: _text(v) for k, v in values.items()})


def _text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _recent(conditions: list, count: int, age_s: float | None, what: str, last: str = "") -> None:
    """A WARN for ``count`` events of ``what`` when the last one is at most RECENT_S old."""
    if count > 0 and age_s is not None and age_s <= RECENT_S:
        conditions.append((WARN, f"{count} {what} (last {age_s:.0f} s ago{': ' + last if last else ''})"))


@dataclass
class InputHealth:
    """The counters every node keeps of its inputs."""
    rejected: int = 0
    last_rejection: str = ""
    rejection_age_s: float | None = None
    """Seconds since the last rejection; None: none yet."""


@dataclass
class SimHealth(InputHealth):
    mode: str = "lockstep"
    waiting_for_subscribers: int = 0
    """Observation subscribers still missing before the first episode starts (0: not waiting)."""
    task_id: str = ""
    step: int = 0
    horizon: int = 0
    episode: int = 0
    """The running (or last) episode, 1-based; 0: none started yet."""
    episode_ended: bool = False
    success: bool = False
    episodes_done: int = 0
    episodes: int = 0
    stale: int = 0
    stale_age_s: float | None = None
    held_actions: int = 0
    sim_time_s: float = 0.0
    waiting_for_command_s: float | None = None
    """Lockstep: seconds since the latest observation was sent without a command answering it (None: not waiting)."""


def sim_report(h: SimHealth) -> Report:
    conditions: list[tuple[int, str]] = []
    if h.episode == 0:
        if h.waiting_for_subscribers > 0:
            conditions.append((WARN, f"waiting for {h.waiting_for_subscribers} more observation subscriber(s) "
                                     "(a planner) before the first episode"))
        ok = "starting the first episode"
    elif h.episode_ended:
        ok = (f"episode {h.episode} ({h.task_id}) over: {'success' if h.success else 'no success'}; "
              + ("all episodes done" if h.episodes and h.episodes_done >= h.episodes else "waiting for the next"))
    else:
        ok = f"episode {h.episode} ({h.task_id}, {h.mode}): step {h.step}/{h.horizon}"
    if (h.waiting_for_command_s is not None and h.waiting_for_command_s > STALL_S and h.episode
            and not h.episode_ended):
        conditions.append((WARN, f"no command for the observation of step {h.step} for "
                                 f"{h.waiting_for_command_s:.0f} s"))
    _recent(conditions, h.rejected, h.rejection_age_s, "rejected command(s)", h.last_rejection)
    _recent(conditions, h.stale, h.stale_age_s, "stale command(s)")
    values = {"mode": h.mode, "task_id": h.task_id, "episode": h.episode, "step": h.step, "horizon": h.horizon,
              "episodes_done": h.episodes_done, "sim_time_s": h.sim_time_s, "rejected_messages": h.rejected,
              "last_rejection": h.last_rejection, "stale_commands": h.stale, "held_actions": h.held_actions}
    return combine(conditions, ok, values)


@dataclass
class VideoHealth(InputHealth):
    source: str = ""
    task_id: str = ""
    """The latest task received ("" none)."""
    served: bool = False
    """Whether the latest task got its plan."""
    waiting_for_observation: bool = False
    """The latest task's plan waits for its first observation (source generated)."""
    plans: int = 0
    last_plan_s: float = 0.0
    """Seconds the latest plan took to make."""


def video_report(h: VideoHealth) -> Report:
    conditions: list[tuple[int, str]] = []
    if not h.task_id:
        conditions.append((WARN, "waiting for a task"))
    elif h.waiting_for_observation:
        conditions.append((WARN, f"waiting for the first observation of task {h.task_id}"))
    elif not h.served:
        conditions.append((ERROR, f"no video plan for task {h.task_id}: {h.last_rejection}"))
    _recent(conditions, h.rejected, h.rejection_age_s, "rejected task(s)", h.last_rejection)
    values = {"source": h.source, "task_id": h.task_id, "plans_published": h.plans, "last_plan_s": h.last_plan_s,
              "rejected_messages": h.rejected, "last_rejection": h.last_rejection}
    return combine(conditions, f"video plan for {h.task_id} published ({h.source})", values)


@dataclass
class PlannerHealth(InputHealth):
    method: str = ""
    build_error: str = ""
    """Why the planner could not be built ("" it was, or is not yet)."""
    task_id: str = ""
    needs_video: bool = True
    has_plan: bool = False
    realtime: bool = False
    """sim_node runs in real time: a solve longer than the model step is late."""
    frameskip: int = 0
    solves: int = 0
    last_step: int = 0
    last_solve_s: float = 0.0


def model_step_s(frameskip: int) -> float:
    return frameskip / CONTROL_HZ


def planner_report(h: PlannerHealth) -> Report:
    conditions: list[tuple[int, str]] = []
    step_s = model_step_s(h.frameskip)
    if h.build_error:
        conditions.append((ERROR, f"planner build failed: {h.build_error}"))
    if not h.task_id:
        conditions.append((WARN, "waiting for a task"))
    elif h.needs_video and not h.has_plan:
        conditions.append((WARN, f"waiting for the video plan of task {h.task_id}"))
    if h.realtime and h.solves and h.frameskip and h.last_solve_s > step_s:
        conditions.append((WARN, f"solve of step {h.last_step} took {h.last_solve_s:.2f} s, over the model step "
                                 f"of {step_s:.2f} s (real time: the command comes late)"))
    _recent(conditions, h.rejected, h.rejection_age_s, "rejected message(s)", h.last_rejection)
    if h.solves:
        ok = f"planning {h.task_id}: step {h.last_step} solved in {h.last_solve_s:.2f} s"
        ok += f" (model step {step_s:.2f} s)" if h.frameskip else ""
    else:
        ok = f"task {h.task_id} ready, waiting for an observation"
    values = {"method": h.method, "task_id": h.task_id, "solves": h.solves, "last_step": h.last_step,
              "last_solve_s": h.last_solve_s, "model_step_s": step_s, "realtime": h.realtime,
              "rejected_messages": h.rejected, "last_rejection": h.last_rejection}
    if h.build_error:
        values["build_error"] = h.build_error
    return combine(conditions, ok, values)
