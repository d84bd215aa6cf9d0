"""Publish a sample gvpwm_msgs message until SIGINT or a deadline.

    python publish.py KIND TOPIC [--once] [--max-seconds S]

Repeats every 0.1 s (so volatile subscribers that match late still get one), or with
--once publishes a single time and prints "published" (for late-joiner tests of LATCHED).
Exits 0 on SIGINT/SIGTERM. The caller sets the ROS environment (tests' ros_env).
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException

from gvpwm_ros.ros import qos
from gvpwm_ros.ros.node import try_shutdown
from messages import qos_name, sample


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("kind")
    parser.add_argument("topic")
    parser.add_argument("--once", action="store_true")
    parser.add_argument("--max-seconds", type=float, default=30.0)
    args = parser.parse_args()

    msg = sample(args.kind)
    rclpy.init()
    try:
        node = rclpy.create_node(f"publish_{args.kind.lower()}")
        publisher = node.create_publisher(type(msg), args.topic, getattr(qos, qos_name(args.kind)))
        if args.once:
            publisher.publish(msg)
            print("published", flush=True)
        else:
            node.create_timer(0.1, lambda: publisher.publish(msg))
        deadline = time.monotonic() + args.max_seconds
        while rclpy.ok() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:  # SIGINT's handler shut the context down under a timer's publish: stopped, as asked
        if rclpy.ok():
            raise
    finally:
        try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
