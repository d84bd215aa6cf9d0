"""video_node: one video plan (latched) for each new task, from any source of gvpwm_ros.video.

Built-in sources (oracle, MB-k, synthetic corruptions) replay the task's expert segment, found by its id in the
task set (gvpwm_ros.ros.tasks), and publish its env-step frames (frame_stride 1). source "file" imports
video_file (gvpwm_ros.video.load_video_plan) and publishes it aligned to the task's frame skip. A task beyond the
limits (horizon above max_horizon, gvpwm_ros.ros.limits) or one it cannot serve is rejected: logged and counted.

    python video_node/video_node.py --ros-args -p source:=mb5
"""

from __future__ import annotations

import sys

from gvpwm_msgs.msg import Task, VideoPlan
from rclpy.node import Node

from gvpwm_ros.ros import convert, node, qos
from gvpwm_ros.ros.limits import clip_text
from gvpwm_ros.ros.node_params import VIDEO_NODE
from gvpwm_ros.ros.params import declare
from gvpwm_ros.ros.tasks import find_task
from gvpwm_ros.video import SOURCES, load_video_plan, make_video_plan


class VideoNode(Node):
    def __init__(self, **node_options) -> None:
        """node_options: rclpy Node options (e.g. context, parameter_overrides: an in-process test's)."""
        super().__init__("video_node", **node_options)
        self.p = declare(self, VIDEO_NODE)
        if self.p.source not in (*SOURCES, "file") or (self.p.source == "file") != bool(self.p.video_file):
            raise ValueError(f"source must be one of {', '.join(SOURCES)} or file (which, and only which, needs "
                             f"video_file); got source {self.p.source!r}, video_file {self.p.video_file!r}")
        self.rejections, self.episode = node.Rejections(self.get_logger()), None
        self.plan_pub = self.create_publisher(VideoPlan, "video_plan", qos.LATCHED)
        self.create_subscription(Task, "task", self.on_task, qos.LATCHED)

    def on_task(self, msg: Task) -> None:
        episode = (msg.task_id, convert.time_to_ns(msg.header.stamp))
        if episode == self.episode:
            return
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
        self.get_logger().info(f"video plan {source!r} for {task.task_id}: {len(frames)} frames, stride {stride}")

    def make_plan(self, task: convert.TaskData):
        p = self.p
        if p.source == "file":
            plan = load_video_plan(p.video_file, task.horizon, task.frameskip, p.resolution, task_id=task.task_id)
            return plan.frames, task.frameskip, plan.source  # aligned: a generated video's stride is fractional
        library_task = find_task(task.task_id, task.env, task.horizon, p.taskset_dir, p.split)
        severity = None if p.severity < 0 else p.severity
        plan = make_video_plan(library_task, p.source, p.resolution, task.frameskip, severity, p.seed)
        if float(plan.frame_stride).is_integer():
            return plan.raw_frames, int(plan.frame_stride), plan.source
        return plan.frames, task.frameskip, plan.source


if __name__ == "__main__":
    sys.exit(node.run(VideoNode))
