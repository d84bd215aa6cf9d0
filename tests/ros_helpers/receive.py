"""Receive one gvpwm_msgs message and print it as one JSON line (see messages.to_plain).

    python receive.py KIND TOPIC [--timeout S]

Exits 0 when a message arrived, 3 when none did within the timeout. Subscribes with the
QoS profile the node graph uses for KIND. The caller sets the ROS environment.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy

from gvpwm_ros.ros import qos
from gvpwm_ros.ros.node import try_shutdown
from messages import qos_name, sample, to_plain


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("kind")
    parser.add_argument("topic")
    parser.add_argument("--timeout", type=float, default=20.0)
    args = parser.parse_args()

    received = []
    rclpy.init()
    try:
        node = rclpy.create_node(f"receive_{args.kind.lower()}")
        node.create_subscription(type(sample(args.kind)), args.topic, received.append, getattr(qos, qos_name(args.kind)))
        deadline = time.monotonic() + args.timeout
        while not received and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        try_shutdown()
    if not received:
        print(f"no {args.kind} on {args.topic} within {args.timeout} s", file=sys.stderr)
        return 3
    print(json.dumps(to_plain(received[0])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
