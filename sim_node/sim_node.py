"""sim_node: the Push-T or Wall simulator of the graph.

Publishes task (latched, one per episode), observation + proprio (one per model step, same stamp),
executed_action and episode_status; executes the commands on action. Lockstep: one model step per command that
answers the latest observation (others are stale: dropped, counted); the latest observation is re-sent every
republish_s until answered. Real time: env steps at the env's control rate, the latest command held. A message
on reset starts the next task (at once; a reset before the first episode is ignored). Tasks come from a task set or
from a seed (gvpwm_ros.ros.tasks); past the end of the task set the set starts again (logged). Commands are checked
(gvpwm_ros.ros.limits) before they are read; rejections are logged and counted in episode_status.
/clock carries the simulated time (each episode starts one env step after the previous ended; lockstep: one model
step per executed command; real time: each env step); with use_sim_time the node stamps its messages with it. Its
timers run on a steady clock either way. /diagnostics: the episode, its counters and why it waits (1 Hz).

    python sim_node/sim_node.py --ros-args -p env:=pusht -p horizon:=25 -p mode:=lockstep
"""

from __future__ import annotations

import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from gvpwm_msgs.msg import ActionCommand, EpisodeStatus, Proprioception, Task
from gvpwm_msgs.srv import EpisodeHistory
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import Empty

from gvpwm_ros.envs.pusht_looks import get_look
from gvpwm_ros.ros import convert, diagnostics, node, qos
from gvpwm_ros.ros.node_params import SIM_NODE
from gvpwm_ros.ros.params import declare
from gvpwm_ros.ros.stepping import Episode
from gvpwm_ros.ros.limits import UINT32_MAX
from gvpwm_ros.ros.tasks import pick_task, task_set_index, taskset_size

MODES = ("lockstep", "realtime")


