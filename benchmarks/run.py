"""Every benchmark in one run: writes benchmarks/results.json and the table in
docs/benchmarks.md. Measured, never asserted; the machine is shared and noisy, so each
number is a median (or a percentile over many cycles) and says how many runs it took.

    python benchmarks/run.py [--loop-seconds 60] [--placement-seconds 12] [--quick]
                             [--parts loop,placement,law,codec,emulator,recorder]

SMCD_BENCH_PIN=helpers puts the demo and every helper (emulator, recorders, the daemon's writer)
on the emulator's core with taskset; the default pins only the emulator's threads there.

Each benchmark runs its baseline in the same run: the daemon's loop beside a naive
sleep(period) loop and cyclictest at the same rate and priority; the hot law beside the
numpy law; the codec beside a bare struct; the recorder beside the same loop without it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

PRIORITY = 50  # SCHED_FIFO priority of the daemon, the naive loop and cyclictest


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def ensure_cyclictest() -> str | None:
    """cyclictest from Debian's rt-tests; installed if missing and we are root."""
    path = shutil.which("cyclictest")
    if path or os.geteuid() != 0 or not shutil.which("apt-get"):
        return path
    log("installing rt-tests for cyclictest")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "install", "-y", "-q", "rt-tests"], env=env,
                   capture_output=True, timeout=300)
    if not shutil.which("cyclictest"):
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True, timeout=300)
        subprocess.run(["apt-get", "install", "-y", "-q", "rt-tests"], env=env,
                       capture_output=True, timeout=300)
    return shutil.which("cyclictest")


CT_HIST_US = 10_000  # cyclictest's histogram: 1 us bins up to 10 ms, then overflows


def cyclictest_cmd(seconds: float, priority: int = PRIORITY) -> list[str] | None:
    exe = ensure_cyclictest()
    if exe is None:
        return None
    cmd = [exe, "-m", "-q", "-t", "1", "-i", "1000", "-l", str(int(seconds * 1000)),
           "-h", str(CT_HIST_US)]
    return cmd + (["-p", str(priority)] if priority else [])


def parse_cyclictest(stdout: str, priority: int, seconds: float) -> dict:
    """Percentiles from cyclictest's histogram, its max, and how many wake-ups came later
    than one period (1 ms): the host's own stalls, beside the daemon's."""
    hist: list[tuple[int, int]] = []
    over = 0
    mx = None
    for line in stdout.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)$", line.strip())
        if m:
            hist.append((int(m.group(1)), int(m.group(2))))
        m = re.match(r"# Histogram Overflows:\s+(\d+)", line)
        if m:
            over = int(m.group(1))
        m = re.match(r"# Max Latencies:\s+(\d+)", line)
        if m:
            mx = int(m.group(1))
    total = sum(c for _, c in hist) + over

    def pct(q: float) -> float:
        need, acc = q * total, 0
        for us, c in hist:
            acc += c
            if acc >= need:
                return float(us)
        return float(mx or 0)

    late = sum(c for us, c in hist if us >= 1000) + over
    return {"cycles": total, "p50_us": pct(0.5), "p99_us": pct(0.99), "p999_us": pct(0.999),
            "max_us": None if mx is None else float(mx), "later_than_1ms": late,
            "priority": priority, "seconds": seconds}


def cyclictest(seconds: float, priority: int = PRIORITY) -> dict:
    """cyclictest at 1 kHz: the OS's own wake-up latency (C, SCHED_FIFO, mlockall)."""
    cmd = cyclictest_cmd(seconds, priority)
    if cmd is None:
        return {"skipped": "cyclictest not available (rt-tests not installed, not root)"}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds * 2 + 60)
    if p.returncode != 0:
        return {"skipped": f"cyclictest failed: {p.stderr.strip()[:200]}"}
    return parse_cyclictest(p.stdout, priority, seconds)


