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
    from ..config.checks import bus_load_lines

    cfg = load_config(args.file, preset=args.preset)  # every check `run` and `emulate` make
    lines = [f"{line} (limit {part.section.max_load * 100:g} %)"
             for part, _, line in bus_load_lines(cfg)]
    if len(lines) == 1:
        print(f"{args.file}: valid; {lines[0]}", file=sys.stdout)
    else:
        print(f"{args.file}: valid; {len(lines)} buses", file=sys.stdout)
        for line in lines:
            print(f"  {line}", file=sys.stdout)
    return 0
