"""video_node: one video plan (latched) for each new task, from any source of gvpwm_ros.video.

Built-in sources (oracle, MB-k, synthetic corruptions) replay the task's expert segment, found by its id in the
task set (gvpwm_ros.ros.tasks), and publish its env-step frames (frame_stride 1). source "file" imports
video_file (gvpwm_ros.video.load_video_plan; a folder written by `gvpwm video generate`: its file for the task's
id) and publishes it aligned to the task's frame skip. source "generated" never looks the task up: it generates
the plan from a start image and the Task's goal image with the `generator` checkpoint (gvpwm_ros.video.generator)
and publishes it aligned to the frame skip, so a simulator's own tasks (any id) get a plan. The start image
(start_image) is the task's first observation (observation + proprio, paired by stamp; gvpwm_ros.ros.
first_observation), or the Task's start_state rendered through the env as sim_node's first observation; auto takes
start_state when the Task has one. A task beyond the limits (horizon above max_horizon, gvpwm_ros.ros.limits), an
observation of the wrong size or one it cannot serve is rejected: logged and counted. /diagnostics (1 Hz, steady
clock): waiting for a task or for its first observation (WARN), the latest task without a plan (ERROR), recent
rejections (WARN).

    python video_node/video_node.py --ros-args -p source:=mb5
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from gvpwm_msgs.msg import Proprioception, Task, VideoPlan
from rclpy.node import Node
from sensor_msgs.msg import Image

from gvpwm_ros.ros import convert, diagnostics, node, qos
from gvpwm_ros.ros.first_observation import FirstObservations
from gvpwm_ros.ros.limits import check_text, clip_text
from gvpwm_ros.ros.node_params import VIDEO_NODE
from gvpwm_ros.ros.params import declare
from gvpwm_ros.ros.planning_worker import StampPairs
from gvpwm_ros.ros.tasks import find_task
from gvpwm_ros.envs.pusht_looks import get_look
from gvpwm_ros.video import SOURCES, load_video_plan, make_video_plan
from gvpwm_ros.video.sources import LOOK_SOURCES
from gvpwm_ros.video.generator.files import INDEX, noise_seed, plan_file

START_IMAGES = ("auto", "observation", "start_state")


class VideoNode(Node):
    def __init__(self, **node_options) -> None:
        """node_options: rclpy Node options (e.g. context, parameter_overrides: an in-process test's)."""
        super().__init__("video_node", **node_options)
        self.p = declare(self, VIDEO_NODE)
        if self.p.source not in (*SOURCES, "file") or (self.p.source == "file") != bool(self.p.video_file):
            raise ValueError(f"source must be one of {', '.join(SOURCES)} or file (which, and only which, needs "
                             f"video_file); got source {self.p.source!r}, video_file {self.p.video_file!r}")
        if self.p.generator and self.p.source != "generated":
            raise ValueError(f"generator is a parameter of source generated, not {self.p.source!r}")
        if self.p.start_image not in START_IMAGES:
            raise ValueError(f"start_image must be one of {', '.join(START_IMAGES)}, got {self.p.start_image!r}")
        if self.p.start_image != "auto" and self.p.source != "generated":
            raise ValueError(f"start_image is a parameter of source generated, not {self.p.source!r}")
        get_look(self.p.look)
        if self.p.look != "default" and self.p.source not in LOOK_SOURCES:
            raise ValueError(f"look {self.p.look!r} applies to the sources {', '.join(LOOK_SOURCES)}, not "
                             f"{self.p.source!r}")
        self.rejections, self.episode = node.Rejections(self.get_logger()), None
        self.plan_pub = self.create_publisher(VideoPlan, "video_plan", qos.LATCHED)
        self.create_subscription(Task, "task", self.on_task, qos.LATCHED)
        self.pending = None  # (episode, task) whose plan waits for the task's first observation
        if self.p.source == "generated" and self.p.start_image != "start_state":
            self.pairs, self.firsts = StampPairs(), FirstObservations()
            self.create_subscription(Image, "observation", self.on_image, qos.OBSERVATION)
            self.create_subscription(Proprioception, "proprio", self.on_proprio, qos.OBSERVATION)
        self.latest_task, self.served, self.plans, self.plan_s = "", False, 0, 0.0  # for the diagnostics
        self.diagnostics = node.Diagnostics(self, "video plans", self.report)

    def report(self) -> diagnostics.Report:
        return diagnostics.video_report(diagnostics.VideoHealth(
            rejected=self.rejections.count, last_rejection=self.rejections.last, rejection_age_s=self.rejections.age_s,
            source=self.p.source, task_id=self.latest_task, served=self.served,
            waiting_for_observation=self.pending is not None, plans=self.plans, last_plan_s=self.plan_s))

    def on_task(self, msg: Task) -> None:
        episode = (msg.task_id, convert.time_to_ns(msg.header.stamp))
        if episode == self.episode:
            return
        self.latest_task, self.served, self.pending = clip_text(msg.task_id, 80), False, None
        try:  # sizes first (limits): a horizon beyond max_horizon is refused before any replay
            task = convert.msg_to_task(msg, expected_size=self.p.resolution, max_horizon=self.p.max_horizon)
        except ValueError as exc:
            return self.rejections(f"task {clip_text(repr(msg.task_id), 80)}", str(exc))
        if not self.waits_for_observation(task):
            return self.serve(episode, task)
        start = self.firsts.first(task.task_id, episode[1])  # it may have come before the Task
        if start is not None:
            return self.serve(episode, task, start)
        self.pending = (episode, task)
        self.get_logger().info(f"task {task.task_id}: waiting for its first observation to generate the plan from")

    def waits_for_observation(self, task: convert.TaskData) -> bool:
        """Whether this task's generated plan starts from its first observation (else from its start_state)."""
        if self.p.source != "generated" or self.p.start_image == "start_state":
            return False
        return self.p.start_image == "observation" or task.start_state is None or len(task.start_state) == 0

    def on_image(self, msg: Image) -> None:
        try:
            self.pair(msg, "image", convert.msg_to_image(msg, self.p.resolution).copy())
        except ValueError as exc:
            self.rejections("observation", str(exc))

    def on_proprio(self, msg: Proprioception) -> None:
        try:
            check_text(msg.task_id, "proprio task_id")
        except ValueError as exc:
            return self.rejections("proprio", str(exc))
        self.pair(msg, "proprio", msg.task_id)

    def pair(self, msg, kind: str, value) -> None:
        stamp = convert.time_to_ns(msg.header.stamp)
        pair = self.pairs.add(stamp, kind, value)
        if pair is None:
            return
        self.firsts.add(stamp, pair["proprio"], pair["image"])
        if self.pending is not None and self.pending[1].task_id == pair["proprio"] and stamp >= self.pending[0][1]:
            (episode, task), self.pending = self.pending, None  # none before this one matched: it is the first
            self.serve(episode, task, pair["image"])

    def serve(self, episode: tuple[str, int], task: convert.TaskData, start=None) -> None:
        """Make the task's plan (from `start`, its first observation, where given) and publish it latched."""
        t0 = time.monotonic()
        try:
            frames, stride, source = self.make_plan(task, start)
            plan = convert.video_plan_to_msg(frames, stride, source, task.task_id, self.get_clock().now().to_msg())
        except (ValueError, FileNotFoundError) as exc:
            return self.rejections(f"task {clip_text(repr(task.task_id), 80)}", str(exc))
        except Exception as exc:  # a task this node cannot serve must not end it: report it and wait for the next
            return self.rejections(f"task {clip_text(repr(task.task_id), 80)}", f"{type(exc).__name__}: {exc}")
        self.episode = episode
        self.plan_pub.publish(plan)
        self.served, self.plans, self.plan_s = True, self.plans + 1, time.monotonic() - t0
        self.get_logger().info(f"video plan {source!r} for {task.task_id}: {len(frames)} frames, stride {stride}")

    def make_plan(self, task: convert.TaskData, start=None):
        """(frames, frame_stride, source name) of the task's plan; `start`: the generated source's o_0 image."""
        p = self.p
        if p.source == "file":
            path = p.video_file
            if Path(path).is_dir() and (Path(path) / INDEX).is_file():  # gvpwm video generate: one file per task
                path = plan_file(path, task.task_id)
            plan = load_video_plan(path, task.horizon, task.frameskip, p.resolution, task_id=task.task_id)
            return plan.frames, task.frameskip, plan.source  # aligned: a generated video's stride is fractional
        if p.source == "generated":
            return self.generate(task, start), task.frameskip, "generated"
        library_task = find_task(task.task_id, task.env, task.horizon, p.taskset_dir, p.split).seen_through(p.look)
        severity = None if p.severity < 0 else p.severity
        plan = make_video_plan(library_task, p.source, p.resolution, task.frameskip, severity, p.seed)
        if float(plan.frame_stride).is_integer():
            return plan.raw_frames, int(plan.frame_stride), plan.source
        return plan.frames, task.frameskip, plan.source

    def generate(self, task: convert.TaskData, start=None):
        """The generated plan from `start` (the task's first observation) or, without it, from the Task's start
        state rendered; and its goal image. Aligned to the frame skip."""
        from gvpwm_ros.video.generator.pipeline import align_to_steps
        from gvpwm_ros.video.generator.plan import generate_frames, render_state

        if start is None:
            if task.start_state is None or len(task.start_state) == 0:
                raise ValueError("start_image start_state needs the Task's start_state (its start image is rendered "
                                 "from it)")
            start = render_state(task.env, task.start_state, self.p.resolution, task.layout, self.p.look)
        frames = generate_frames(start, task.goal_image, task.horizon, task.frameskip, task.env, self.p.generator,
                                 noise_seed(self.p.seed))
        return align_to_steps(frames, task.horizon, task.frameskip, task.frameskip)


def main() -> int:
    """The executable's entry point (`python video_node/video_node.py` or `ros2 run gvpwm_ros video_node`)."""
    return node.run(VideoNode)


if __name__ == "__main__":
    sys.exit(main())