def naive_loop(seconds: float, priority: int = PRIORITY, period: float = 1e-3) -> dict:
    """The loop people write first: work, then sleep(period). Counts the periods it loses."""
    code = f"""
import os, time, json
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({priority})) if {priority} else None
    prio = {priority}
except OSError:
    prio = 0
n = {int(seconds / period)}
t0 = time.monotonic()
for _ in range(n):
    time.sleep({period})
el = time.monotonic() - t0
print(json.dumps({{"cycles": n, "elapsed_s": el, "missed": max(0, round(el / {period}) - n),
                  "priority": prio}}))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=seconds * 3 + 30)
    out = json.loads(p.stdout)
    out["missed_fraction"] = out["missed"] / (out["cycles"] + out["missed"])
    return out


def busload() -> dict:
    """Load of one control cycle at 1 kHz; the FD rows carry the same payloads in FD frames
    with a 5 Mbit/s data phase (what an FD variant of the profile would cost)."""
    from smcd.protocol import FrameShape, make_controller, profile_load, traffic_load

    out = {}
    for profile in ("smcd", "odrive"):
        for joints in (2, 6):
            ctrl = make_controller(profile, list(range(1, joints + 1)))
            for name, br in (("classic_500k", 500_000), ("classic_1M", 1_000_000)):
                out[f"{profile}_{joints}j_1kHz_{name}"] = round(
                    profile_load(ctrl, 1000.0, br).load, 4)
            fd = [FrameShape(s.payload_len, s.extended, True) for s in ctrl.cycle_frames()]
            bg = [(FrameShape(s.payload_len, s.extended, True), hz)
                  for s, hz in ctrl.background_frames()]
            out[f"{profile}_{joints}j_1kHz_fd_1M_5M"] = round(
                traffic_load(fd, 1000.0, 1_000_000, bg, 5_000_000).load, 4)
    return out


def machine() -> dict:
    try:
        model = next(line.split(":", 1)[1].strip() for line in
                     Path("/proc/cpuinfo").read_text().splitlines() if "model name" in line)
    except (OSError, StopIteration):
        model = platform.processor()
    return {"cpu": model, "cores": os.cpu_count(), "kernel": platform.release(),
            "python": platform.python_version(),
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "loadavg_start": round(os.getloadavg()[0], 2)}


LOOP_CPU, HELPER_CPU = 1, 0  # the daemon's loop alone on one core, the rest on the other
# True: the demo and every helper (emulator, recorders, the daemon's writer) on HELPER_CPU via
# taskset; False: only the emulator's threads (the independent recorder keeps every core; the
# daemon's writer process and live view's server keep off the loop's CPU by cpu_affinity)
PIN_HELPERS = os.environ.get("SMCD_BENCH_PIN", "emulator") == "helpers"
BENCH_DAEMON = {"sched_priority": PRIORITY, "mlockall": True, "cpu_dma_latency": True,
                "spin_us": 100.0}


def _placement(pin: bool) -> dict:
    """The daemon's affinity (its loop alone on LOOP_CPU) when pinning is possible."""
    if not pin or (os.cpu_count() or 1) < 2:
        return {}
    return {"cpu_affinity": [LOOP_CPU]}


class EmulatorPinner:
    """Pins every thread of the demo's emulator process to HELPER_CPU while the demo runs
    (the emulator has no cpu_affinity key); the independent recorder keeps every core, and the
    daemon's writer process and live server run beside the emulator, off the loop's CPU
    (`daemon.cpu_affinity`)."""

    def __init__(self, demo_pid: int) -> None:
        import threading

        self.demo_pid = demo_pid
        self.pinned: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _descendants(self) -> list[int]:
        kids: dict[int, list[int]] = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    stat = Path(f"/proc/{d}/stat").read_text()
                except OSError:
                    continue
                kids.setdefault(int(stat[stat.rindex(")") + 2:].split()[1]), []).append(int(d))
        out, todo = [], [self.demo_pid]
        while todo:
            for k in kids.get(todo.pop(), []):
                out.append(k)
                todo.append(k)
        return out

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            for pid in self._descendants():
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                    if b"emulate" not in cmd:
                        continue
                    for tid in os.listdir(f"/proc/{pid}/task"):
                        if int(tid) not in self.pinned:
                            os.sched_setaffinity(int(tid), {HELPER_CPU})
                            self.pinned.add(int(tid))
                except (OSError, ValueError):
                    continue

    def __enter__(self) -> EmulatorPinner:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)


