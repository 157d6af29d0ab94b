"""Render docs/benchmarks.md from a results.json dict (targets judged from the numbers)."""

from __future__ import annotations

DEFAULT_WRITER = "pipe"  # ProcessRecorder's default transport: the one the targets judge


def _f(x, nd: int = 1) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return str(x)


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("met" if ok else "**not met**")


def _place(p) -> str:
    if isinstance(p, dict):
        helpers = p.get("helpers", "only the emulator's threads")
        return (f"the daemon's loop on CPU {p['loop_cpu']} (`daemon.cpu_affinity`), on CPU "
                f"{p['emulator_cpu']} {helpers} (pinned from outside: the emulator has no "
                "cpu_affinity key)")
    return "not pinned"


def _rmse(xs) -> str:
    return "n/a" if not xs else "[" + ", ".join(_f(x, 4) for x in xs) + "]"


def _fault(f) -> str:
    if not f:
        return "none"
    if isinstance(f, dict):
        return f"{f.get('cause')} ({f.get('detail', '')})"
    return str(f)


def _placement_lines(pl: dict | None) -> list[str]:
    if not pl or not pl.get("rows"):
        return []
    out = [
        "",
        "## Real-time settings and CPU placement",
        "",
        f"Short realtime runs of {_f(pl['seconds'], 0)} s each (`smcd demo --mode realtime`, "
        "recording on), one setting changed at a time from the first row; one run each, so "
        "read large differences only (the machine was shared). Pinned: the daemon's loop on "
        "CPU 1 (`daemon.cpu_affinity`), the emulator's threads on CPU 0 (set from outside by "
        "the benchmark), the writers unpinned.",
        "",
        "| variant | cycles | overruns (own work) | bad cycles | wake-up p50 / p99 / max [us] | "
        "compute p99 [us] | fault | load |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in pl["rows"]:
        out.append(
            f"| {r['variant']} | {_f(r['cycles'])} | {_f(r['overruns'])} "
            f"({_f(r.get('overruns_work'))}) | {_f(r['bad_cycles'])} | "
            f"{_f(r['lateness_p50_us'])} / {_f(r['lateness_p99_us'])} / "
            f"{_f(r['lateness_max_us'])} | {_f(r['compute_p99_us'])} | "
            f"{r['fault'] or ('error' if r.get('error') else 'none')} | {_f(r.get('loadavg'))} |")
    return out


def _recorder_rows(rec: dict) -> list[str]:
    writers = rec.get("writers")
    if not writers:  # an older results.json: one writer (the thread)
        return [
            f"| recorder at 6,000 messages/s | {_f(rec['cpu_fraction'] * 100)} % of one core | "
            f"loop alone {_f(rec['cpu_fraction_loop_only'] * 100)} %; lateness p99 "
            f"{_f(rec['lateness_p99_us_baseline'])} -> {_f(rec['lateness_p99_us_recorder'])} "
            f"us | median of {rec['runs']} x {_f(rec['duration_s'], 0)} s |"]
    out = [
        "",
        "### The recorder: writer thread vs writer process",
        "",
        f"`benchmarks/bench_recorder.py`: a 1 kHz sleep-until-deadline loop at SCHED_FIFO "
        f"{rec.get('priority') or 'off'} hands 6 records per cycle (6,000 messages/s) to each "
        "writer; the baseline is the same loop with no-op calls, interleaved with the writers "
        f"in every run. Medians of {rec['runs']} runs x {_f(rec['duration_s'], 0)} s each; "
        f"load average {_f(rec.get('loadavg'))} at the end (a shared machine). CPU counts the "
        "loop's process and the writer process. Hand-over: what one record costs the loop's "
        "thread (six calls timed back to back, divided by six), median of 21 batches.",
        "",
        "| writer | lateness p50 / p99 / p99.9 [us] | p99 vs baseline | CPU (writer) | "
        "hand-over per record | dropped |",
        "|---|---|---|---|---|---|",
        f"| none (baseline) | {_f(rec.get('lateness_p50_us_baseline'))} / "
        f"{_f(rec['lateness_p99_us_baseline'])} / {_f(rec.get('lateness_p999_us_baseline'))} | "
        "1.00 | "
        f"{_f(rec['cpu_fraction_loop_only'] * 100)} % (loop) | "
        f"{_f(rec.get('handover_us_noop'), 2)} us (no-op) | |",
    ]
    names = {"thread": "thread (RecorderThread)", "ring": "process, shared-memory ring",
             "pipe": "process, non-blocking pipe"}
    for kind, w in writers.items():
        out.append(
            f"| {names.get(kind, kind)} | {_f(w['lateness_p50_us'])} / "
            f"{_f(w['lateness_p99_us'])} / {_f(w['lateness_p999_us'])} | "
            f"{_f(w['p99_vs_baseline'], 2)} | {_f(w['cpu_fraction'] * 100)} % | "
            f"{_f(w['handover_us'], 2)} us | {w['dropped']} |")
    return out


def _compute_rows(comp: dict) -> list[str]:
    """Compute per cycle: what `Controller.step` costs (reference, model terms, observer,
    estimator, law, saturation) for the 2-DOF and the 6-DOF arm."""
    rows = []
    for key, name in (("paper_2dof", "2-DOF paper arm (closed form, float namespace)"),
                      ("paper_2dof_numpy_namespace", "2-DOF, the same code over numpy (1,) "
                       "arrays"),
                      ("ur5e_6dof", "6-DOF UR5e (Pinocchio)")):
        c = comp.get(key) or {}
        if "p50_us" in c:
            rows.append(f"| compute per cycle (law + observer + estimator), {name} | p50 "
                        f"{_f(c['p50_us'])} / p99 {_f(c['p99_us'])} us | | median of "
                        f"{comp['runs']} x {comp['cycles']} cycles |")
    if rows:  # the figure before one definition per equation, measured once (not rerun)
        rows.append("| the same 2-DOF step before the N-joint code (`Controller2`, the "
                    "2-joint scalar copy; measured back to back with the new code on "
                    "2026-12-15, not rerun) | p50 6.4-7.0 us | | 5 x 5000 cycles |")
    return rows


def render(res: dict) -> str:
    m = res["machine"]
    lp = res["loop_1khz"]
    law = res["law"]
    rec = res["recorder"]
    codec = res["codec"]
    emu = res.get("emulator", {})
    cyc = lp.get("cycles")
    missed = lp.get("missed")
    ct = lp.get("cyclictest_p99_us")
    own = lp.get("overruns_work")
    own_n = own if own is not None else lp.get("overruns")
    own_frac = (own_n / cyc) if cyc and own_n is not None else None
    own_label = ("the daemon's own overruns (its work ran past the deadline)" if own is not None
                 else "overruns (own work vs late wake-up: n/a from this daemon, so all)")
    wake = lp.get("lateness_p99_us")
    ct_max = lp.get("cyclictest_max_us") or (lp.get("cyclictest") or {}).get("max_us")
    timeout = lp.get("feedback_timeout_ms") or 20.0
    fault = lp.get("fault")
    stall = None if ct_max is None else ct_max / 1e3
    if fault is None and not lp.get("error"):
        done, done_txt = True, f"completed {_f(lp['seconds'], 0)} s, no fault"
    else:
        cause = (fault or {}).get("cause", "error") if isinstance(fault, dict) else str(fault)
        excused = stall is not None and stall > timeout
        done = excused
        done_txt = (f"stopped early on {cause}; cyclictest's longest stall {_f(stall, 1)} ms "
                    f"vs feedback timeout {_f(timeout, 0)} ms")
    kind = DEFAULT_WRITER if DEFAULT_WRITER in (rec.get("writers") or {}) else rec.get("writer")
    rec_main = (rec.get("writers") or {}).get(kind or "", {})
    ratio = rec_main.get("p99_vs_baseline")
    rec_cpu = rec_main.get("cpu_fraction", rec["cpu_fraction"])
    targets = [
        (f"1 kHz for 60 s with recording: {own_label} <= 0.01 % of cycles",
         f"{_f(own_frac * 100 if own_frac is not None else None, 3)} % ({own_n} of {cyc})",
         None if own_frac is None else own_frac <= 1e-4),
        ("wake-up lateness p99 <= 1.5x cyclictest's p99 (same run)",
         f"{_f(wake)} us vs 1.5 x {_f(ct)} = {_f(None if ct is None else 1.5 * ct)} us",
         None if wake is None or ct is None else wake <= 1.5 * ct),
        ("compute latency p99 <= 100 us", f"{_f(lp.get('compute_p99_us'))} us",
         None if lp.get("compute_p99_us") is None else lp["compute_p99_us"] <= 100),
        ("the run completes its 60 s unless cyclictest saw a stall longer than the feedback "
         "timeout", done_txt, done),
        ("recorder benchmark: loop lateness p99 with recording within 10 % of without",
         f"{_f(rec_main.get('lateness_p99_us'))} vs {_f(rec.get('lateness_p99_us_baseline'))} "
         f"us ({_f(None if ratio is None else (ratio - 1) * 100, 0)} %, writer "
         f"process, {kind})" if ratio is not None else "n/a",
         None if ratio is None else ratio <= 1.10),
        ("hot-path law step <= 3 us", f"{_f(law['hot_us'], 2)} us", law["hot_us"] <= 3),
        (">= 10x the numpy law", f"{_f(law['speedup'])}x", law["speedup"] >= 10),
        ("recording <= 10 % of one core", f"{_f(rec_cpu * 100)} % (the writer process and "
         "the loop's hand-over)", rec_cpu <= 0.10),
        ("codec encode/decode < 5 us", f"{_f(codec['smcd_encode_torque_us'], 2)} / "
         f"{_f(codec['smcd_decode_feedback_us'], 2)} us",
         max(codec["smcd_encode_torque_us"], codec["smcd_decode_feedback_us"]) < 5),
        ("simulator: 10 s paper run < 2 s CPU", f"{_f(res['sim']['paper_10s_cpu_s'], 2)} s",
         res["sim"]["paper_10s_cpu_s"] < 2),
    ]
    rt, ls = lp.get("tracking_rmse_after_2s"), lp.get("tracking_rmse_lockstep_after_2s")
    if rt and ls and None not in rt:
        worst = max(r / s for r, s in zip(rt, ls))
        targets.append(("realtime tracking: RMSE after 2 s <= 2x lockstep's (`smcd sim`), "
                        "every joint", f"{_rmse(rt)} vs {_rmse(ls)} rad (worst {_f(worst, 2)}x)",
                        worst <= 2.0))
    comp = res.get("compute") or {}
    for key, name, lim in (("paper_2dof", "2-DOF paper arm", 25.0),
                           ("ur5e_6dof", "6-DOF UR5e (URDF, Pinocchio)", 80.0)):
        c = comp.get(key) or {}
        if "p50_us" in c:
            targets.append((f"compute per cycle (law + observer), {name}: p50 <= {lim:g} us",
                            f"{_f(c['p50_us'])} us (p99 {_f(c['p99_us'])} us)",
                            c["p50_us"] <= lim))
    live = res.get("live") or {}
    if live.get("ratio") is not None:
        targets.append(("live view: a stuck client and 50 more cost <= 10 % of the loop's "
                        f"lateness p99 ({live.get('pacing', 'spin')} pacing, spin_us "
                        f"{_f(live.get('spin_us', 100.0), 0)})",
                        f"{_f(live['lateness_p99_us_clients'])} vs "
                        f"{_f(live['lateness_p99_us_no_clients'])} us "
                        f"({_f((live['ratio'] - 1) * 100, 0)} %)", live["ratio"] <= 1.10))
    if "lockstep_period_us" in emu:
        targets.append(("emulator lockstep CPU per 1 ms period < 150 us",
                        f"{_f(emu['lockstep_period_us'])} us", emu["lockstep_period_us"] < 150))
    lines = [
        "# Benchmarks",
        "",
        "One command runs them all, writes `benchmarks/results.json` and rewrites this page:",
        "",
        "```sh",
        "make bench",
        "```",
        "",
        "(`python benchmarks/run.py`; about 13 minutes; `--parts loop,placement,...` reruns "
        "a subset and keeps the rest of results.json, `--quick` is a smoke test; installs "
        "`rt-tests` for cyclictest when run as root and it is missing, and skips cyclictest "
        "with a note when it cannot run.) "
        "Nothing here is asserted by the test suite. Every benchmark runs its baseline in the "
        "same run; the machine is shared and noisy, so read ratios and percentiles, not "
        "absolute single numbers.",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, kernel {m['kernel']}, Python {m['python']}; "
        f"{m['date']}; load average at start {m['loadavg_start']}; the run took "
        f"{res.get('elapsed_s')} s.",
        "",
        "## Targets",
        "",
        "| target | measured | verdict |",
        "|---|---|---|",
        *[f"| {t} | {v} | {_verdict(ok)} |" for t, v, ok in targets],
        "",
        "## Loop timing at 1 kHz",
        "",
        f"`smcd demo --mode realtime` for {_f(lp['seconds'], 0)} s: the daemon, the emulator "
        "(realtime) and the recorder as three processes over socketcand on loopback, recording "
        "on (the daemon's writer in its own process, `recording.writer: process`), the daemon "
        "at SCHED_FIFO priority 50 (the emulator at 45), mlockall, /dev/cpu_dma_latency held "
        f"at 0, spin 100 us; placement: {_place(lp.get('placement'))}. cyclictest runs beside "
        "it, in the same run, at the same priority, unpinned; the naive `sleep(period)` loop "
        "runs after it. A missed cycle is an overrun (the deadline passed) or a cycle whose "
        "feedback was not in by the feedback deadline (0.6 of the period), so the law could "
        "not run on fresh data. Tracking RMSE after 2 s in this run: "
        f"{_rmse(lp.get('tracking_rmse_after_2s'))} rad; fault: {_fault(fault)}.",
        "",
        "| loop | cycles | missed | wake-up p50 / p99 / p99.9 / max [us] | compute p50 / p99 / "
        "max [us] |",
        "|---|---|---|---|---|",
        f"| smcd daemon | {cyc} | {missed} ({lp.get('overruns')} overruns, "
        f"{lp.get('bad_cycles')} bad cycles) | {_f(lp.get('lateness_p50_us'))} / "
        f"{_f(lp.get('lateness_p99_us'))} / {_f(lp.get('lateness_p999_us'))} / "
        f"{_f(lp.get('lateness_max_us'))} | {_f(lp.get('compute_p50_us'))} / "
        f"{_f(lp.get('compute_p99_us'))} / {_f(lp.get('compute_max_us'))} |",
        f"| naive sleep(period) | {lp['naive']['cycles']} | {lp['naive_missed']} lost periods | "
        "| |",
        f"| cyclictest (C) | {lp['cyclictest'].get('cycles', 'n/a')} | "
        f"{lp['cyclictest'].get('later_than_1ms', 'n/a')} later than 1 ms | "
        f"{_f(lp['cyclictest'].get('p50_us'))} / {_f(ct)} / "
        f"{_f(lp['cyclictest'].get('p999_us'))} / {_f(lp['cyclictest'].get('max_us'))} | |",
        "",
        "Compute latency is last feedback frame in -> last torque frame out, measured by the "
        "daemon each cycle (decode, law with observer, saturation, encode, send over "
        "socketcand).",
        "",
        "### Per cause",
        "",
        "Who made a cycle late: the daemon (its own work, or waking late), the feedback path "
        "(the emulator and the transport), or the host (what cyclictest, a C thread doing "
        "nothing, suffered at the same time). \"n/a\": this daemon does not count it.",
        "",
        "| cause | measured in the same run |",
        "|---|---|",
        f"| the daemon's overruns: own work / late wake-up / all | "
        f"{_f(lp.get('overruns_work'))} / {_f(lp.get('overruns_wake'))} / "
        f"{_f(lp.get('overruns'))} of {cyc} cycles |",
        f"| the daemon's wake-up lateness p50 / p99 / p99.9 / max | "
        f"{_f(lp.get('lateness_p50_us'))} / {_f(lp.get('lateness_p99_us'))} / "
        f"{_f(lp.get('lateness_p999_us'))} / {_f(lp.get('lateness_max_us'))} us |",
        f"| garbage collections during the run | {_f(lp.get('gc_collections'))} |",
        f"| feedback missing at the feedback deadline (bad cycles) | {_f(lp.get('bad_cycles'))} |",
        f"| feedback late (answers used one cycle old) | {_f(lp.get('late_feedback'))} |",
        f"| the emulator's own deadlines served late: count, p50 / p99 / max | "
        f"{_f(lp.get('emulator_wake_count'))}, {_f(lp.get('emulator_wake_p50_us'))} / "
        f"{_f(lp.get('emulator_wake_p99_us'))} / {_f(lp.get('emulator_wake_max_us'))} us |",
        f"| cyclictest p99 / max; wake-ups later than 1 ms | {_f(ct)} / {_f(ct_max)} us; "
        f"{_f(lp.get('cyclictest_later_than_1ms'))} |",
        f"| host stall vs the daemon's faults | longest stall cyclictest saw {_f(stall, 1)} ms, "
        f"feedback timeout {_f(timeout, 0)} ms; the daemon's fault: {_fault(fault)} |",
        "",
        "The verdict on completion follows docs/daemon.md, \"Host stalls\": a stall longer "
        "than `daemon.feedback_timeout_ms` latches FEEDBACK_TIMEOUT on purpose, so a run cut "
        "short while cyclictest saw such a stall is the host's, not the daemon's.",
    ]
    lines += _placement_lines(res.get("placement"))
    if lp.get("error"):
        lines += ["", f"The loop run failed: {lp['error']}"]
    lines += [
        "",
        "## Law, simulator, codec, emulator, recorder",
        "",
        "| what | measured | baseline (same run) | runs |",
        "|---|---|---|---|",
        f"| law step with observer (hot 2-DOF path) | {_f(law['hot_us'], 2)} us | numpy law "
        f"{_f(law['numpy_us'], 1)} us ({_f(law['speedup'])}x) | median of {law['runs']} |",
        f"| batch simulator (tuning) | {_f(law['batch_arm_steps_per_s'] / 1e3, 0)} k "
        "arm-steps/s | | 1 |",
        f"| 10 s paper simulation (1 ms, 0.1 ms RK4) | {_f(res['sim']['paper_10s_cpu_s'], 2)} s "
        f"CPU | plant alone {_f(res['sim']['plant_only_cpu_s'], 2)} s | median of "
        f"{res['sim']['runs']} |",
        f"| native encode torque / decode feedback | {_f(codec['smcd_encode_torque_us'], 2)} / "
        f"{_f(codec['smcd_decode_feedback_us'], 2)} us | struct "
        f"{_f(codec['baseline_struct_pack_us'], 2)} / {_f(codec['baseline_struct_unpack_us'], 2)}"
        f" us | median of {codec['runs']} |",
        f"| ODrive encode torque / decode feedback | {_f(codec['odrive_encode_torque_us'], 2)} / "
        f"{_f(codec['odrive_decode_feedback_us'], 2)} us | | median of {codec['runs']} |",
    ]
    if "cia402_decode_feedback_us" in codec:
        lines.append(
            f"| CiA 402 encode RPDO1 / decode TPDO1 (struct, from the PDO layout table) | "
            f"{_f(codec['cia402_encode_torque_us'], 2)} / "
            f"{_f(codec['cia402_decode_feedback_us'], 2)} us | canopen's own PDO decode of "
            f"the same TPDO1 {_f(codec.get('cia402_canopen_pdo_decode_us'), 2)} us | median "
            f"of {codec['runs']} |")
    if "lockstep_period_us" in emu:
        lines.append(f"| emulator lockstep CPU per 1 ms period (0.1 ms RK4) | "
                     f"{_f(emu['lockstep_period_us'])} us | bare plant "
                     f"{_f(emu['baseline_plant_advance_us'])} us | median of {emu['runs']} x "
                     f"{emu['periods_per_run']} periods |")
    lines += _compute_rows(comp)
    mj = res.get("mujoco") or {}
    if "mujoco_6dof_period_us" in mj:
        lines.append(
            f"| emulator CPU per 1 ms period: closed form 2-DOF / MuJoCo 2-DOF / MuJoCo 6-DOF "
            f"UR5e (+ friction loss) | {_f(mj['closed_form_2dof_period_us'])} / "
            f"{_f(mj['mujoco_2dof_period_us'])} / {_f(mj['mujoco_6dof_period_us'])} "
            f"({_f(mj['mujoco_6dof_frictionloss_period_us'])}) us | bare advance "
            f"{_f(mj['closed_form_2dof_plant_advance_us'])} / "
            f"{_f(mj['mujoco_2dof_plant_advance_us'])} / "
            f"{_f(mj['mujoco_6dof_plant_advance_us'])} us | median of {mj['runs']} x "
            f"{mj['periods_per_run']} periods |")
    for pacing, lv in (live.get("pacings") or {"spin": live}).items():
        if lv.get("ratio") is None:
            continue
        lines.append(
            f"| live view + metrics, a stuck client and 50 more: loop lateness p99, {pacing} "
            f"pacing (spin_us {_f(lv.get('spin_us', 100.0), 0)}) | "
            f"{_f(lv['lateness_p99_us_clients'])} us | no clients "
            f"{_f(lv['lateness_p99_us_no_clients'])} us (ratio {_f(lv['ratio'], 2)}); "
            f"p99.9 {_f(lv.get('lateness_p999_us_clients'))} vs "
            f"{_f(lv.get('lateness_p999_us_no_clients'))} us; per run p99 "
            f"{lv.get('lateness_p99_us_per_run')}; runs without a fault "
            f"{lv.get('runs_without_faults')} | median of "
            f"{live['runs']} x {_f(live['duration_s'], 0)} s, alternating |")
    lines += [
        *_recorder_rows(rec),
        "",
        "## Bus load at 1 kHz (stuff bits included, worst case)",
        "",
        "| scenario | load |",
        "|---|---|",
        *[f"| {k} | {v * 100:.1f} % |" for k, v in res["busload"].items()],
        "",
        "The `fd_1M_5M` rows put the same payloads in CAN FD frames with a 5 Mbit/s data "
        "phase: for `smcd` that is its CAN FD layout (`bus.data_bitrate`); the other "
        "profiles send classical frames only.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":  # re-render the page from benchmarks/results.json
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    (root / "docs" / "benchmarks.md").write_text(
        render(json.loads((root / "benchmarks" / "results.json").read_text())))
