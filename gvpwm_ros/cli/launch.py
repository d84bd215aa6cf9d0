"""`gvpwm launch CONFIG.yaml`: start a node graph, each node its own process (see gvpwm_ros.ros.launch)."""

from __future__ import annotations

import argparse

HELP = "start sim_node, video_node, planner_node (and a recorder) from a YAML configuration"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="launch configuration (shipped ones: gvpwm_ros/configs/*.yaml)")
    parser.add_argument("--record", default=None, help="also record every topic into this bag folder")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the config's, else $ROS_DOMAIN_ID, else a free one)")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a parameter of the configuration (value in YAML), e.g. "
                             "--set planner_node.world_model=runs/wm.pt; repeatable")
    parser.add_argument("--check", action="store_true", help="only validate the configuration and print the commands")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.ros.launch import Launch, load_config, resolve_config

    config = load_config(resolve_config(args.config), overrides=args.set)
    if args.record is not None:
        config.record = args.record
    if args.domain_id is not None:
        config.domain_id = args.domain_id
    launch = Launch(config)
    if args.check:
        from pathlib import Path

        print(f"ROS_DOMAIN_ID={launch.domain_id}, LOCALHOST discovery")
        for name, argv in launch.commands():
            params = Path(argv[argv.index("--params-file") + 1]).read_text()
            print(f"{name}: {' '.join(argv)}\n  " + "\n  ".join(params.strip().splitlines()))
        return 0
    return launch.run()
