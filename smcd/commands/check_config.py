"""`smcd check-config FILE`: validate a config and check its bus load at the control rate."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-config", help="validate a config file and its bus load",
                       description="Validate FILE (merged onto the defaults) and compute the "
                       "bus load of the configured rate, joints, profile and bit rate, stuff "
                       "bits included. Exit 0 if valid, 2 if not.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--preset", default=None, help="apply a shipped preset first")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..config import load_config
    from ..config.checks import bus_load_line

    cfg = load_config(args.file, preset=args.preset)  # every check `run` and `emulate` make
    _, line = bus_load_line(cfg)
    print(f"{args.file}: valid; {line} (limit {cfg.bus.max_load * 100:g} %)", file=sys.stdout)
    return 0
