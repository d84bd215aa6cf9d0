"""A seeded fuzz of the node graph: hostile messages on every input topic, for the test suite and the benchmark.

``Hostile`` makes them (task, video_plan, observation, proprio, action, reset), each with the node that must refuse
it, including the cases of issue 35: a bad proprio pairing for the previous step, a seed task of horizon 1,000,000,
a two-frame plan 5,000,000 env steps apart, resets past the end of the task set, images whose data disagree with
their size, empty and gigantic plans. ``Fuzz`` drives a running graph (sim_node, video_node, planner_node as
processes, gvpwm_ros.ros.harness) through a ``Participant``: it waits for the first episode, sends the messages at
a pace, watches the nodes' exit codes and memory (VmRSS before, VmHWM after), collects what each node counted as
rejected, and runs a normal lockstep episode afterwards.

Used by tests/test_ros_fuzz.py (a few thousand messages, asserted) and bench/fuzz_graph.py (a longer run, printed).
"""

from __future__ import annotations

import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time

from gvpwm_ros.ros.harness import HORIZON, Participant, rss_mb

NODE_NAMES = ("sim_node", "video_node", "planner_node")
INPUTS = (("task", "gvpwm_msgs.msg.Task", 2), ("video_plan", "gvpwm_msgs.msg.VideoPlan", 1),
          ("observation", "sensor_msgs.msg.Image", 1), ("proprio", "gvpwm_msgs.msg.Proprioception", 1),
          ("action", "gvpwm_msgs.msg.ActionCommand", 1), ("reset", "std_msgs.msg.Empty", 1))
"""(topic, message class, subscribers to wait for) of each input topic."""


