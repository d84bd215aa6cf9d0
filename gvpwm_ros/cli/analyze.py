"""`gvpwm analyze BAG`: per-episode success, errors, latency, solve times, plots and the episode video."""

from __future__ import annotations

import argparse

HELP = "analyse a recorded bag: success, errors, latency p50/p95, solve times, plots (PNG), episode video (MP4)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 bag folder (gvpwm record / gvpwm launch --record)")
    parser.add_argument("--out", default=None, help="output folder (default: <bag>-analysis beside the bag)")
    parser.add_argument("--no-video", action="store_true", help="skip the MP4 episode videos")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.ros.analyze import analyze, describe

    result = analyze(args.bag, args.out, video=not args.no_video, plots=not args.no_plots)
    if not result["episodes"]:
        raise ValueError(f"{args.bag} holds no episode (no message on task); {result['recording_summary']}")
    for summary in result["episodes"]:
        print(describe(summary))
        for key in ("plot", "video"):
            if key in summary:
                print(f"  {key}: {summary[key]}")
    print(f"success rate {result['success_rate']:.2f} over {len(result['episodes'])} episode(s)")
    print(result["recording_summary"])
    return 0