def loop_hil(seconds: float, *, daemon: dict | None = None, pin: bool = True,
             with_cyclictest: bool = True) -> dict:
    """The daemon at 1 kHz against the emulator in realtime mode, with recording on: three
    processes over socketcand on loopback (`smcd demo --mode realtime`), cyclictest beside it
    in the same run. Returns the demo's JSON plus `daemon_stats` (its `status()`),
    `cyclictest` and `placement`."""
    import tempfile

    import yaml

    affinity = _placement(pin)
    dcfg = {**BENCH_DAEMON, **affinity, **(daemon or {})}
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "bench.yaml"
        cfg.write_text(yaml.safe_dump({"daemon": dcfg,
                                       "emulator": {"sched_priority": PRIORITY - 5},
                                       "recording": {"writer": "process"}}))
        cmd = [sys.executable, "-m", "smcd.cli", "demo", "--mode", "realtime",
               "--duration", str(seconds), "--json", "--out", tmp, "--config", str(cfg)]
        ct_cmd = cyclictest_cmd(seconds + 15, PRIORITY) if with_cyclictest else None
        ct = subprocess.Popen(ct_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) if ct_cmd else None
        pinned = 0
        if affinity and PIN_HELPERS and shutil.which("taskset"):
            cmd = ["taskset", "-c", str(HELPER_CPU), *cmd]  # the demo and every helper
        try:
            demo = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, cwd=ROOT)
            if affinity and not PIN_HELPERS:
                with EmulatorPinner(demo.pid) as pinner:
                    stdout, stderr = demo.communicate(timeout=seconds * 4 + 120)
                pinned = len(pinner.pinned)
            else:
                stdout, stderr = demo.communicate(timeout=seconds * 4 + 120)
        finally:
            ct_out = None
            if ct is not None:
                ct.send_signal(2)  # SIGINT: cyclictest prints its histogram so far
                ct_out, _ = ct.communicate(timeout=30)
        stats_path = Path(tmp) / "logs" / "daemon.stdout"
        try:
            daemon_stats = json.loads(stats_path.read_text())
        except (OSError, ValueError):
            daemon_stats = {}
        if demo.returncode != 0:
            out: dict = {"error": f"smcd demo exited {demo.returncode}: "
                                  f"{stderr.strip()[-400:]}"}
        else:
            out = json.loads(stdout)
    out["daemon_stats"] = daemon_stats
    out["daemon_config"] = dcfg
    out["placement"] = ({"loop_cpu": LOOP_CPU, "emulator_cpu": HELPER_CPU,
                         "helpers": "all on the emulator's CPU" if PIN_HELPERS else
                         f"only the emulator's {pinned} threads"}
                        if affinity else "not pinned")
    if with_cyclictest:
        out["cyclictest"] = ({"skipped": "cyclictest not available"} if ct_out is None
                             else parse_cyclictest(ct_out, PRIORITY, seconds))
    return out


def _stat(stats: dict, key: str):
    """A counter of the daemon's `status()["stats"]`, None when this daemon has none."""
    return stats.get(key)


def lockstep_rmse(secs: float) -> list[float]:
    """The same scenario in lockstep (`smcd sim`, which a lockstep demo equals): the RMSE
    after 2 s the realtime run's tracking is judged against."""
    out = subprocess.run([sys.executable, "-m", "smcd.cli", "sim", "--duration", str(secs),
                          "--json"], capture_output=True, text=True, cwd=ROOT, check=True)
    return [j["rmse_pos_after_2s"] for j in json.loads(out.stdout)["joints"]]


