"""What every node process here shares: its ROS environment, init/spin/shutdown, and rejection counting.

``run(make_node)`` sets LOCALHOST discovery and the domain id (``environment.apply_to_current_process``), spins
the node until SIGINT/SIGTERM (rclpy's handlers) or until ``node.finished`` is set (exit code ``node.exit_code``,
default 0), and shuts down cleanly.
A ``ValueError`` while the node is built (a bad parameter) is reported in one line, exit code 2.
"""

from __future__ import annotations

import sys

from gvpwm_ros.ros.environment import apply_to_current_process


def run(make_node, args=None) -> int:
    apply_to_current_process()
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=args)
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
        if node is not None:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


class Rejections:
    """Count and log rejected input messages; the count goes into the node's status messages."""

    def __init__(self, logger) -> None:
        self.logger, self.count, self.last = logger, 0, ""

    def __call__(self, what: str, reason: str) -> None:
        self.count += 1
        self.last = f"{what}: {reason}"
        self.logger.warning(f"rejected {self.last} (rejections so far: {self.count})")
