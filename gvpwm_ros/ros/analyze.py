"""Analysis of a recorded bag: per-episode success and errors, latencies, solve times, plots and the episode video.

An episode is what follows one Task message. Per model step it takes the executed command (sim_node's
executed_action: its stamp is when sim_node took the command up, its observation_stamp the observation it
answers; in real time a held command is repeated over several steps and counted once, at the step it answered),
the planner's status of that step and the observation. Latency is the whole loop seen from the
simulator: observation stamped and published -> command taken up (transport both ways, conversion, encoding,
the solve). The share outside the solve is (latency - solve_time_s) / latency; over the whole step cycle
(observation i -> observation i + 1, adding sim_node's physics and rendering) it is (cycle - solve) / cycle.
Step 0 is reported apart: its
latency includes the planner's start (model loading, encoding the plan). Reads bags with rosbags (no ROS needed).
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CONTROL_HZ = 10.0  # env steps per simulated second, Push-T and Wall (their metadata render_fps)


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def read_bag(path: str | Path) -> dict[str, list[tuple[int, object]]]:
    """Topic (without namespace) -> [(receive time ns, message)], in recording order."""
    from rosbags.highlevel import AnyReader

    from gvpwm_ros.ros.record import typestore

    path = Path(path)
    if not (path / "metadata.yaml").exists():
        raise FileNotFoundError(f"{path} is not a rosbag2 bag folder (no metadata.yaml)")
    topics: dict[str, list] = defaultdict(list)
    with AnyReader([path], default_typestore=typestore()) as reader:
        for connection in reader.connections:
            topics.setdefault(connection.topic.rsplit("/", 1)[-1], [])
        for connection, timestamp, raw in reader.messages():
            topics[connection.topic.rsplit("/", 1)[-1]].append((timestamp, reader.deserialize(raw, connection.msgtype)))
    return dict(topics)


def image_array(msg) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a deserialized rgb8/bgr8 sensor_msgs/Image."""
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)[:, : msg.width * 3]
    rgb = rows.reshape(msg.height, msg.width, 3)
    return rgb[..., ::-1] if msg.encoding == "bgr8" else rgb


@dataclass
class EpisodeRecord:
    task_id: str
    env: str
    horizon: int
    frameskip: int
    status: object | None = None  # the last EpisodeStatus of the episode
    executed: dict[int, object] = field(default_factory=dict)  # step -> executed_action
    planner: dict[int, object] = field(default_factory=dict)  # step -> PlannerStatus (solved)
    observations: dict[int, np.ndarray] = field(default_factory=dict)  # step -> first image of that step
    observation_stamps: dict[int, int] = field(default_factory=dict)
    plan: np.ndarray | None = None  # (T + 1, R, R, 3) aligned video plan
    goal: np.ndarray | None = None  # (R, R, 3) the task's goal image
    commands: int = 0  # action commands seen (including stale and re-sent ones)

    @property
    def actions(self) -> np.ndarray:
        """(steps * frameskip, 2) the executed env actions, in step order."""
        chunks = [np.asarray(self.executed[s].actions, dtype=np.float32).reshape(-1, 2) for s in sorted(self.executed)]
        return np.concatenate(chunks) if chunks else np.zeros((0, 2), np.float32)


def episodes(topics: dict[str, list]) -> list[EpisodeRecord]:
    """Split the recording into episodes, one per Task message (the same task issued again is a new one)."""
    from gvpwm_ros.video.align import temporal_align

    starts = [(t, m) for t, m in topics.get("task", [])]
    records = [EpisodeRecord(m.task_id, m.env, int(m.horizon), int(m.frameskip),
                             goal=image_array(m.goal_image) if len(m.goal_image.data) else None) for _, m in starts]
    bounds = [t for t, _ in starts] + [2**63]

    def owner(t: int, task_id: str) -> EpisodeRecord | None:
        for i in range(len(records)):
            if bounds[i] <= t < bounds[i + 1] and records[i].task_id == task_id:
                return records[i]
        matches = [r for r in records if r.task_id == task_id]  # a latched message recorded before its task
        return matches[-1] if matches else None

    for t, m in topics.get("video_plan", []):
        rec = owner(t, m.task_id)
        if rec is not None and rec.plan is None and len(m.frames):
            frames = np.stack([image_array(f) for f in m.frames])
            rec.plan = temporal_align(frames, m.frame_stride, rec.frameskip, rec.horizon)
    for t, m in topics.get("episode_status", []):
        if (rec := owner(t, m.task_id)) is not None:
            rec.status = m
    for t, m in topics.get("executed_action", []):
        if (rec := owner(t, m.task_id)) is not None:
            rec.executed.setdefault(int(m.step_index), m)
    for t, m in topics.get("action", []):
        if (rec := owner(t, m.task_id)) is not None:
            rec.commands += 1
    for t, m in topics.get("planner_status", []):
        if m.solved and (rec := owner(t, m.task_id)) is not None:
            rec.planner[int(m.step_index)] = m
    images = {_ns(m.header.stamp): m for _, m in topics.get("observation", [])}
    for t, m in topics.get("proprio", []):
        rec, key = owner(t, m.task_id), _ns(m.header.stamp)
        if rec is not None and key in images and int(m.step_index) not in rec.observations:
            rec.observations[int(m.step_index)] = image_array(images[key])
            rec.observation_stamps[int(m.step_index)] = key
    return records