def loop_result(demo: dict, secs: float, nv: dict | None) -> dict:
    """`loop_1khz`: the keys it always had, then the causes side by side."""
    loop = demo.get("loop") or {}
    d = loop.get("daemon") or {}
    st = (demo.get("daemon_stats") or {}).get("stats") or {}
    lat = st.get("lateness") or d.get("lateness", {})
    comp = st.get("compute") or d.get("compute", {})
    overruns = st.get("overruns", d.get("overruns"))
    bad = st.get("bad_cycles", d.get("bad_cycles"))
    ct = demo.get("cyclictest") or {}
    emu = (demo.get("emulator") or {}).get("wake_lateness") or {}
    fault = d.get("fault") or next(iter((demo.get("daemon_stats") or {}).get("faults") or []),
                                   None)
    timeout_ms = (demo.get("daemon_config") or {}).get("feedback_timeout_ms", 20.0)
    return {
        "seconds": secs,
        "cycles": st.get("cycles", d.get("cycles")),
        # a missed cycle: its deadline passed (overrun), or its feedback was not in by the
        # feedback deadline so the law could not run on fresh data (bad cycle)
        "missed": None if overruns is None else overruns + (bad or 0),
        "overruns": overruns,
        "bad_cycles": bad,
        "lateness_p50_us": lat.get("p50_us"),
        "lateness_p99_us": lat.get("p99_us"),
        "lateness_p999_us": lat.get("p999_us"),
        "lateness_max_us": lat.get("max_us"),
        "compute_p50_us": comp.get("p50_us"),
        "compute_p99_us": comp.get("p99_us"),
        "compute_max_us": comp.get("max_us"),
        "cyclictest_p99_us": ct.get("p99_us"),
        "cyclictest": ct,
        "naive_missed": None if nv is None else nv["missed"],
        "naive": nv,
        "fault": fault,
        "tracking_rmse_after_2s": [j.get("rmse_pos_after_2s") for j in demo.get("joints", [])],
        "error": demo.get("error"),
        # -- per cause (issue 16) --------------------------------------------------------
        "overruns_work": _stat(st, "overruns_work"),  # its own work ran past the deadline
        "overruns_wake": _stat(st, "overruns_wake"),  # it woke too late to make it
        "late_feedback": _stat(st, "late_feedback"),  # answers used one cycle old
        "gc_collections": _stat(st, "gc_collections"),
        "emulator_wake_p50_us": emu.get("p50_us"),
        "emulator_wake_p99_us": emu.get("p99_us"),
        "emulator_wake_max_us": emu.get("max_us"),
        "emulator_wake_count": emu.get("count"),
        "cyclictest_max_us": ct.get("max_us"),
        "cyclictest_later_than_1ms": ct.get("later_than_1ms"),
        "feedback_timeout_ms": timeout_ms,
        "recorder": (demo.get("daemon_stats") or {}).get("recorder"),
        "placement": demo.get("placement"),
        "daemon_config": demo.get("daemon_config"),
    }


PLACEMENT_VARIANTS = (  # (name, daemon overrides, pinned): one change from the first each
    ("as benchmarked (FIFO 50, mlockall, dma 0, spin 100 us, pinned)", {}, True),
    ("spin_us 0 (sleep only)", {"spin_us": 0.0}, True),
    ("no SCHED_FIFO", {"sched_priority": 0}, True),
    ("no mlockall", {"mlockall": False}, True),
    ("no /dev/cpu_dma_latency", {"cpu_dma_latency": False}, True),
    ("not pinned", {}, False),
)


def placement(seconds: float) -> list[dict]:
    """Short realtime runs, one setting changed at a time: what each buys on this machine."""
    rows = []
    for name, over, pin in PLACEMENT_VARIANTS:
        log(f"  placement: {name}, {seconds:g} s")
        demo = loop_hil(seconds, daemon=over, pin=pin, with_cyclictest=False)
        r = loop_result(demo, seconds, None)
        rows.append({"variant": name, "daemon": over, "pinned": pin, "cycles": r["cycles"],
                     "overruns": r["overruns"], "overruns_work": r["overruns_work"],
                     "bad_cycles": r["bad_cycles"], "lateness_p50_us": r["lateness_p50_us"],
                     "lateness_p99_us": r["lateness_p99_us"],
                     "lateness_max_us": r["lateness_max_us"],
                     "compute_p99_us": r["compute_p99_us"],
                     "fault": (r["fault"] or {}).get("cause") if r["fault"] else None,
                     "error": r["error"], "loadavg": round(os.getloadavg()[0], 2)})
    return rows