class Hostile:
    """Seeded hostile messages, each a (topic, message, expected rejecter) where the rejecter is the node that
    must refuse it (None: it may be accepted or ignored, e.g. a valid image that no proprio pairs)."""

    def __init__(self, seed: int, task_msg, now, horizon: int = HORIZON) -> None:
        self.rng, self.task_msg, self.now, self.horizon = np.random.default_rng(seed), task_msg, now, horizon
        self.task_id = task_msg.task_id
        self.kinds = [(getattr(self, name), weight) for name, weight in (
            ("task", 10), ("video_plan", 10), ("observation", 20), ("proprio", 25), ("pairing", 5), ("action", 25),
            ("reset", 1))]
        weights = np.array([w for _, w in self.kinds], float)
        self.p = weights / weights.sum()

    def stamp(self) -> Time:
        r = self.rng.random()
        if r < 0.2:
            return Time(sec=int(self.rng.integers(0, 2**31 - 1)), nanosec=int(self.rng.integers(0, 10**9)))
        if r < 0.3:
            return Time()
        return self.now()

    def image(self, size=64):
        from gvpwm_ros.ros import convert

        pixels = self.rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
        return convert.image_to_msg(pixels, self.stamp())

    def next(self) -> list[tuple[str, object, str | None]]:
        index = self.rng.choice(len(self.kinds), p=self.p)
        return self.kinds[index][0]()

    # --- one method per topic, each returning [(topic, msg, rejecter)] ------------------------------------------
    def task(self):
        from gvpwm_ros.ros import convert

        msg = convert.task_to_msg(convert.msg_to_task(self.task_msg), self.now())
        case = self.rng.integers(0, 12)
        if case == 0:  # issue 35: a seed task id of a huge horizon (video_node replayed it for 33 s)
            msg.task_id, msg.horizon = "pusht_T1000000_3", 1_000_000
        elif case == 1:
            msg.horizon = int(self.rng.choice([0, 1001, 2**32 - 1]))
            msg.task_id = f"pusht_T{msg.horizon}_{self.rng.integers(0, 100)}"
        elif case == 2:
            msg.frameskip = int(self.rng.choice([0, 51, 2**32 - 1]))
        elif case == 3:
            msg.env = "maze"
        elif case == 4:
            msg.task_id = ""
        elif case == 5:
            msg.task_id = "x" * int(self.rng.integers(257, 20_000))
        elif case == 6:
            msg.goal_image = self.image(32)
        elif case == 7:
            msg.goal_image.data = bytes(len(msg.goal_image.data) - 1)
        elif case == 8:
            msg.goal_image.height = msg.goal_image.width = 100_000
        elif case == 9:
            msg.start_state = np.zeros(5000).tolist()
        elif case == 10:
            msg.start_state = [float("nan")] * 7
        else:
            msg.goal_image.encoding = "mono8"
        return [("task", msg, "task")]

    def video_plan(self):
        from gvpwm_ros.ros import convert
        from gvpwm_msgs.msg import VideoPlan

        frames = np.zeros((self.horizon * 5 + 1, 64, 64, 3), np.uint8)
        case = self.rng.integers(0, 8)
        if case == 0:
            msg = VideoPlan(task_id=self.task_id, source="fuzz", frame_stride=1, frames=[])
        elif case == 1:  # issue 35: two frames 5,000,000 env steps apart (for a horizon of 1,000,000)
            huge = self.rng.random() < 0.5  # for the huge task (kept until it comes, then refused with it)
            msg = convert.video_plan_to_msg(frames[:2], 5_000_000, "fuzz", "pusht_T1000000_3" if huge else self.task_id)
            return [("video_plan", msg, None if huge else "planner")]
        elif case == 2:  # too many frames for the task (gigantic in count, tiny frames)
            tiny = np.zeros((int(self.rng.choice([17, 500, 3000])), 1, 1, 3), np.uint8)
            msg = convert.video_plan_to_msg(tiny, 1, "fuzz", self.task_id)
        elif case == 3:
            msg = convert.video_plan_to_msg(np.zeros((16, 32, 32, 3), np.uint8), 1, "fuzz", self.task_id)
        elif case == 4:
            msg = convert.video_plan_to_msg(frames, 1, "fuzz", self.task_id)
            msg.frame_stride = 0
        elif case == 5:
            msg = convert.video_plan_to_msg(frames, 1, "fuzz", self.task_id)
            msg.frames[3].data = bytes(7)
        elif case == 6:
            msg = convert.video_plan_to_msg(frames[:2], 1, "fuzz", "y" * 100_000)
        else:
            msg = convert.video_plan_to_msg(frames[:4], 5, "fuzz", self.task_id)
            msg.frames[2].step = 3  # less than width x 3
        return [("video_plan", msg, "planner")]

    def observation(self):
        msg = self.image()
        case = self.rng.integers(0, 7)
        if case == 0:
            return [("observation", self.image(32), "planner")]
        if case == 1:
            msg.encoding = "mono8"
        elif case == 2:
            msg.data = bytes(int(self.rng.integers(0, len(msg.data))))
        elif case == 3:
            msg.height = msg.width = int(self.rng.choice([100_000, 2**32 - 1]))
            msg.data = bytes(12)
        elif case == 4:
            msg.height = 0
        elif case == 5:
            msg.step = 10
        else:
            return [("observation", msg, None)]  # a valid image: a half waiting for its proprio
        return [("observation", msg, "planner")]

    def proprio(self):
        from gvpwm_msgs.msg import Proprioception

        values = {0: [float("nan")] * 4, 1: [float("inf"), 0.0, 0.0, 0.0], 2: [1e300, 0.0, 0.0, 0.0],
                  3: [0.0] * 17, 4: [], 5: [0.0] * 1000, 6: [1.0], 7: [1.0, 2.0]}
        case = int(self.rng.integers(0, 9))
        msg = Proprioception(task_id=self.task_id, step_index=int(self.rng.integers(0, 2**32)))
        msg.header.stamp = self.stamp()
        if case == 8:
            msg.task_id, msg.values = "z" * 50_000, [1.0, 2.0, 0.0, 0.0]
        else:
            msg.values = values[case]
        return [("proprio", msg, "planner")]

    def pairing(self):
        """Issue 35: a 64x64 image with Proprioception values=[1.0], same stamp, for a step of the running task."""
        from gvpwm_ros.ros import convert
        from gvpwm_msgs.msg import Proprioception

        image = convert.image_to_msg(self.rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), self.now())
        proprio = Proprioception(header=image.header, task_id=self.task_id,
                                 step_index=int(self.rng.integers(0, self.horizon)), values=[1.0])
        return [("observation", image, None), ("proprio", proprio, "planner")]

    def action(self):
        from gvpwm_ros.ros import convert

        chunk = self.rng.uniform(-1, 1, (5, 2))
        msg = convert.action_to_msg(chunk, int(self.rng.integers(0, self.horizon)), self.task_id, self.stamp())
        case = self.rng.integers(0, 7)
        if case == 0:
            msg.actions[int(self.rng.integers(0, 10))] = float("nan")
        elif case == 1:
            msg = convert.action_to_msg(chunk[:3], 0, self.task_id, self.stamp())
        elif case == 2:
            msg.num_actions = 2**31
        elif case == 3:
            msg.num_actions = 4
        elif case == 4:
            msg.task_id = "pusht_T3_999999"
        elif case == 5:
            msg.action_dim = 0
        else:
            return [("action", msg, "stale")]  # well formed, but for no observation sim_node is waiting on
        return [("action", msg, "sim")]

    def reset(self):
        from std_msgs.msg import Empty

        return [("reset", Empty(), None)]


def _message_class(path: str):
    import importlib

    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


@dataclass
class FuzzReport:
    sent: Counter = field(default_factory=Counter)
    """Messages sent per topic."""
    expected: Counter = field(default_factory=Counter)
    """Messages per expected rejecter: planner, sim, stale (sim_node's stale commands), task (planner and
    video_node), None (may be accepted)."""
    seconds: float = 0.0
    rss_before_mb: dict = field(default_factory=dict)
    rss_peak_mb: dict = field(default_factory=dict)
    """VmHWM after the fuzz: the process's peak since it started (its start-up included)."""
    exit_codes: dict = field(default_factory=dict)
    """Node -> exit code for the nodes that ended during the fuzz (a crash), else absent."""
    rejected: dict = field(default_factory=dict)
    """planner, sim, sim_stale, video: what each node counted (planner_status, episode_status, video_node's log)."""
    reasons: str = ""
    """The planner's rejection reasons, joined."""

    @property
    def growth_mb(self) -> dict:
        return {n: self.rss_peak_mb[n] - self.rss_before_mb[n] for n in self.rss_peak_mb if n in self.rss_before_mb}


