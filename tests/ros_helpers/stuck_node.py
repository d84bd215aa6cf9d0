"""A node run by gvpwm_ros.ros.node.run that hangs where a real one could (for the hang diagnostics' tests).

    python stuck_node.py teardown   # its work is done at once, then destroying it takes 60 s (a middleware hang)
    python stuck_node.py deaf       # it ignores SIGINT and SIGTERM, as a node stuck inside the middleware does

Prints "spinning" once it spins. The caller sets the ROS environment (tests' ros_env).
"""

from __future__ import annotations

import signal
import sys
import time

from rclpy.node import Node

from gvpwm_ros.ros import node


class StuckNode(Node):
    def __init__(self, mode: str) -> None:
        super().__init__("stuck_node")
        self.mode = mode
        self.finished = mode == "teardown"
        if mode == "deaf":
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)
        print("spinning", flush=True)

    def destroy_node(self) -> None:
        if self.mode == "teardown":
            time.sleep(60)
        super().destroy_node()


if __name__ == "__main__":
    sys.exit(node.run(lambda: StuckNode(sys.argv[1])))
