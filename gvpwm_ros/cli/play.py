"""`gvpwm play`: republish a recorded bag with its recorded QoS (latched topics latched) and timing."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "play a rosbag2 bag back: recorded QoS (latched topics latched), recorded timing x --rate or --fast"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 bag folder (gvpwm record / gvpwm launch --record)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed against the recording (default 1.0)")
    parser.add_argument("--fast", action="store_true",
                        help="as fast as the subscribers take the messages (each waits for their acknowledgement)")
    parser.add_argument("--topics", default="", help="comma-separated topics to play (default: all in the bag)")
    parser.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                        help="publish a recorded topic under another name (repeatable), e.g. task:=/robot2/task")
    parser.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                        help="before the first message, wait until every played topic has N subscribers (30 s)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID to play into (default: $ROS_DOMAIN_ID, else a free one, printed)")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.ros.environment import apply_to_current_process
    from gvpwm_ros.ros.play import PlayOptions, main as play, parse_remaps

    options = PlayOptions(rate=args.rate, fast=args.fast, topics=[t.strip() for t in args.topics.split(",") if t.strip()],
                          remap=parse_remaps(args.remap), wait_for_subscribers=args.wait_for_subscribers)
    domain_id = apply_to_current_process(args.domain_id)
    print(f"gvpwm play: ROS_DOMAIN_ID={domain_id}, LOCALHOST discovery", flush=True)
    try:
        return play(args.bag, options)
    except TimeoutError as exc:
        raise ValueError(str(exc)) from None
