"""planner_node: GVP-WM (or a baseline) in receding horizon on each new observation.

Subscribes to task, video_plan, observation and proprio (paired by stamp); publishes action, planner_status and,
optionally, imagined. Inputs are checked against gvpwm_ros.ros.limits before anything is allocated (task horizon up
to max_horizon, frameskip, plan frame count and span, image sizes, proprioception dimension and magnitude); a
rejection is logged and counted in planner_status. An observation counts as answered only once its command is
published: one whose solve failed or was superseded before it ran is solved again when sim_node re-sends it.
Solves run in a PlanningWorker thread, so the executor stays free: a new task or plan supersedes a running solve
(its result is dropped), and SIGINT/SIGTERM stop the node at once. With prepare
(env:horizon) the planner is built before the observation subscription exists, so sim_node, which waits for it,
starts only when a compile (planner_overrides {"compile": true}) is done. /diagnostics (1 Hz, steady clock):
the last solve's time against the model step (WARN when over it with realtime), waiting for a task or its plan
(WARN), recent rejections (WARN), a planner that cannot be built (ERROR, sent before the node exits 2). With
use_sim_time the stamps it writes are /clock's. Started mid-episode (a restart), it asks sim_node's episode_history
service for the episode so far and replays the solves it missed before planning the current step, so a lockstep
episode goes on as if the planner had never stopped; without the service it plans from a fresh history (logged).

    python planner_node/planner_node.py --ros-args --params-file planner.yaml
"""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
from gvpwm_msgs.msg import ActionCommand, PlannerStatus, Proprioception, Task, VideoPlan
from gvpwm_msgs.srv import EpisodeHistory
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import Image

from gvpwm_ros.planning.base import PlanningProblem
from gvpwm_ros.ros import convert, diagnostics, limits, node, qos
from gvpwm_ros.ros.node_params import PLANNER_NODE
from gvpwm_ros.ros.params import declare
from gvpwm_ros.ros.planning_worker import (Job, ObservationHistory, PlanningWorker, ProblemSpec, StampPairs,
                                           align_plan, imagined_frames, method_uses_video, parse_overrides,
                                           parse_prepare, recover_history)

STATUS_KEYS = ("cost_total", "cost_video", "cost_goal", "cost_action", "dynamics_violation")
PENDING_PLANS_KEPT = 4  # video plans kept for tasks not received yet
ANSWERED_KEPT = 256  # stamps of answered observations remembered (re-sends of older ones are long over)


