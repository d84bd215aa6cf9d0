"""A seeded fuzz of the node graph: a few thousand hostile messages on every input topic (task, video_plan,
observation, proprio, action, reset), including the cases of issue 35 (a bad proprio pairing for the previous step,
a seed task of horizon 1,000,000, a two-frame plan 5,000,000 env steps apart, resets past the end of the task set,
images whose data disagree with their size, empty and gigantic plans). Every node must stay alive, within a memory
bound, count what it rejected, and run a normal lockstep episode afterwards, with run_episode's actions.

Graph, task and world model are test_ros_graph's (a 3-step Push-T task in a one-task set, a small random model).
"""

from __future__ import annotations

import os
import re
import time
from collections import Counter

import numpy as np
import pytest
from builtin_interfaces.msg import Time

from test_ros_graph import HORIZON, assets, node_params, probe, reference_episode, start_node, stop  # noqa: F401

SEED = int(os.environ.get("GVPWM_FUZZ_SEED", 35))
MESSAGES = int(os.environ.get("GVPWM_FUZZ_MESSAGES", 3000))  # e.g. 20000 for a longer run (-s prints the figures)
RATE = float(os.environ.get("GVPWM_FUZZ_RATE", 300.0))  # messages per second (the nodes share 2 cores here)
RSS_GROWTH_MB = 100.0  # peak RSS of a node during the fuzz over its RSS before it


def rss_mb(pid: int, field: str = "VmRSS") -> float:
    """A process's resident memory (VmRSS) or its peak (VmHWM), MB, from /proc."""
    for line in open(f"/proc/{pid}/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no {field} for {pid}")


class Hostile:
    """Seeded hostile messages, each a (topic, message, expected rejecter) where the rejecter is the node that
    must refuse it (None: it may be accepted or ignored, e.g. a valid image that no proprio pairs)."""

    def __init__(self, seed: int, task_msg, now) -> None:
        self.rng, self.task_msg, self.now = np.random.default_rng(seed), task_msg, now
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

        frames = np.zeros((HORIZON * 5 + 1, 64, 64, 3), np.uint8)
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
                                 step_index=int(self.rng.integers(0, HORIZON)), values=[1.0])
        return [("observation", image, None), ("proprio", proprio, "planner")]

    def action(self):
        from gvpwm_ros.ros import convert

        chunk = self.rng.uniform(-1, 1, (5, 2))
        msg = convert.action_to_msg(chunk, int(self.rng.integers(0, HORIZON)), self.task_id, self.stamp())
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