def _percentiles(values: list[float]) -> dict:
    if not values:
        return {"n": 0}
    v = np.asarray(values)
    return {"n": len(v), "p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)),
            "mean": float(v.mean()), "max": float(v.max())}


def summarize(rec: EpisodeRecord, previous_status=None) -> dict:
    """The numbers of one episode (JSON-ready)."""
    s = rec.status
    steps = sorted(rec.executed)
    step_of = {t: j for j, t in rec.observation_stamps.items()}  # observation stamp -> its step
    latency, age = {}, {}
    for i in steps:
        answered = _ns(rec.executed[i].observation_stamp)
        if answered in step_of:
            age[i] = i - step_of[answered]  # model steps between the observation answered and its execution
            if step_of[answered] not in latency:  # real time repeats a held command: count it once
                latency[step_of[answered]] = (_ns(rec.executed[i].header.stamp) - answered) / 1e9
    solve = {i: float(rec.planner[i].solve_time_s) for i in rec.planner}
    outside = [(latency[i] - solve[i]) / latency[i] for i in latency if i in solve and i > 0 and latency[i] > 0]
    warm = [i for i in sorted(latency) if i > 0]
    lat_warm = [latency[i] for i in warm]
    total_outside = sum(latency[i] - solve[i] for i in warm if i in solve)
    total_loop = sum(latency[i] for i in warm if i in solve)
    obs = rec.observation_stamps
    stamps = [obs[i] for i in sorted(obs)]
    cycles = {i: (obs[i + 1] - obs[i]) / 1e9 for i in obs if i + 1 in obs}  # observation i -> observation i + 1
    cycle = [cycles[i] for i in sorted(cycles) if i > 0]
    answered_at_once = [i for i in cycles if i > 0 and i in solve and age.get(i) == 0]  # lockstep: every step
    cycle_loop = sum(cycles[i] for i in answered_at_once)
    cycle_outside = sum(cycles[i] - solve[i] for i in answered_at_once)
    first, last = (min(obs), max(obs)) if obs else (0, 0)
    wall = (obs[last] - obs[first]) / 1e9 if obs else 0.0  # first to last observation: (last - first) model steps
    counters = {}
    for name in ("rejected_messages", "stale_commands", "held_actions"):
        now = int(getattr(s, name, 0)) if s is not None else 0
        counters[name] = now - (int(getattr(previous_status, name, 0)) if previous_status is not None else 0)
    return {
        "task_id": rec.task_id, "env": rec.env, "horizon": rec.horizon, "frameskip": rec.frameskip,
        "done": bool(s.done) if s is not None else False, "success": bool(s.success) if s is not None else False,
        "position_error": float(s.position_error) if s is not None else None,
        "angle_error_rad": float(s.angle_error_rad) if s is not None else None,
        "coverage": float(s.coverage) if s is not None else None,
        "steps_executed": len(steps), "action_commands": rec.commands, **counters,
        "last_rejection": s.last_rejection if s is not None else "",
        "planning_time_s": float(sum(solve.values())),
        "solve_s": _percentiles(list(solve.values())),
        "latency_s": _percentiles(lat_warm), "latency_first_step_s": latency.get(0),
        "outside_solve_share": {**_percentiles(outside), "aggregate": total_outside / total_loop if total_loop else None},
        "cycle_s": _percentiles(cycle),
        "outside_solve_share_of_cycle": cycle_outside / cycle_loop if cycle_loop else None,
        "command_age_steps": _percentiles(list(age.values())),
        "steps_without_command": len(steps) - len(age),
        "real_time_factor": ((last - first) * rec.frameskip / CONTROL_HZ) / wall if wall > 0 else None,
        "per_step": [{"step": i, "latency_s": latency.get(i), "solve_time_s": solve.get(i), "cycle_s": cycles.get(i),
                      "command_age_steps": age.get(i), "iterations": int(rec.planner[i].iterations) if i in rec.planner else None,
                      "cost_total": float(rec.planner[i].cost_total) if i in rec.planner else None,
                      "dynamics_violation": float(rec.planner[i].dynamics_violation) if i in rec.planner else None}
                     for i in steps],
    }


