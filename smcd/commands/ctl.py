"""`smcd ctl status|reset|arm|disarm|move`: talk to a running daemon over its control socket."""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ctl", help="control a running daemon (status, reset, arm, disarm, move)",
                       description="Send one command to a running `smcd run` over its control "
                       "socket (JSON lines; docs/daemon.md).")
    p.add_argument("--socket", metavar="PATH",
                   help="control socket (default: as `smcd run` resolves it)")
    p.add_argument("--instance", metavar="NAME",
                   help="the smcd@NAME.service instance (/run/smcd/NAME/control.sock)")
    p.add_argument("--json", action="store_true", help="print the daemon's answer as JSON")
    cmds = p.add_subparsers(dest="ctl_command", metavar="COMMAND", required=True)
    cmds.add_parser("status", help="state, rate statistics, per-joint error and torque, faults")
    cmds.add_parser("reset", help="clear a latched FAULT and re-arm")
    cmds.add_parser("arm", help="enable the drives and run")
    cmds.add_parser("disarm", help="zero torque, disable the drives, wait")
    m = cmds.add_parser("move", help="a smooth point-to-point move within the move limits")
    m.add_argument("--to", required=True, metavar="Q1,Q2", help="goal joint positions [rad]")
    m.add_argument("--time", type=float, metavar="T",
                   help="move duration [s] (default: the shortest within the limits)")
    p.set_defaults(func=run)


def _socket(args: argparse.Namespace) -> str:
    from ..daemon import default_socket_path

    if args.socket:
        return args.socket
    if args.instance:
        return f"/run/smcd/{args.instance}/control.sock"
    import os

    if os.path.exists("/run/smcd/control.sock") and "RUNTIME_DIRECTORY" not in os.environ:
        return "/run/smcd/control.sock"
    return default_socket_path()


def run(args: argparse.Namespace) -> int:
    from ..daemon import request

    req: dict = {"cmd": args.ctl_command}
    if args.ctl_command == "move":
        try:
            req["to"] = [float(x) for x in args.to.split(",")]
        except ValueError as err:
            raise ConfigError("--to", f"expected Q1,Q2 in rad, got {args.to!r}") from err
        req["time"] = args.time
    path = _socket(args)
    try:
        resp = request(path, req)
    except (OSError, ConnectionError) as err:
        print(f"error: control socket {path}: {err}", file=sys.stderr)
        return 3
    if args.json:
        print(json.dumps(resp, indent=2))
    elif not resp.get("ok"):
        pass
    elif args.ctl_command == "status":
        _print_status(resp)
    else:
        print(" ".join(f"{k}={v}" for k, v in resp.items() if k != "ok"))
    if not resp.get("ok"):
        print(f"error: {resp.get('error')}", file=sys.stderr)
        return 1
    return 0


def _print_status(s: dict) -> None:
    st = s["stats"]
    print(f"state: {s['state']} ({s['timing']}, {s['rate_hz']:.1f} Hz, period {s['period_s']} s)")
    if s.get("fault"):
        f = s["fault"]
        print(f"fault: {f['cause']}: {f['text']} ({f['detail']})")
    print(f"cycles {st['cycles']}  overruns {st['overruns']}  bad {st['bad_cycles']}  "
          f"saturated {st['saturated_cycles']}")
    for name in ("lateness", "compute"):
        h = st[name]
        print(f"{name}: p50 {h['p50_us']:.0f} us  p99 {h['p99_us']:.0f} us  "
              f"p99.9 {h['p999_us']:.0f} us  max {h['max_us']:.0f} us")
    if st["rejections"]:
        print("rejections: " + ", ".join(f"{k} {v}" for k, v in st["rejections"].items()))
    for j in s["joints"]:
        print(f"  {j['name']}: q={j['q']} e={j['e']} tau={j['tau']} drive={j['drive']}")
    for f in s["faults"]:
        print(f"  fault at {f['t']} s (cycle {f['cycle']}, from {f['from']}): {f['cause']} "
              f"{f['detail']}")
