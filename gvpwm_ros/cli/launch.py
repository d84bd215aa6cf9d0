"""`gvpwm launch CONFIG.yaml`: start a node graph, each node its own process (see gvpwm_ros.ros.launch)."""

from __future__ import annotations

import argparse

HELP = "start sim_node, video_node, planner_node (and a recorder) from a YAML configuration"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="launch configuration (shipped ones: gvpwm_ros/configs/*.yaml)")
    parser.add_argument("--record", default=None, help="also record every topic into this bag folder")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the config's, else a free one)")
    parser.add_argument("--check", action="store_true", help="only validate the configuration and print the commands")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.ros.launch import Launch, load_config, resolve_config

    config = load_config(resolve_config(args.config))
    if args.record is not None:
        config.record = args.record
    if args.domain_id is not None:
        config.domain_id = args.domain_id
    launch = Launch(config)
    if args.check:
        for name, argv in launch.commands():
            print(f"{name}: {' '.join(argv)}")
        return 0
    return launch.run()