GOAL_OUTLINE = (220, 30, 30)  # RGB: the red the goal image is outlined in, in the still and the video


def outlined(image: np.ndarray, width: int = 1, color=GOAL_OUTLINE) -> np.ndarray:
    """A copy of an (H, W, 3) image with a `width`-pixel border in `color`."""
    out = image.copy()
    out[:width], out[-width:], out[:, :width], out[:, -width:] = color, color, color, color
    return out


def episode_rows(rec: EpisodeRecord) -> np.ndarray | None:
    """(T + 1, 2R, R, 3) frames: the video plan above, the execution below (the last observation repeated after an
    episode that ended early); None without a plan or observations."""
    if rec.plan is None or not rec.observations:
        return None
    last = rec.observations[max(rec.observations)]
    below = np.stack([rec.observations.get(i, last) for i in range(rec.horizon + 1)])
    if below.shape[1:] != rec.plan.shape[1:]:
        return None
    return np.concatenate([rec.plan, below], axis=1)


def _band(width: int, height: int, texts: list[tuple[int, str]], right: str = "") -> np.ndarray:
    """A white (height, width, 3) label band: black texts at the given x offsets, and `right` right-aligned."""
    import cv2

    band = np.full((height, width, 3), 255, np.uint8)
    font, font_scale, thickness = cv2.FONT_HERSHEY_SIMPLEX, height / 48, max(1, round(height / 24))
    pad = height // 4
    if right:
        texts = [*texts, (width - 2 * pad - cv2.getTextSize(right, font, font_scale, thickness)[0][0], right)]
    for x, text in texts:
        cv2.putText(band, text, (x + pad, height - pad), font, font_scale, (0, 0, 0), thickness, cv2.LINE_AA)
    return band