class PlannerNode(Node):
    def __init__(self, **node_options) -> None:
        """node_options: rclpy Node options (e.g. context, parameter_overrides: an in-process test's)."""
        super().__init__("planner_node", **node_options)
        self.p = declare(self, PLANNER_NODE)
        self.overrides = parse_overrides(self.p.planner_overrides)
        self.needs_video = method_uses_video(self.p.method, self.p.ablation, self.overrides, self.p.preset)
        if self.p.torch_threads > 0:
            import torch

            torch.set_num_threads(self.p.torch_threads)
        prebuilt = None
        setting = parse_prepare(self.p.prepare)
        if setting is not None:  # before any subscription: sim_node starts once it sees the observation one
            t0 = time.perf_counter()
            try:
                prebuilt = (setting, self.make_planner(*setting))
            except Exception as exc:  # e.g. no checkpoint: a configuration error, reported as one (exit code 2)
                raise ValueError(f"prepare {self.p.prepare}: cannot build the planner: "
                                 f"{type(exc).__name__}: {exc}") from exc
            seconds = time.perf_counter() - t0
            self.get_logger().info(f"planner built for {setting[0]} T={setting[1]} in {seconds:.1f} s (prepare)")
        self.lock, self.closing = threading.Lock(), False  # state shared with the worker thread
        self.rejections = node.Rejections(self.get_logger())
        self.task, self.episode, self.plan, self.history = None, None, None, None
        self.pending_plans: dict[str, VideoPlan] = {}  # by task id, for tasks not (yet) received; newest last
        self.generation, self.latest, self.pairs = 0, None, StampPairs()
        self.answered: dict[int, None] = {}  # stamps (ns) whose command was published, oldest first
        self.in_flight: set[int] = set()  # stamps submitted to the worker, not answered yet
        self.history_client = self.create_client(EpisodeHistory, "episode_history")
        self.recovery: int | None = None  # the generation whose history was asked for (once per task and plan)
        self.action_pub = self.create_publisher(ActionCommand, "action", qos.COMMAND)
        self.status_pub = self.create_publisher(PlannerStatus, "planner_status", qos.STATUS)
        self.imagined_pub = self.create_publisher(VideoPlan, "imagined", qos.STATUS) if self.p.publish_imagined else None
        self.create_subscription(Task, "task", self.on_task, qos.LATCHED)
        self.create_subscription(VideoPlan, "video_plan", self.on_video_plan, qos.LATCHED)
        self.create_subscription(Image, "observation", self.on_image, qos.OBSERVATION)
        self.create_subscription(Proprioception, "proprio", self.on_proprio, qos.OBSERVATION)
        self.build_error, self.solves, self.last_step, self.last_solve_s = "", 0, 0, 0.0  # for the diagnostics
        self.diagnostics = node.Diagnostics(self, "planning", self.report)
        self.worker = PlanningWorker(self.make_planner, self.on_result, self.on_error, prebuilt=prebuilt)
        self.get_logger().info(f"planner {self.p.method} ready (video plan {'needed' if self.needs_video else 'unused'})")

    def make_planner(self, env: str, horizon: int):
        from gvpwm_ros.planning.factory import make_planner

        return make_planner(self.p.method, env, horizon, world_model=self.p.world_model or None,
                            idm=self.p.idm or None, ablation=self.p.ablation or None, overrides=self.overrides,
                            preset=self.p.preset)

    def report(self) -> diagnostics.Report:
        task = self.task
        return diagnostics.planner_report(diagnostics.PlannerHealth(
            rejected=self.rejections.count, last_rejection=self.rejections.last, rejection_age_s=self.rejections.age_s,
            method=self.p.method, build_error=self.build_error, task_id=task.task_id if task else "",
            needs_video=self.needs_video, has_plan=self.plan is not None, realtime=self.p.realtime,
            frameskip=task.frameskip if task else 0, solves=self.solves, last_step=self.last_step,
            last_solve_s=self.last_solve_s))

    # --- inputs ------------------------------------------------------------------------------------------
    def reject(self, what: str, reason: str) -> None:
        self.rejections(what, reason)
        self.publish_status(None, {}, solved=False)

    def on_task(self, msg: Task) -> None:
        try:
            task = convert.msg_to_task(msg, expected_size=self.p.resolution, max_horizon=self.p.max_horizon)
        except ValueError as exc:
            return self.reject(f"task {limits.clip_text(repr(msg.task_id), 80)}", str(exc))
        episode = (task.task_id, convert.time_to_ns(msg.header.stamp))  # the same task issued again is a new episode
        if episode == self.episode:
            return
        self.task, self.plan, self.episode = task, None, episode
        self.get_logger().info(f"task {task.task_id}: {task.env}, T={task.horizon}")
        pending = self.pending_plans.pop(task.task_id, None)
        if pending is not None:
            self.on_video_plan(pending)
        else:
            self.new_problem()

    def on_video_plan(self, msg: VideoPlan) -> None:
        if len(msg.task_id) > limits.MAX_TEXT_CHARS:
            return self.reject("video plan", f"task_id has {len(msg.task_id)} characters, at most "
                                             f"{limits.MAX_TEXT_CHARS} are accepted")
        if self.task is None or msg.task_id != self.task.task_id:
            # for a task not (yet) received: kept until it arrives (a few, by task id: one for another task
            # arriving meanwhile must not push out the plan of the task that comes next)
            self.pending_plans.pop(msg.task_id, None)
            self.pending_plans[msg.task_id] = msg
            while len(self.pending_plans) > PENDING_PLANS_KEPT:
                del self.pending_plans[next(iter(self.pending_plans))]
            return
        try:
            frames, stride, _, _ = convert.msg_to_video_plan(msg, self.p.resolution, self.task.horizon,
                                                             self.task.frameskip)  # sizes first
            self.plan = align_plan(frames, stride, self.task.horizon, self.task.frameskip)
        except ValueError as exc:
            return self.reject(f"video plan for {limits.clip_text(repr(msg.task_id), 80)}", str(exc))
        self.get_logger().info(f"video plan {msg.source!r} for {msg.task_id}: {len(frames)} frames, stride {stride}")
        self.new_problem()

    def new_problem(self) -> None:
        """A new task or plan: a fresh history, and (when ready) a new problem for the worker."""
        with self.lock:
            self.generation += 1
            self.history, self.answered, self.in_flight = ObservationHistory(self.task.frameskip), {}, set()
        if self.needs_video and self.plan is None:
            return
        problem = PlanningProblem(self.task.goal_image, self.task.horizon, self.plan, self.task.task_id)
        self.worker.set_problem(ProblemSpec(self.generation, self.task.env, self.task.horizon, problem))
        if self.latest is not None:
            self.on_observation(*self.latest)

    def on_image(self, msg: Image) -> None:
        try:
            self.pair(msg, "image", convert.msg_to_image(msg, self.p.resolution).copy())
        except ValueError as exc:
            self.reject("observation", str(exc))

    def on_proprio(self, msg: Proprioception) -> None:
        env = self.task.env if self.task is not None and msg.task_id == self.task.task_id else None
        try:
            limits.check_text(msg.task_id, "proprio task_id")
            values = convert.msg_to_proprio(msg, env=env, max_abs=self.p.max_proprio_abs)
            self.pair(msg, "proprio", (msg.task_id, msg.step_index, values))
        except ValueError as exc:
            self.reject("proprio", str(exc))

    def pair(self, msg, kind: str, value) -> None:
        pair = self.pairs.add(convert.time_to_ns(msg.header.stamp), kind, value)
        if pair is not None:
            task_id, step, proprio = pair["proprio"]
            self.latest = (msg.header.stamp, task_id, step, pair["image"], proprio)
            self.on_observation(*self.latest)

    def on_observation(self, stamp, task_id: str, step: int, pixels: np.ndarray, proprio: np.ndarray) -> None:
        key = convert.time_to_ns(stamp)
        if (self.task is None or task_id != self.task.task_id or self.worker.current_generation() != self.generation
                or key in self.answered or key in self.in_flight or step >= self.task.horizon):
            return  # not ready yet (kept as latest), answered or being solved (a re-sent observation), or the final
        try:  # the proprio was checked against this task's env on arrival unless it came first: check it now
            limits.check_proprio(proprio, self.task.env, self.p.max_proprio_abs)
        except ValueError as exc:
            self.latest = None
            return self.reject(f"observation for step {step}", str(exc))
        if (self.action_pub.get_subscription_count() < self.p.wait_for_subscribers
                or self.status_pub.get_subscription_count() < self.p.wait_for_subscribers - 1):
            return  # the recorder has not matched our publishers yet: answering now would leave commands unrecorded
        if step > 0 and not self.history.pixels and self.recovery != self.generation:
            return self.recover(stamp, task_id, step)  # a mid-episode start: the episode so far first
        try:
            with self.lock:
                self.history.add_observation(step, pixels, proprio)
                job = Job(self.generation, task_id, step, self.history.history(step), stamp)
                self.in_flight.add(key)  # only once the job exists: a history that cannot be made marks nothing
        except ValueError as exc:
            self.latest = None
            return self.reject(f"observation for step {step}", str(exc))
        replaced = self.worker.submit(job)
        if replaced is not None:  # superseded before it ran: not answered, a re-send is solved again
            self.unmark(replaced)

    def recover(self, stamp, task_id: str, step: int) -> None:
        """Ask sim_node for the episode so far; its answer (on_history) rebuilds the history and submits this step
        with the missed solves to replay. Without the service: plan from a fresh history, as before."""
        self.recovery = self.generation
        if not self.history_client.service_is_ready():
            self.get_logger().warning(f"started at step {step} of {task_id} and no episode_history service: planning "
                                      "from the observations seen from now on")
            return self.on_observation(*self.latest) if self.latest else None
        key = convert.time_to_ns(stamp)
        self.in_flight.add(key)  # re-sends wait for the answer
        generation = self.generation
        future = self.history_client.call_async(EpisodeHistory.Request(task_id=task_id))
        future.add_done_callback(lambda f: self.on_history(f, generation, key, stamp, task_id, step))

    def on_history(self, future, generation: int, key: int, stamp, task_id: str, step: int) -> None:
        self.in_flight.discard(key)
        if generation != self.generation or self.closing:
            return
        try:
            response = future.result()
            if not response.found or response.task_id != task_id or response.step < step:
                raise ValueError(f"sim_node holds no episode of {task_id} up to step {step}")
            n = step + 1  # the observations up to the one being answered
            pixels = [convert.msg_to_image(m, self.p.resolution) for m in response.observations[:n]]
            proprio = [convert.msg_to_proprio(m, env=self.task.env, max_abs=self.p.max_proprio_abs)
                       for m in response.proprio[:n]]
            executed = [convert.msg_to_action(m) for m in response.executed[:step]]
            with self.lock:
                self.history, replay = recover_history(self.task.frameskip, pixels, proprio, executed)
                job = Job(self.generation, task_id, step, self.history.history(step), stamp, replay=replay)
                self.in_flight.add(key)
        except Exception as exc:  # a failed call or a bad answer: plan from what is seen from now on
            self.reject(f"episode history of {task_id}", f"{type(exc).__name__}: {exc}")
            return self.on_observation(*self.latest) if self.latest else None
        self.get_logger().info(f"resuming {task_id} at step {step}: replaying {step} solve(s) of the episode so far")
        replaced = self.worker.submit(job)
        if replaced is not None:
            self.unmark(replaced)

    def unmark(self, job: Job) -> None:
        """``job`` was not answered (its solve failed, or it never ran): its observation is open again."""
        with self.lock:
            if job.generation == self.generation:
                key = convert.time_to_ns(job.observation_stamp)
                self.in_flight.discard(key)
                self.answered.pop(key, None)

    # --- results (worker thread) ------------------------------------------------------------------------
    def on_result(self, job: Job, result, seconds: float) -> None:
        actions = np.asarray(result.actions)
        key = convert.time_to_ns(job.observation_stamp)
        with self.lock:
            if job.generation != self.generation or self.closing:
                return
            k = self.history.frameskip
            good = actions.shape == (k, 2) and bool(np.all(np.isfinite(actions)))
            if good:  # before publishing: the next observation may arrive at once and needs this chunk
                self.history.add_action(job.step, actions)
                self.in_flight.discard(key)
                self.answered[key] = None
                while len(self.answered) > ANSWERED_KEPT:
                    del self.answered[next(iter(self.answered))]
        if not good:
            return self.on_error(job, f"planner returned actions of shape {actions.shape}, expected ({k}, 2) "
                                      "finite", "")
        now = self.get_clock().now().to_msg()
        try:
            command = convert.action_to_msg(actions, job.step, job.task_id, job.observation_stamp, now)
            self.action_pub.publish(command)
        except Exception:  # e.g. actions that overflow float32: not published, so not answered (reported by the worker)
            self.unmark(job)
            raise
        info = dict(result.info, solve_time_s=result.info.get("solve_time_s", seconds))
        self.solves, self.last_step, self.last_solve_s = self.solves + 1, job.step, float(info["solve_time_s"])
        self.publish_status(job, info, solved=True)
        if self.imagined_pub is not None:
            self.publish_imagined(job)  # in this thread, before the next solve changes the solution

    def on_error(self, job: Job | None, message: str, trace: str, fatal: bool = False) -> None:
        if self.closing:
            return
        if fatal:  # no planner for the task (e.g. a missing checkpoint): nothing this node can do, exit
            self.get_logger().fatal(message)
            self.build_error = limits.clip_text(message)
            self.diagnostics.publish()  # the ERROR, before the node exits (close() waits for it to be taken)
            self.exit_code, self.finished = 2, True
            return
        if job is not None:
            self.unmark(job)  # a failed solve answered nothing: sim_node's re-send is solved again
        self.get_logger().error(f"planning step {job.step} of {job.task_id} failed: {message}\n{trace}")
        self.reject(f"step {job.step} of {job.task_id}", f"planning failed: {message}")

    def publish_status(self, job: Job | None, info: dict, solved: bool) -> None:
        values = {k: float(np.nan_to_num(info.get(k, 0.0))) for k in (*STATUS_KEYS, "solve_time_s")}
        status = convert.PlannerStatusData(
            task_id=job.task_id if job else (self.task.task_id if self.task else ""), step_index=job.step if job else 0,
            method=self.p.method, iterations=int(info.get("iterations", 0)),
            rejected_messages=self.rejections.status_count, last_rejection=self.rejections.last, solved=solved,
            **values)
        self.status_pub.publish(convert.planner_status_to_msg(status, self.get_clock().now().to_msg()))

    def publish_imagined(self, job: Job) -> None:
        frames = imagined_frames(self.worker.planner)
        if frames is not None:
            self.imagined_pub.publish(convert.video_plan_to_msg(frames, self.task.frameskip, "imagined", job.task_id,
                                                                self.get_clock().now().to_msg()))

    def close(self) -> None:
        with self.lock:
            self.closing = True
        self.worker.stop(timeout=0.5)
        if self.build_error:
            try:
                self.diagnostics.publisher.wait_for_all_acked(Duration(seconds=1.0))
            except Exception:  # the context went down meanwhile (a signal): nothing to wait for
                pass


def main() -> int:
    """The executable's entry point (`python planner_node/planner_node.py` or `ros2 run gvpwm_ros planner_node`)."""
    code = node.run(PlannerNode)
    if any(t.name == "planning-worker" and t.is_alive() for t in threading.enumerate()):
        sys.stdout.flush()  # a solve is still running: its result is not wanted, do not wait for it
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