def test_hostile_messages_on_every_topic_then_a_normal_episode(assets, ros_env, tmp_path, probe):
    from gvpwm_ros.ros import convert

    params = node_params(assets, sim_node={"episodes": 0, "auto_reset": False, "republish_s": 0.5})
    names = ("sim_node", "video_node", "planner_node")
    processes = {n: start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in names}
    alive = list(processes.values())
    t_start = time.monotonic()
    try:
        probe.listen("task", "proprio", "executed_action", "episode_status", "planner_status")
        probe.spin_until(lambda: probe.received["executed_action"], 90, "the first episode's step 0", alive)
        task_msg = probe.received["task"][-1]
        hostile = Hostile(SEED, task_msg, probe.now)
        from gvpwm_msgs.msg import ActionCommand, Proprioception, Task, VideoPlan
        from sensor_msgs.msg import Image
        from std_msgs.msg import Empty

        for name, kind, count in (("task", Task, 2), ("video_plan", VideoPlan, 1), ("observation", Image, 1),
                                  ("proprio", Proprioception, 1), ("action", ActionCommand, 1), ("reset", Empty, 1)):
            probe.advertise(name, kind)
            probe.spin_until(lambda: probe.publishers[name].get_subscription_count() >= count, 30,
                             f"{count} subscriber(s) of {name}", alive)
        before = {n: rss_mb(p.pid) for n, p in processes.items()}

        sent, expected = Counter(), Counter()
        t0 = time.monotonic()
        while sum(sent.values()) < MESSAGES:
            for topic, msg, rejecter in hostile.next():
                probe.publish(topic, msg)
                sent[topic] += 1
                expected[rejecter] += 1
            while time.monotonic() - t0 < sum(sent.values()) / RATE:  # the pace; statuses come in meanwhile
                probe.executor.spin_once(timeout_sec=0.002)
            if sum(sent.values()) % 200 < 2:
                assert all(p.poll() is None for p in alive), {n: p.poll() for n, p in processes.items()}
        fuzz_s = time.monotonic() - t0
        drained = time.monotonic() + 1.5
        probe.spin_until(lambda: time.monotonic() > drained, 5, "the queues to drain", alive)

        # --- every node alive, within its memory bound, and counting what it refused ----------------------------
        assert {n: p.poll() for n, p in processes.items()} == {n: None for n in names}
        peak = {n: rss_mb(p.pid, "VmHWM") for n, p in processes.items()}
        growth = {n: peak[n] - before[n] for n in names}
        assert all(g < RSS_GROWTH_MB for g in growth.values()), f"peak RSS over the start, MB: {growth}"
        planner_rejected = max(m.rejected_messages for m in probe.received["planner_status"])
        sim = max(probe.received["episode_status"], key=lambda m: m.rejected_messages + m.stale_commands)
        counts = [int(c) for c in re.findall(r"rejections so far: (\d+)", (tmp_path / "video_node.log").read_text())]
        video_rejected = max(counts, default=0)
        # the topics' queue depths may drop some of a burst before a node sees it (about 20 % here, of task and
        # observation messages): at least 40 % must be counted
        assert planner_rejected >= 0.4 * (expected["planner"] + expected["task"]), (planner_rejected, expected)
        assert sim.rejected_messages >= 0.4 * expected["sim"] and sim.stale_commands >= 0.4 * expected["stale"]
        assert video_rejected >= 0.4 * expected["task"], (video_rejected, expected)
        reasons = " ".join(m.last_rejection for m in probe.received["planner_status"])
        for needle in ("max_horizon", "frameskip", "1 values, pusht has 4", "must be 64x64", "max_proprio_abs",
                       "NaN or inf", "frame_stride", "frames; a plan for T=3", "characters"):
            assert needle in reasons, f"no planner rejection mentions {needle!r}"
        video_log = (tmp_path / "video_node.log").read_text()
        assert "horizon 1000000 is outside 1..1000" in video_log
        assert "starting again at task 0" in (tmp_path / "sim_node.log").read_text()  # resets past the set's end

        # --- a normal lockstep episode afterwards: run_episode's actions --------------------------------------
        last_task = max(convert.time_to_ns(m.header.stamp) for m in probe.received["task"])
        probe.publish("reset", Empty())
        probe.spin_until(lambda: max(convert.time_to_ns(m.header.stamp) for m in probe.received["task"]) > last_task,
                         30, "the new episode's task", alive)
        start_ns = max(convert.time_to_ns(m.header.stamp) for m in probe.received["task"])

        def executed():
            return [m for m in probe.received["executed_action"]
                    if convert.time_to_ns(m.observation_stamp) >= start_ns]

        probe.spin_until(lambda: len(executed()) >= HORIZON, 60, "the episode after the fuzz", alive)
        _, reference = reference_episode(assets)
        actions = np.concatenate([convert.msg_to_action(m) for m in executed()])
        assert [m.step_index for m in executed()] == list(range(HORIZON))
        np.testing.assert_array_equal(actions, np.asarray(reference["actions"], np.float32))
        def final():
            return [m for m in probe.received["episode_status"]
                    if m.done and convert.time_to_ns(m.header.stamp) >= start_ns]

        probe.spin_until(final, 10, "the episode's end", alive)
        assert final()[0].step_index == HORIZON and final()[0].success == reference["success"]
        total_s = time.monotonic() - t_start
        print(f"fuzz: {dict(sent)} in {fuzz_s:.1f} s; rejected: planner {planner_rejected}, sim "
              f"{sim.rejected_messages} (+{sim.stale_commands} stale), video {video_rejected}; expected "
              f"{dict(expected)}; RSS MB before {before}, peak {peak}; test {total_s:.1f} s")
    finally:
        codes = {n: stop(p) for n, p in processes.items()}
    assert codes == {n: 0 for n in names}