def episode_video(rec: EpisodeRecord, scale: int = 4) -> np.ndarray | None:
    """(T + 1, H, W, 3) frames of the episode's video, one per model step, nearest-neighbour upscaled by `scale`:
    the video plan's frame under a band labelled "plan" with the step counter ("step i/T") at its right, the
    execution's frame below it under "execution", and beside the execution the task's goal image outlined in red
    (labelled "goal"; left out where the task has no goal image of the observation size). With R = 64, scale 4:
    H = 2 x (256 + 32) = 576, W = 256 + 8 + 256 = 520 (256 without the goal)."""
    rows = episode_rows(rec)
    if rows is None:
        return None
    r = rec.plan.shape[1]
    tile, band, gap = r * scale, max(16, 2 * ((r * scale) // 16)), max(2, 2 * ((r * scale) // 64))
    frames = rows.repeat(scale, axis=1).repeat(scale, axis=2)
    plan, execution = frames[:, :tile], frames[:, tile:]
    has_goal = rec.goal is not None and rec.goal.shape == rec.plan.shape[1:]
    if has_goal:
        goal = outlined(rec.goal.repeat(scale, axis=0).repeat(scale, axis=1), width=max(2, scale))
        white = np.full((tile, gap + tile, 3), 255, np.uint8)
        beside = np.concatenate([np.full((tile, gap, 3), 255, np.uint8), goal], axis=1)
    width = tile + (gap + tile if has_goal else 0)
    lower_band = _band(width, band, [(0, "execution")] + ([(tile + gap, "goal")] if has_goal else []))
    out = []
    for i in range(len(frames)):
        upper_band = _band(width, band, [(0, "plan")], right=f"step {i}/{rec.horizon}")
        top = np.concatenate([plan[i], white], axis=1) if has_goal else plan[i]
        bottom = np.concatenate([execution[i], beside], axis=1) if has_goal else execution[i]
        out.append(np.concatenate([upper_band, top, lower_band, bottom], axis=0))
    return np.stack(out)


def episode_strip(rec: EpisodeRecord, columns: int = 6, scale: int = 2) -> np.ndarray | None:
    """A still of the episode, (2R + gap, W, 3) uint8: the video plan above and the execution below at `columns`
    evenly spaced steps, and the goal image at the right, outlined in red (the picture docs/demo.png is)."""
    frames = episode_rows(rec)
    if frames is None:
        return None
    r = rec.plan.shape[1]
    steps = np.linspace(0, rec.horizon, columns).round().astype(int)
    gap = np.full((2 * r, max(2, r // 16), 3), 255, np.uint8)
    tiles = []
    for i in steps:
        tiles += [frames[i], gap]
    if rec.goal is not None and rec.goal.shape == rec.plan.shape[1:]:
        goal = outlined(rec.goal)
        tiles += [gap, np.concatenate([np.full_like(goal, 255), goal])]
    strip = np.concatenate(tiles, axis=1)
    return strip.repeat(scale, axis=0).repeat(scale, axis=1)


def plot_episode(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["per_step"]
    steps = [r["step"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    axes[0].plot(steps, [r["latency_s"] or np.nan for r in rows], "o-", label="observation -> action")
    axes[0].plot(steps, [r["solve_time_s"] or 0.0 for r in rows], "s--", label="solve")
    axes[0].set(xlabel="model step", ylabel="seconds", title="latency and solve time", yscale="log")
    axes[0].legend()
    axes[1].plot(steps, [r["cost_total"] or 0.0 for r in rows], "o-", label="cost_total")
    axes[1].plot(steps, [r["dynamics_violation"] or 0.0 for r in rows], "s--", label="dynamics violation")
    axes[1].set(xlabel="model step", title=f"{summary['task_id']}: success {summary['success']}")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def describe(summary: dict) -> str:
    s = summary
    fmt = lambda d: f"p50 {d['p50']:.3f} s, p95 {d['p95']:.3f} s" if d.get("n") else "n/a"  # noqa: E731
    share = s["outside_solve_share"].get("aggregate")
    return (f"episode {s['task_id']} ({s['env']}, T={s['horizon']}): success {s['success']}, position error "
            f"{s['position_error']:.2f}, {s['steps_executed']}/{s['horizon']} steps; rejected {s['rejected_messages']}, "
            f"stale {s['stale_commands']}, held {s['held_actions']}\n"
            f"  planning time {s['planning_time_s']:.2f} s (solve per step {fmt(s['solve_s'])}); latency "
            f"observation -> action {fmt(s['latency_s'])} (first step {s['latency_first_step_s'] or 0:.2f} s); "
            f"outside the solve {'n/a' if share is None else f'{100 * share:.1f}%'} of the loop")


def analyze(bag: str | Path, out: str | Path | None = None, video: bool = True, plots: bool = True) -> dict:
    """Write analysis.json, per episode a plot and a still (PNG) and a video (H.264 MP4, episode_video), into
    ``out``; return the summary. ``recording`` holds the recorder's loss count per topic and publisher
    (gvpwm_ros.ros.losses, from metadata.yaml), ``recording_summary`` it in one line."""
    from gvpwm_ros.video.io import write_video

    bag = Path(bag)
    out = Path(out) if out else bag.parent / f"{bag.name}-analysis"
    out.mkdir(parents=True, exist_ok=True)
    records = episodes(read_bag(bag))
    summaries, previous = [], None
    for rec in records:
        summary = summarize(rec, previous)
        previous = rec.status or previous
        stem = f"episode_{len(summaries):02d}_{rec.task_id}"
        if plots and summary["per_step"]:
            plot_episode(summary, out / f"{stem}.png")
            summary["plot"] = str(out / f"{stem}.png")
        frames = episode_video(rec) if video else None
        if frames is not None:
            summary["video"] = str(write_video(frames, out / f"{stem}.mp4", fps=2.0))
            if plots and (strip := episode_strip(rec)) is not None:
                import cv2

                cv2.imwrite(str(out / f"{stem}_strip.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
                summary["strip"] = str(out / f"{stem}_strip.png")
        summaries.append(summary)
    from gvpwm_ros.ros.losses import read_losses

    ledger = read_losses(bag)
    result = {"bag": str(bag), "episodes": summaries,
              "success_rate": float(np.mean([s["success"] for s in summaries])) if summaries else None,
              "recording": ledger.to_dict() if ledger is not None else None,
              "recording_summary": ("recorder " + ledger.summary()) if ledger is not None else
              "no loss count in the bag (not recorded by gvpwm record)"}
    (out / "analysis.json").write_text(json.dumps(result, indent=1))
    return result