PARTS = ("loop", "placement", "law", "compute", "codec", "emulator", "mujoco", "recorder",
         "live")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loop-seconds", type=float, default=60.0)
    ap.add_argument("--placement-seconds", type=float, default=12.0,
                    help="seconds of each short run of the placement table")
    ap.add_argument("--quick", action="store_true", help="short runs, for a smoke test")
    ap.add_argument("--parts", default=",".join(PARTS),
                    help=f"comma-separated subset of {','.join(PARTS)}; the others are kept "
                    "from the existing results.json")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    if parts - set(PARTS):
        ap.error(f"unknown parts {sorted(parts - set(PARTS))}; choose from {PARTS}")
    secs = 5.0 if args.quick else args.loop_seconds
    t_start = time.monotonic()
    out = ROOT / "benchmarks" / ("results-quick.json" if args.quick else "results.json")
    res: dict = {}
    if out.exists() and parts != set(PARTS):
        res = json.loads(out.read_text())
    res["machine"] = machine()

    if "loop" in parts:
        log(f"daemon loop at 1 kHz for {secs:g} s against the emulator (realtime, recording), "
            "cyclictest beside it")
        demo = loop_hil(secs)
        log(f"naive sleep(period) loop for {secs:g} s")
        nv = naive_loop(secs)
        res["loop_1khz"] = loop_result(demo, secs, nv)
        res["loop_1khz"]["tracking_rmse_lockstep_after_2s"] = lockstep_rmse(secs)
    if "placement" in parts:
        psecs = 4.0 if args.quick else args.placement_seconds
        log(f"placement and real-time settings: {len(PLACEMENT_VARIANTS)} runs of {psecs:g} s")
        res["placement"] = {"seconds": psecs, "rows": placement(psecs)}
    if "law" in parts:
        res.update(law_and_sim(args.quick))
    if "compute" in parts:
        log("compute per cycle (law + observer + estimator): 2-DOF paper arm, 6-DOF UR5e")
        import bench_compute

        res["compute"] = bench_compute.run(runs=3 if args.quick else 7)
    if "codec" in parts:
        log("codec")
        import bench_codec

        res["codec"] = bench_codec.run(runs=3 if args.quick else 7)
    if "emulator" in parts:
        try:
            import bench_emulator

            log("emulator lockstep CPU per period")
            res["emulator"] = bench_emulator.run(runs=3 if args.quick else 7)
        except ImportError:
            res["emulator"] = {"skipped": "benchmarks/bench_emulator.py missing"}
    if "mujoco" in parts:
        try:
            import bench_mujoco

            log("emulator CPU per period: closed form vs MuJoCo (2-DOF, 6-DOF)")
            res["mujoco"] = bench_mujoco.run(runs=3 if args.quick else 7)
        except ImportError as err:  # the `mujoco` extra is not installed
            res["mujoco"] = {"skipped": str(err)}
    if "recorder" in parts:
        log("recorder at 6,000 messages/s: thread vs writer process (ring, pipe)")
        import bench_recorder

        res["recorder"] = bench_recorder.main([
            "--duration", "3" if args.quick else "10", "--runs", "1" if args.quick else "5",
            "--priority", str(PRIORITY)])
    if "live" in parts:
        try:
            import bench_live

            log("live view: 1 kHz realtime with and without a stuck client and 50 more")
            res["live"] = bench_live.run(seconds=3.0 if args.quick else 10.0,
                                         runs=1 if args.quick else 7)
        except ImportError as err:  # the `live`/`metrics` extras are not installed
            res["live"] = {"skipped": str(err)}
    res["busload"] = busload()
    res["elapsed_s"] = round(time.monotonic() - t_start, 1)
    out.write_text(json.dumps(res, indent=2, default=str) + "\n")
    log(f"wrote {out.relative_to(ROOT)} in {res['elapsed_s']} s")
    if not args.quick:
        write_doc(res)
    return 0


def law_and_sim(quick: bool) -> dict:
    log("law: hot path vs numpy, simulator, batch")
    import bench_sim

    s = bench_sim.run(runs=3 if quick else 5)
    return {"law": {"hot_us": s["law_hot_us"], "numpy_us": s["law_numpy_us"],
                    "speedup": s["law_speedup"], "runs": s["runs"],
                    "batch_arm_steps_per_s": s["batch_arm_steps_per_s"]},
            "sim": {"paper_10s_cpu_s": s["sim_10s_cpu_s"], "plant_only_cpu_s":
                    s["plant_only_10s_cpu_s"], "runs": s["runs"]}}


def _fmt(x, nd=1) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return str(x)


def write_doc(res: dict) -> None:
    from bench_doc import render

    doc = ROOT / "docs" / "benchmarks.md"
    doc.write_text(render(res))
    log(f"wrote {doc.relative_to(ROOT)}")


if __name__ == "__main__":
    sys.exit(main())
