"""What every node process here shares: its ROS environment, init/spin/shutdown, and rejection counting.

``run(make_node)`` sets LOCALHOST discovery and the domain id (``environment.apply_to_current_process``), spins
the node until SIGINT/SIGTERM (rclpy's handlers) or until ``node.finished`` is set (exit code ``node.exit_code``,
default 0), and shuts down cleanly.
A ``ValueError`` while the node is built (a bad parameter) is reported in one line, exit code 2.

A node that hangs says where: SIGUSR1 writes every thread's stack to stderr (the launcher sends it to a node that
outlived SIGINT by its grace period, before SIGTERM), and a middleware teardown (destroying the node, shutting
rclpy down) that takes over TEARDOWN_S writes them and exits 1. Both are faulthandler's, in C, so they work while
the main thread is stuck inside the middleware, where rclpy's own handlers (it takes SIGINT and SIGTERM) cannot
run. Seen once in the test suite: video_node outlived SIGINT and SIGTERM after its episode and was SIGKILLed.
"""

from __future__ import annotations

import faulthandler
import signal
import sys
import time

from gvpwm_ros.ros.environment import apply_to_current_process


TEARDOWN_S = 3.0
"""Seconds a node's teardown may take (under the launcher's 5 s SIGINT grace) before its stacks are dumped and it
exits 1."""


def dump_stacks_on_sigusr1() -> None:
    """SIGUSR1 (e.g. `kill -USR1 PID`) writes every thread's Python stack to stderr; the process goes on."""
    faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)


def try_shutdown() -> None:
    """rclpy.try_shutdown() that tolerates rclpy's own SIGINT handler winning a race: it shuts the context down from
    its own thread, and when that lands between try_shutdown's ok() check and its shutdown, rcl raises "rcl_shutdown
    already called". The context is then down, as asked; any other failure, or a context still up, is raised.
    Seen once in the test suite, in a publisher stopped by SIGINT."""
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError

    try:
        rclpy.try_shutdown()
    except RCLError:
        if rclpy.ok():
            raise


def run(make_node, args=None) -> int:
    apply_to_current_process()
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=args)
    dump_stacks_on_sigusr1()
    node, code = None, 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, "finished", False):
            executor.spin_once(timeout_sec=0.1)
        code = getattr(node, "exit_code", 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # A signal can invalidate the context while a callback is publishing: a shutdown, not a failure.
        if rclpy.ok():
            raise
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None and hasattr(node, "close"):
            node.close()  # the node's own bounded wait (sim_node: for its last messages to be acknowledged)
        faulthandler.dump_traceback_later(TEARDOWN_S, exit=True)
        try:
            if node is not None:
                node.destroy_node()
            try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
    return code


class Rejections:
    """Count and log rejected input messages; the count goes into the node's status messages.

    The reason is cut to limits.MAX_REASON_CHARS (a hostile message can name itself at any length); ``status_count``
    is the count as a status message's uint32 holds it (it saturates there)."""

    def __init__(self, logger) -> None:
        self.logger, self.count, self.last, self.last_at = logger, 0, "", None

    def __call__(self, what: str, reason: str) -> None:
        from gvpwm_ros.ros.limits import clip_text

        self.count += 1
        self.last, self.last_at = clip_text(f"{what}: {reason}"), time.monotonic()
        self.logger.warning(f"rejected {self.last} (rejections so far: {self.count})")

    @property
    def status_count(self) -> int:
        from gvpwm_ros.ros.limits import UINT32_MAX

        return min(self.count, UINT32_MAX)

    @property
    def age_s(self) -> float | None:
        """Seconds since the last rejection (None: none yet)."""
        return None if self.last_at is None else time.monotonic() - self.last_at


def steady_clock():
    """A steady (monotonic, wall-rate) clock for timers that must run whatever the node's time is: with
    use_sim_time a timer on the node's own clock waits for /clock (forever, when nothing publishes it)."""
    from rclpy.clock import Clock, ClockType

    return Clock(clock_type=ClockType.STEADY_TIME)


def uses_sim_time(ros_node) -> bool:
    return bool(ros_node.get_parameter("use_sim_time").value)


DIAGNOSTICS_PERIOD_S = 1.0


class Diagnostics:
    """Publish one DiagnosticStatus (name "<node>: <title>") on /diagnostics every DIAGNOSTICS_PERIOD_S on a steady
    clock; ``report()`` returns a gvpwm_ros.ros.diagnostics.Report. ``publish()`` sends one at once."""

    def __init__(self, ros_node, title: str, report) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from gvpwm_ros.ros import qos

        self.node, self.report = ros_node, report
        self.name = f"{ros_node.get_name()}: {title}"
        self.hardware_id = ros_node.get_fully_qualified_name()
        self.publisher = ros_node.create_publisher(DiagnosticArray, "/diagnostics", qos.STATUS)
        self.timer = ros_node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish, clock=steady_clock())

    def message(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        from gvpwm_ros.ros.limits import clip_text

        report = self.report()
        status = DiagnosticStatus(level=bytes([report.level]), name=self.name, message=clip_text(report.message, 1000),
                                  hardware_id=self.hardware_id,
                                  values=[KeyValue(key=k, value=clip_text(v)) for k, v in report.values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return msg

    def publish(self) -> None:
        self.publisher.publish(self.message())
