"""video_node: one video plan (latched) for each new task, from any source of gvpwm_ros.video.

Built-in sources (oracle, MB-k, synthetic corruptions) replay the task's expert segment, found by its id in the
task set (gvpwm_ros.ros.tasks), and publish its env-step frames (frame_stride 1). source "file" imports
video_file (gvpwm_ros.video.load_video_plan; a folder written by `gvpwm video generate`: its file for the task's
id) and publishes it aligned to the task's frame skip. source "generated" never looks the task up: it renders the
start observation from the Task's start_state (and Wall's layout) through the env, as sim_node's first
observation, generates the plan from it and the Task's goal image with the `generator` checkpoint
(gvpwm_ros.video.generator), and publishes it aligned to the frame skip; a simulator's own tasks (any id) get a
plan, a Task without a start_state is rejected. A task beyond the limits (horizon above max_horizon,
gvpwm_ros.ros.limits) or one it cannot serve is rejected: logged and counted. /diagnostics (1 Hz, steady clock):
waiting for a task (WARN), the latest task without a plan (ERROR), recent rejections (WARN).

    python video_node/video_node.py --ros-args -p source:=mb5
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from gvpwm_msgs.msg import Task, VideoPlan
from rclpy.node import Node

from gvpwm_ros.ros import convert, diagnostics, node, qos
from gvpwm_ros.ros.limits import clip_text
from gvpwm_ros.ros.node_params import VIDEO_NODE
from gvpwm_ros.ros.params import declare
from gvpwm_ros.ros.tasks import find_task
from gvpwm_ros.envs.pusht_looks import get_look
from gvpwm_ros.video import SOURCES, load_video_plan, make_video_plan
from gvpwm_ros.video.sources import LOOK_SOURCES
from gvpwm_ros.video.generator.files import INDEX, noise_seed, plan_file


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
        get_look(self.p.look)
        if self.p.look != "default" and self.p.source not in LOOK_SOURCES:
            raise ValueError(f"look {self.p.look!r} applies to the sources {', '.join(LOOK_SOURCES)}, not "
                             f"{self.p.source!r}")
        self.rejections, self.episode = node.Rejections(self.get_logger()), None
        self.plan_pub = self.create_publisher(VideoPlan, "video_plan", qos.LATCHED)
        self.create_subscription(Task, "task", self.on_task, qos.LATCHED)
        self.latest_task, self.served, self.plans, self.plan_s = "", False, 0, 0.0  # for the diagnostics
        self.diagnostics = node.Diagnostics(self, "video plans", self.report)

    def report(self) -> diagnostics.Report:
        return diagnostics.video_report(diagnostics.VideoHealth(
            rejected=self.rejections.count, last_rejection=self.rejections.last, rejection_age_s=self.rejections.age_s,
            source=self.p.source, task_id=self.latest_task, served=self.served, plans=self.plans,
            last_plan_s=self.plan_s))

    def on_task(self, msg: Task) -> None:
        episode = (msg.task_id, convert.time_to_ns(msg.header.stamp))
        if episode == self.episode:
            return
        self.latest_task, self.served, t0 = clip_text(msg.task_id, 80), False, time.monotonic()
        try:  # sizes first (limits): a horizon beyond max_horizon is refused before any replay
            task = convert.msg_to_task(msg, expected_size=self.p.resolution, max_horizon=self.p.max_horizon)
            frames, stride, source = self.make_plan(task)
            plan = convert.video_plan_to_msg(frames, stride, source, task.task_id, self.get_clock().now().to_msg())
        except (ValueError, FileNotFoundError) as exc:
            return self.rejections(f"task {clip_text(repr(msg.task_id), 80)}", str(exc))
        except Exception as exc:  # a task this node cannot serve must not end it: report it and wait for the next
            return self.rejections(f"task {clip_text(repr(msg.task_id), 80)}", f"{type(exc).__name__}: {exc}")
        self.episode = episode
        self.plan_pub.publish(plan)
        self.served, self.plans, self.plan_s = True, self.plans + 1, time.monotonic() - t0
        self.get_logger().info(f"video plan {source!r} for {task.task_id}: {len(frames)} frames, stride {stride}")

    def make_plan(self, task: convert.TaskData):
        p = self.p
        if p.source == "file":
            path = p.video_file
            if Path(path).is_dir() and (Path(path) / INDEX).is_file():  # gvpwm video generate: one file per task
                path = plan_file(path, task.task_id)
            plan = load_video_plan(path, task.horizon, task.frameskip, p.resolution, task_id=task.task_id)
            return plan.frames, task.frameskip, plan.source  # aligned: a generated video's stride is fractional
        if p.source == "generated":
            return self.generate(task), task.frameskip, "generated"
        library_task = find_task(task.task_id, task.env, task.horizon, p.taskset_dir, p.split).seen_through(p.look)
        severity = None if p.severity < 0 else p.severity
        plan = make_video_plan(library_task, p.source, p.resolution, task.frameskip, severity, p.seed)
        if float(plan.frame_stride).is_integer():
            return plan.raw_frames, int(plan.frame_stride), plan.source
        return plan.frames, task.frameskip, plan.source

    def generate(self, task: convert.TaskData):
        """The generated plan from the Task alone (its start state rendered, its goal image), aligned."""
        from gvpwm_ros.video.generator.pipeline import align_to_steps
        from gvpwm_ros.video.generator.plan import generate_frames, render_state

        if task.start_state is None or len(task.start_state) == 0:
            raise ValueError("source generated needs the Task's start_state (its start image is rendered from it)")
        start = render_state(task.env, task.start_state, self.p.resolution, task.layout, self.p.look)
        frames = generate_frames(start, task.goal_image, task.horizon, task.frameskip, task.env, self.p.generator,
                                 noise_seed(self.p.seed))
        return align_to_steps(frames, task.horizon, task.frameskip, task.frameskip)


def main() -> int:
    """The executable's entry point (`python video_node/video_node.py` or `ros2 run gvpwm_ros video_node`)."""
    return node.run(VideoNode)


if __name__ == "__main__":
    sys.exit(main())