class SimNode(Node):
    def __init__(self, **node_options) -> None:
        """node_options: rclpy Node options (e.g. context, parameter_overrides: an in-process test's)."""
        super().__init__("sim_node", **node_options)
        self.p = declare(self, SIM_NODE)
        if self.p.mode not in MODES or self.p.env not in convert.ENVS:
            raise ValueError(f"mode must be one of {MODES} and env one of {convert.ENVS}, got {self.p.mode!r}, "
                             f"{self.p.env!r}")
        get_look(self.p.look)
        if self.p.look != "default" and self.p.env != "pusht":
            raise ValueError(f"look {self.p.look!r} is a Push-T camera look; env {self.p.env} has only 'default'")
        self.set_size = None  # tasks in the task set (None: tasks from seeds)
        if self.p.seed < 0:  # a missing set or a task_index outside it is a configuration error, told at start
            self.set_size = taskset_size(self.p.env, self.p.horizon, self.p.taskset_dir, self.p.split)
            task_set_index(0, self.p.task_index, self.set_size)
            if self.p.episodes == 0 or self.p.task_index + self.p.episodes > self.set_size:
                runs = f"{self.p.episodes} episodes" if self.p.episodes else "no episode limit"
                self.get_logger().info(f"{runs} from task {self.p.task_index} of {self.set_size}: past the end of "
                                       "the task set it starts again at task 0")
        self.start_token = 0  # a scheduled start runs only if no episode started since it was scheduled
        self.rejections, self.stale, self.held_before = node.Rejections(self.get_logger()), 0, 0
        self.stale_at = None  # time.monotonic() of the last stale command
        self.steady, self.use_sim_time = node.steady_clock(), node.uses_sim_time(self)
        self.sim_ns, self.base_ns, self.tick_ns = 0, 0, 0  # simulated time; its episode's start; one env step
        self.episode, self.episodes_done, self.finished = None, 0, False
        self.obs_stamp, self.sent_at, self.wall_start = None, 0.0, 0.0
        self.observed_at = 0.0  # when the latest observation was first sent (sent_at: also its re-sends)
        self.task_pub = self.create_publisher(Task, "task", qos.LATCHED)
        self.image_pub = self.create_publisher(Image, "observation", qos.OBSERVATION)
        self.proprio_pub = self.create_publisher(Proprioception, "proprio", qos.OBSERVATION)
        self.executed_pub = self.create_publisher(ActionCommand, "executed_action", qos.STATUS)
        self.status_pub = self.create_publisher(EpisodeStatus, "episode_status", qos.STATUS)
        self.clock_pub = self.create_publisher(Clock, "/clock", qos.CLOCK)
        self.create_subscription(ActionCommand, "action", self.on_action, qos.COMMAND)
        self.create_subscription(Empty, "reset", self.on_reset, qos.COMMAND)
        self.create_service(EpisodeHistory, "episode_history", self.on_history)
        self.waiting = True  # for the subscribers, then start_delay_s
        self.create_timer(0.05, self.on_timer, clock=self.steady)
        self.diagnostics = node.Diagnostics(self, "simulation", self.report)

    def later(self, delay_s: float, callback) -> None:
        """Run ``callback`` once, ``delay_s`` from now."""
        def once() -> None:
            timer.cancel()
            self.destroy_timer(timer)
            callback()
        timer = self.create_timer(max(delay_s, 1e-3), once, clock=self.steady)

    def schedule_start(self, delay_s: float) -> None:
        """Start the next episode ``delay_s`` from now, unless one starts before (e.g. on a reset)."""
        token = self.start_token = self.start_token + 1
        self.later(delay_s, lambda: self.start_episode() if token == self.start_token else None)

    def now(self):
        """The node's time: the simulated time with use_sim_time (this node is the clock's source), else the ROS
        clock (system time)."""
        if self.use_sim_time:
            return Time(sec=self.sim_ns // 10**9, nanosec=self.sim_ns % 10**9)
        return self.get_clock().now().to_msg()

    def advance_clock(self) -> None:
        """The simulated time of the running episode's env step, published on /clock."""
        self.sim_ns = self.base_ns + self.episode.env_step * self.tick_ns
        self.publish_clock()

    def publish_clock(self) -> None:
        self.clock_pub.publish(Clock(clock=Time(sec=self.sim_ns // 10**9, nanosec=self.sim_ns % 10**9)))

    def report(self) -> diagnostics.Report:
        ep, p = self.episode, self.p
        waiting_for = (max(p.wait_for_subscribers - self.image_pub.get_subscription_count(), 0)
                       if self.waiting else 0)
        lockstep_open = p.mode == "lockstep" and ep is not None and not ep.ended and not ep.done
        health = diagnostics.SimHealth(
            rejected=self.rejections.count, last_rejection=self.rejections.last, rejection_age_s=self.rejections.age_s,
            mode=p.mode, waiting_for_subscribers=waiting_for, task_id=ep.task.task_id if ep else "",
            step=ep.step if ep else 0, horizon=ep.task.horizon if ep else 0,
            episode=self.episodes_done + (0 if ep is None or ep.ended else 1) if ep else 0,
            episode_ended=bool(ep and ep.ended), success=bool(ep and ep.info.get("success", False)),
            episodes_done=self.episodes_done, episodes=p.episodes, stale=self.stale,
            stale_age_s=None if self.stale_at is None else time.monotonic() - self.stale_at,
            held_actions=self.held_before + (ep.held if ep else 0), sim_time_s=self.sim_ns / 1e9,
            waiting_for_command_s=time.monotonic() - self.observed_at if lockstep_open else None)
        return diagnostics.sim_report(health)

    # --- episodes ------------------------------------------------------------------------------------------
    def start_episode(self) -> None:
        p = self.p
        self.start_token += 1  # any start still scheduled is void: this is the episode
        task = pick_task(p.env, p.horizon, self.episodes_done, p.taskset_dir, p.task_index, p.seed, p.split,
                         wrap=True)
        if self.set_size and self.episodes_done > 0 and (p.task_index + self.episodes_done) % self.set_size == 0:
            self.get_logger().info(f"task set {p.env}_T{p.horizon} done ({self.set_size} tasks): starting again at "
                                   f"task 0 (episode {self.episodes_done + 1})")
        self.held_before += self.episode.held if self.episode is not None else 0
        task = task.seen_through(p.look)
        self.episode = Episode(task, p.resolution)
        self.tick_ns = 10**9 // int(self.episode.env.metadata["render_fps"])
        self.base_ns = self.sim_ns + self.tick_ns  # a reset takes one env step of simulated time
        self.advance_clock()  # before the task: nodes with use_sim_time stamp it after this time
        goal = task.goal_image(p.resolution)
        data = convert.TaskData(task.task_id, task.env, task.horizon, task.frameskip, goal, task.start_state,
                                task.layout if task.env == "wall" else None)
        self.task_pub.publish(convert.task_to_msg(data, self.now()))
        self.get_logger().info(f"episode {self.episodes_done + 1}: task {task.task_id} ({p.mode})")
        self.wall_start = time.monotonic()
        self.publish_observation()
        if p.mode == "realtime":
            self.timer = self.create_timer(1.0 / (self.episode.env.metadata["render_fps"] * p.real_time_factor),
                                           self.on_tick, clock=self.steady)

    def on_reset(self, _msg) -> None:
        if self.episode is None:  # the first episode starts once the subscribers are there
            self.get_logger().info("reset before the first episode: ignored")
            return
        self.next_episode()

    def next_episode(self) -> None:
        if self.episode is not None and not self.episode.ended:
            self.end_episode(aborted=True)
        if self.p.episodes == 0 or self.episodes_done < self.p.episodes:
            self.start_episode()
        else:
            self.get_logger().info(f"reset after the last of {self.p.episodes} episode(s): ignored")

    def end_episode(self, aborted: bool = False) -> None:
        ep, self.episodes_done = self.episode, self.episodes_done + 1
        if self.p.mode == "realtime":
            self.destroy_timer(self.timer)
        sim_s = ep.env_step / ep.env.metadata["render_fps"]
        rtf = sim_s / max(time.monotonic() - self.wall_start, 1e-9)
        self.get_logger().info(f"episode {ep.task.task_id} {'aborted' if aborted else 'done'}: success "
                               f"{bool(ep.info.get('success', False))}, {ep.step} steps, real-time factor {rtf:.2f}")
        ep.ended = True  # kept until the next episode starts: its status still reports the counters
        if self.p.episodes and self.episodes_done >= self.p.episodes:
            self.finished = self.p.exit_when_done
        elif self.p.auto_reset and not aborted:
            self.schedule_start(0.1)

    def publish_observation(self) -> None:
        ep, stamp = self.episode, self.now()
        obs = ep.observe()
        self.obs_stamp, self.sent_at = stamp, time.monotonic()
        self.observed_at = self.sent_at
        ep.log_observation(stamp, obs)
        self.image_pub.publish(convert.image_to_msg(obs["pixels"], stamp))
        self.proprio_pub.publish(convert.proprio_to_msg(obs["proprio"], ep.task.task_id, ep.step, stamp))
        self.publish_status()

    def on_history(self, request: EpisodeHistory.Request, response: EpisodeHistory.Response):
        """The running episode so far, for a planner that (re)starts mid-episode."""
        ep = self.episode
        if ep is None or ep.ended or request.task_id != ep.task.task_id:
            response.found = False
            return response
        response.found, response.task_id, response.step = True, ep.task.task_id, len(ep.observations) - 1
        response.observations = [convert.image_to_msg(pixels, stamp) for stamp, pixels, _ in ep.observations]
        response.proprio = [convert.proprio_to_msg(values, ep.task.task_id, i, stamp)
                            for i, (stamp, _, values) in enumerate(ep.observations)]
        response.executed = [convert.action_to_msg(chunk, i, ep.task.task_id, ep.observations[i][0], Time())
                             for i, chunk in enumerate(ep.executed_chunks[: len(ep.observations) - 1])]
        self.get_logger().info(f"episode history of {ep.task.task_id} sent: {len(ep.observations)} observations")
        return response

    def publish_status(self) -> None:
        if self.episode is not None:
            held = self.held_before + self.episode.held
            status = self.episode.status(self.rejections.status_count, self.rejections.last,
                                         min(self.stale, UINT32_MAX), min(held, UINT32_MAX))
            self.status_pub.publish(convert.episode_status_to_msg(status, self.now()))

    # --- commands --------------------------------------------------------------------------------------------
    def on_action(self, msg: ActionCommand) -> None:
        ep = self.episode
        try:
            chunk = convert.msg_to_action(msg)
            if ep is not None and msg.task_id != ep.task.task_id:
                raise ValueError(f"it is for task {msg.task_id!r}, the running task is {ep.task.task_id!r}")
            if ep is not None and chunk.shape != (ep.k, 2):
                raise ValueError(f"chunk of shape {chunk.shape}, expected (frameskip, 2) = ({ep.k}, 2)")
        except ValueError as exc:
            self.rejections(f"action command for step {msg.step_index}", str(exc))
            return self.publish_status()
        received = self.now()
        if ep is None or ep.ended or ep.done or not self.fresh(msg):
            self.stale, self.stale_at = self.stale + 1, time.monotonic()
            return self.publish_status()
        if self.p.mode == "realtime":
            return ep.accept(chunk, (msg.observation_stamp, received))
        ep.execute(chunk)
        self.advance_clock()
        self.executed_pub.publish(convert.action_to_msg(chunk, msg.step_index, ep.task.task_id, msg.observation_stamp,
                                                        received))
        delay = self.p.step_period_s - (time.monotonic() - self.sent_at)
        if delay > 0:
            self.later(delay, self.after_step)
        else:
            self.after_step()

    def fresh(self, msg: ActionCommand) -> bool:
        ep = self.episode
        if self.p.mode == "lockstep":
            return msg.step_index == ep.step and msg.observation_stamp == self.obs_stamp
        return 0 <= ep.step - msg.step_index <= self.p.stale_steps

    def after_step(self) -> None:
        self.publish_observation()  # after the last step too: the bag then holds the final frame
        if self.episode.done:
            self.end_episode()

    def on_tick(self) -> None:
        """Real time: catch up with the wall clock, one env step at a time."""
        ep = self.episode
        target = int((time.monotonic() - self.wall_start) * self.p.real_time_factor * ep.env.metadata["render_fps"])
        while ep is self.episode and ep.env_step < target and not ep.done:
            tick_done = ep.tick()
            self.advance_clock()
            if tick_done:  # stamps: the observation the command in force answered, and when it was taken up
                answered, taken_up = ep.command_stamps or (Time(), self.now())
                self.executed_pub.publish(convert.action_to_msg(ep.take_executed(), ep.step - 1, ep.task.task_id,
                                                                answered, taken_up))
                self.after_step()

    def close(self) -> None:
        """Before exiting on exit_when_done: wait until the subscribers have the last messages."""
        for publisher in (self.image_pub, self.proprio_pub, self.executed_pub, self.status_pub):
            try:
                publisher.wait_for_all_acked(Duration(seconds=2.0))
            except _rclpy.RCLError:  # stopped by a signal meanwhile: the context is gone, nothing to wait for
                return

    def on_timer(self) -> None:
        """Start once the subscribers are there; lockstep: re-send the latest observation while none answers it."""
        if self.waiting and self.image_pub.get_subscription_count() >= self.p.wait_for_subscribers:
            self.waiting = False
            self.schedule_start(self.p.start_delay_s)
        ep = self.episode
        if (self.p.mode == "lockstep" and ep is not None and not ep.ended and not ep.done and self.obs_stamp is not None
                and time.monotonic() - self.sent_at > self.p.republish_s):
            stamp, self.sent_at = self.obs_stamp, time.monotonic()
            self.publish_clock()  # for a node with use_sim_time that started late
            obs = ep.observe()
            self.image_pub.publish(convert.image_to_msg(obs["pixels"], stamp))
            self.proprio_pub.publish(convert.proprio_to_msg(obs["proprio"], ep.task.task_id, ep.step, stamp))


def main() -> int:
    """The executable's entry point (`python sim_node/sim_node.py` or `ros2 run gvpwm_ros sim_node`)."""
    return node.run(SimNode)


if __name__ == "__main__":
    sys.exit(main())
