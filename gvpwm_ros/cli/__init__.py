"""The ``gvpwm`` command: one subcommand per verb module.

A verb is a module ``gvpwm_ros.cli.<verb>`` listed in ``VERBS`` that exposes

- ``HELP: str``, one line shown by ``gvpwm --help``;
- ``add_arguments(parser: argparse.ArgumentParser) -> None``;
- ``main(args: argparse.Namespace) -> int``, the exit code.

Verb modules must be cheap to import (``gvpwm --help`` imports them all): heavy
imports such as torch or rclpy go inside their ``main``. A ``ValueError`` or
``FileNotFoundError`` raised by a verb is reported as ``gvpwm <verb>: error: <message>``
with exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

VERBS = ("data", "train", "distill-encoder", "wm-eval", "wm-average", "train-idm", "video", "eval", "launch", "record",
         "play", "analyze")


def _load(verb: str) -> ModuleType:
    return importlib.import_module(f"{__name__}.{verb.replace('-', '_')}")  # train-idm -> train_idm


def build_parser(verbs: tuple[str, ...] = VERBS) -> argparse.ArgumentParser:
    """The parser with a subcommand for each of ``verbs``."""
    parser = argparse.ArgumentParser(
        prog="gvpwm",
        description="GVP-WM over ROS 2: data, planning and evaluation tools.",
    )
    subparsers = parser.add_subparsers(dest="verb", metavar="<verb>", required=True)
    for verb in verbs:
        module = _load(verb)
        sub = subparsers.add_parser(verb, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(verb_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # Import only the chosen verb when the first word names one; otherwise
    # (--help, a typo) all of them, so that the usage lists every verb.
    verbs = (argv[0],) if argv and argv[0] in VERBS else VERBS
    args = build_parser(verbs).parse_args(argv)
    try:
        return args.verb_main(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"gvpwm {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gvpwm {args.verb}: interrupted", file=sys.stderr)
        return 130
