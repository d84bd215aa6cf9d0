"""`gvpwm record`: every topic of the graph into a rosbag2 MCAP bag until Ctrl-C or SIGTERM."""

from __future__ import annotations

import argparse

HELP = "record every graph topic into a rosbag2 bag (MCAP + metadata.yaml) until Ctrl-C or SIGTERM"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bag", default="", help="bag folder to create (default bags/<date>-<time>)")
    parser.add_argument("--topics", default="", help="comma-separated topics (default: all of the graph)")
    parser.add_argument("--depth", type=int, default=None,
                        help="history depth of each subscription, messages (default 1000): the middleware's queue "
                             "for the recorder; a burst beyond it is lost, counted and reported")
    parser.add_argument("--namespace", default="", help="the graph's namespace, e.g. /robot1")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID, else a free one, printed)")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.ros.environment import apply_to_current_process
    from gvpwm_ros.ros.record import main as record

    domain_id = apply_to_current_process(args.domain_id)
    print(f"gvpwm record: ROS_DOMAIN_ID={domain_id}, LOCALHOST discovery", flush=True)
    ros_args = ["--ros-args"]
    for name in ("bag", "topics", "depth"):  # rcl refuses an empty "-p name:=": pass only what was given
        if getattr(args, name, None) not in (None, ""):
            ros_args += ["-p", f"{name}:={getattr(args, name)}"]
    if args.namespace:
        ros_args += ["-r", f"__ns:={args.namespace}"]
    return record(["gvpwm-record", *ros_args])