class Fuzz:
    """The fuzz of a running graph: ``start()`` (the first episode's step 0, every input topic matched),
    ``send(messages, rate)``, ``collect(logs)``, then ``normal_episode()``."""

    def __init__(self, participant: Participant, processes: dict, seed: int, horizon: int = HORIZON) -> None:
        self.participant, self.processes, self.seed, self.horizon = participant, processes, seed, horizon
        self.report = FuzzReport()
        self.hostile: Hostile | None = None

    def alive(self) -> list:
        return [p for n, p in self.processes.items() if n not in self.report.exit_codes]

    def start(self, timeout: float = 90.0) -> None:
        p = self.participant
        p.listen("task", "proprio", "executed_action", "episode_status", "planner_status")
        p.spin_until(lambda: p.received["executed_action"], timeout, "the first episode's step 0", self.alive())
        self.hostile = Hostile(self.seed, p.received["task"][-1], p.now, self.horizon)
        for name, kind, count in INPUTS:
            p.advertise(name, _message_class(kind))
            p.spin_until(lambda: p.publishers[name].get_subscription_count() >= count, 30,
                         f"{count} subscriber(s) of {name}", self.alive())
        self.report.rss_before_mb = {n: rss_mb(proc.pid) for n, proc in self.processes.items()}

    def _check_alive(self) -> None:
        for name, proc in self.processes.items():
            if name not in self.report.exit_codes and proc.poll() is not None:
                self.report.exit_codes[name] = proc.returncode

    def send(self, messages: int, rate: float, progress=None) -> FuzzReport:
        """``messages`` hostile messages at ``rate`` per second (the statuses come in meanwhile), then 1.5 s for
        the queues to drain. A node that exits is noted in ``exit_codes`` (the fuzz goes on to the others)."""
        r, p = self.report, self.participant
        t0 = time.monotonic()
        total = 0
        while total < messages:
            for topic, msg, rejecter in self.hostile.next():
                p.publish(topic, msg)
                r.sent[topic] += 1
                r.expected[rejecter] += 1
                total += 1
            while time.monotonic() - t0 < total / rate:  # the pace; statuses come in meanwhile
                p.executor.spin_once(timeout_sec=0.002)
            if total % 200 < 2:
                self._check_alive()
                if progress is not None:
                    progress(total)
        r.seconds = time.monotonic() - t0
        drained = time.monotonic() + 1.5
        while time.monotonic() < drained:
            p.executor.spin_once(timeout_sec=0.05)
        self._check_alive()
        r.rss_peak_mb = {n: rss_mb(proc.pid, "VmHWM") for n, proc in self.processes.items()
                         if n not in r.exit_codes}
        return r

    def collect(self, video_log: Path) -> FuzzReport:
        """What each node counted as rejected: planner_status's and episode_status's cumulative counters and the
        count in video_node's log lines."""
        r, received = self.report, self.participant.received
        r.rejected["planner"] = max((m.rejected_messages for m in received["planner_status"]), default=0)
        sim = max(received["episode_status"], key=lambda m: m.rejected_messages + m.stale_commands)
        r.rejected["sim"], r.rejected["sim_stale"] = sim.rejected_messages, sim.stale_commands
        counts = [int(c) for c in re.findall(r"rejections so far: (\d+)", Path(video_log).read_text())]
        r.rejected["video"] = max(counts, default=0)
        r.reasons = " ".join(m.last_rejection for m in received["planner_status"])
        return r

    def normal_episode(self, timeout: float = 60.0):
        """Reset, then a whole lockstep episode: (its executed_action messages in order, its final
        episode_status)."""
        from std_msgs.msg import Empty

        from gvpwm_ros.ros import convert

        p = self.participant

        def latest_task() -> int:
            return max(convert.time_to_ns(m.header.stamp) for m in p.received["task"])

        last_task = latest_task()
        p.publish("reset", Empty())
        p.spin_until(lambda: latest_task() > last_task, 30, "the new episode's task", self.alive())
        start_ns = latest_task()

        def executed():
            return [m for m in p.received["executed_action"] if convert.time_to_ns(m.observation_stamp) >= start_ns]

        def final():
            return [m for m in p.received["episode_status"] if m.done and convert.time_to_ns(m.header.stamp) >= start_ns]

        p.spin_until(lambda: len(executed()) >= self.horizon, timeout, "the episode after the fuzz", self.alive())
        p.spin_until(final, 10, "the episode's end", self.alive())
        return executed(), final()[0]
