"""Processes killed: the controller or estimator of a lockstep graph, a stand-in
controller of the realtime bridge, and the realtime bridge itself (then restarted)."""

from __future__ import annotations

import math
import os
import signal
import time
from typing import Any

from hydro_experiments.faults import judging
from hydro_experiments.faults.harness import MS, Context, hold, poll_until, scenario, wait_for
from hydro_experiments.faults.limits import SAFE_ALLOWANCE_MS, SLACK_MS, pump_limits
from hydro_experiments.faults.results import Checks
from hydro_experiments.launch import NodeSpec

LIMITS = pump_limits()  # the thesis rig's, as the scenarios' run configurations
WATCHDOG_MS = LIMITS.watchdog_ms
SETTLE_S = 0.3  # [s] of sample time the run is armed before the kill (outputs commanded)
OBSERVE_S = 0.2  # [s] outputs watched after the trip for an unsafe one


def _safe_in_time(c: Checks, reaction: float, in_flight: float, extra: float = 0.0,
                  extra_text: str = "") -> None:
    """The watchdog's deadline: a check with :data:`SAFE_ALLOWANCE_MS`, a timing target
    with :data:`SLACK_MS` (reaction and in-flight times [ms] from the kill)."""
    c.value("safe_deadline_ms", in_flight + WATCHDOG_MS + SAFE_ALLOWANCE_MS + extra)
    c.check(reaction <= in_flight + WATCHDOG_MS + SAFE_ALLOWANCE_MS + extra,
            f"outputs safe within the watchdog time ({WATCHDOG_MS:g} ms + {SAFE_ALLOWANCE_MS:g}"
            f" ms allowance{extra_text}) of the last command that reached them")
    c.timing(reaction <= in_flight + WATCHDOG_MS + SLACK_MS + extra,
             f"outputs safe within the watchdog time ({WATCHDOG_MS:g} ms + {SLACK_MS:g} ms "
             f"slack{extra_text}) of the last command that reached them")


# ------------------------------------------------------------------ 1, 2: a node killed
def _kill_mid_run(ctx: Context, c: Checks, victim: str) -> str:
    graph = ctx.graph(judging.pump_config())
    with ctx.probe(mode="pump") as probe:
        before = judging.wait_armed(probe, 0.5 + SETTLE_S)
        wait_for(lambda: judging.outputs_after(probe, 0), 10, "outputs messages at the probe")
        if not c.check(before and before["supervisor"] == "armed", "armed before the kill"):
            return f"the run was not armed before the kill: {before}"
        t_kill = time.time_ns()
        os.kill(graph.procs[victim].pid, signal.SIGKILL)
        # safe after the kill; or already holding safe since before it (a slow lockstep
        # graph: the 20 ms wall-clock hold began just before the kill) with no command
        # reaching the outputs since
        safe = probe.wait_for(lambda s: s["outputs_safe"] == "True"
                              and (int(s["safe_since_wall_ns"]) > t_kill
                                   or int(s["last_command_wall_ns"])
                                   < int(s["safe_since_wall_ns"])), 10,
                              "safe outputs after the kill", since_ns=t_kill)
        tripped = probe.wait_for(judging.is_tripped, LIMITS.lockstep_trip_s + 8, "the trip",
                                 since_ns=t_kill)
        hold(OBSERVE_S)
        with probe.lock:
            outputs = list(probe.outputs)
    graph.procs[victim].wait(timeout=5)
    safe_ns, last_ns = int(safe["safe_since_wall_ns"]), int(safe["last_command_wall_ns"])
    reaction = c.value("kill_to_safe_ms", (safe_ns - t_kill) / MS)
    silence = c.value("last_command_to_safe_ms", (safe_ns - last_ns) / MS)
    in_flight = c.value("last_command_after_kill_ms", max(0.0, (last_ns - t_kill) / MS))
    after = [o for o in outputs if o[3] > t_kill]
    first_safe = next((i for i, o in enumerate(after) if judging.is_safe(o[2])), None)
    message_ms = c.value("kill_to_safe_message_ms", (after[first_safe][3] - t_kill) / MS
                         if first_safe is not None else math.nan)
    unsafe_later = sum(not judging.is_safe(o[2]) for o in after[first_safe or 0:]) \
        if first_safe is not None else -1
    trip_s = c.value("kill_to_trip_s", (int(tripped["trip_wall_ns"]) - t_kill) / 1e9)
    _safe_in_time(c, reaction, in_flight)
    c.check(silence >= WATCHDOG_MS - 1.0, f"the safe write is the watchdog's (after "
                                          f"{WATCHDOG_MS:g} ms of silence)")
    c.check(safe["enable"] == "False" and all(
        float(v) == 0.0 for k, v in safe.items() if k.startswith("out_")),
        "status: enables off, every output at 0 V")
    c.check(first_safe is not None and unsafe_later == 0,
            "a safe /hydro/daq/outputs message follows the kill, and no unsafe one after it")
    c.check(tripped["trip_reason"] == "command_timeout", "trip command_timeout latched")
    return (f"outputs safe {reaction:.1f} ms after SIGKILL ({silence:.1f} ms after the last "
            f"command reached them"
            f"{f', which arrived {in_flight:.1f} ms after the kill' if in_flight else ''}); "
            f"first safe /hydro/daq/outputs message received {message_ms:.1f} ms after the "
            f"kill, {unsafe_later} unsafe after it; trip {tripped['trip_reason']} "
            f"{trip_s:.2f} s after the kill")


def _register_kill_mid_run(victim: str, expected: str) -> None:
    """Scenario ``<victim>_killed``: :func:`_kill_mid_run` of ``victim``."""
    @scenario(f"{victim}_killed", expected)
    def killed(ctx: Context, c: Checks) -> str:
        return _kill_mid_run(ctx, c, victim)


_register_kill_mid_run(
    "controller", "SIGKILL of the controller mid-run (lockstep daq-sim): outputs safe (0 V, "
    f"enables off) within the {WATCHDOG_MS:g} ms watchdog time of the last command; "
    "command_timeout trip latched")
_register_kill_mid_run(
    "estimator", "SIGKILL of the estimator mid-run: the controller gets no estimates and stops "
    f"commanding; outputs safe within the {WATCHDOG_MS:g} ms watchdog time; "
    "command_timeout trip")


@scenario("controller_killed_realtime",
          "SIGKILL of a stand-in controller of the realtime bridge: the supervisor trips "
          f"command_timeout exactly {WATCHDOG_MS:g} ms of sample time after the last "
          f"command; outputs safe within {WATCHDOG_MS:g} ms (+{SAFE_ALLOWANCE_MS:g} ms "
          f"allowance; target +{SLACK_MS:g} ms) of the last command", realtime=True)
def controller_killed_realtime(ctx: Context, c: Checks) -> str:
    ctx.graph(judging.pump_config(), clock="realtime", nodes=("daq",))
    stand_in = ("--mode", "pump", "--clock", "realtime")
    victim = ctx.standin("standin", *stand_in)
    with ctx.probe(mode="pump", outputs=False) as probe:
        before, stalls = judging.armed_despite_stalls(probe, 0.5 + SETTLE_S)
        while True:
            if not c.check(before["supervisor"] == "armed", "armed before the kill"):
                c.value("stalls_before_kill", len(stalls))
                return (f"the machine stalled the realtime loop before the kill "
                        f"{len(stalls) + 1} times: {before.get('trip_message')}")
            t_kill = time.time_ns()
            os.kill(victim.pid, signal.SIGKILL)
            safe = probe.wait_for(lambda s: s["outputs_safe"] == "True", 10,
                                  "safe outputs after the kill", since_ns=t_kill)
            victim.wait(timeout=5)
            if int(safe["safe_since_wall_ns"]) > t_kill or len(stalls) >= judging.STALL_RETRIES:
                break
            # tripped between the armed status and the kill: the machine's stall (the
            # stand-in descheduled for the watchdog time), not the kill's effect; again
            # with a new stand-in
            stalls.append(safe.get("trip_message", ""))
            victim = ctx.standin(f"standin{len(stalls)}", *stand_in)
            probe.wait_for(lambda s, last=safe: judging.increase(last, s, "commands_received") > 0,
                           60,
                           "commands of the new stand-in", since_ns=time.time_ns())
            before = judging.wait_rearmed(probe, judging.rearm(), SETTLE_S)
        c.value("stalls_before_kill", len(stalls))
        c.check(int(safe["safe_since_wall_ns"]) > t_kill, "outputs went safe after the kill")
        tripped = probe.wait_for(judging.is_tripped, 10, "the trip", since_ns=t_kill)
    safe_ns, last_ns = int(safe["safe_since_wall_ns"]), int(safe["last_command_wall_ns"])
    reaction = c.value("kill_to_safe_ms", (safe_ns - t_kill) / MS)
    in_flight = c.value("last_command_after_kill_ms", max(0.0, (last_ns - t_kill) / MS))
    sample_silence = c.value("sample_time_last_command_to_trip_ms",
                             (int(tripped["trip_sample_ns"])
                              - int(tripped["last_command_sample_ns"])) / MS)
    behind = c.value("loop_behind_wall_clock_ms", max(0.0, (
        (int(tripped["trip_wall_ns"]) - int(tripped["trip_sample_ns"]))
        - (last_ns - int(tripped["last_command_sample_ns"]))) / MS))
    c.check(tripped["trip_reason"] == "command_timeout", "trip command_timeout")
    c.check(sample_silence == WATCHDOG_MS, f"trip exactly {WATCHDOG_MS:g} ms of sample time "
                                           f"after the last command")
    _safe_in_time(c, reaction, in_flight, behind, ", + how far the loop fell behind")
    c.check(safe["enable"] == "False", "enables off")
    return (f"outputs safe {reaction:.1f} ms after SIGKILL, {(safe_ns - last_ns) / MS:.1f} ms "
            f"after the last command (applied {in_flight:.1f} ms after the kill); trip "
            f"{tripped['trip_reason']} {sample_silence:.0f} ms of sample time after the last "
            f"command (loop {behind:.1f} ms behind the wall clock)"
            + (f"; re-armed {len(stalls)}x after the machine stalled the loop before the kill"
               if stalls else ""))


# ------------------------------------------------------------------ 3: the bridge restarted
RESTART_REFERENCE_M = 0.055  # the stand-in's reference; the simulated rod starts at 50 mm
TRACK_TOLERANCE_MM = 0.5
# Realtime scenarios whose subject is not the watchdog run the bridge with a 500 ms one:
# on the 2-core machine a stand-in process is sometimes descheduled for 20 ms, and that
# trip (which controller_killed_realtime measures) would end the scenario early. 100 ms
# were not enough once: the stand-in stalled while `hydro daq arm` started (a Python
# process importing rclpy takes a core for about a second) and the re-armed bridge
# tripped after 42 commands.
REALTIME_WATCHDOG_S = 0.5
UNCONFIGURED_WATCH_S = 0.3  # [s] the unconfigured bridge watched for any output
DISARMED_WINDOW_NS = 1_000_000_000  # [ns] of sample time the disarmed rod is watched
SETTLE_SAMPLE_S = 2.0  # [s] of sample time after arming for the rod to reach the reference
# [s] of armed sample time the first bridge's rod may take to reach the reference before
# the kill (the scenario's precondition, not its subject): the autostart arms on the
# stand-in's matched publisher, whose commands can start a moment later (an idle fresh-clone
# run had the rod at 50.10 mm after 1 s armed, no trip)
FIRST_TRACK_SAMPLE_S = 5.0
ENABLED_OUTPUTS = 500  # enabled outputs after arming before the final status is judged
# [s] wall-clock deadlines of the waits: generous for a machine 2.5x slower, loaded
WINDOW_TIMEOUT_S = 15.0
STATUS_WAIT_S = 5.0  # [s] for the bridge's next status (the diagnostics period is shorter)


@scenario("daq_restarted",
          "SIGKILL of the realtime bridge, then a new bridge process (autostart off): it comes "
          "up unconfigured, then disarmed with outputs safe while the controller commands, "
          "and the rod does not move (< 0.1 mm in 1 s: leakage creep only) until `hydro daq "
          "arm`; after arming, commands reach the outputs and the rod reaches the 55 mm "
          "reference (+-0.5 mm) within 2 s of sample time", realtime=True)
def daq_restarted(ctx: Context, c: Checks) -> str:
    config = judging.pump_config()
    specs, work = ctx.specs(config, clock="realtime", nodes=("daq",),
                            daq={"watchdog_timeout": REALTIME_WATCHDOG_S})
    graph = ctx.start(specs, work)
    rig = specs[0].parameters["params_file"]
    ctx.standin("standin", "--mode", "pump", "--clock", "realtime", "--law",
             "proportional", "--reference", str(RESTART_REFERENCE_M), "--params", rig)
    ref_mm = RESTART_REFERENCE_M * 1e3
    with ctx.probe(mode="pump", clock="realtime", truth=True) as probe:
        judging.wait_armed(probe, 1.0)

        def x_now() -> float:
            with probe.lock:
                return probe.truth[-1][1] * 1e3 if probe.truth else math.nan

        probe.wait_for(lambda s: judging.is_tripped(s)
                       or judging.is_armed(FIRST_TRACK_SAMPLE_S)(s)
                       or abs(x_now() - ref_mm) < TRACK_TOLERANCE_MM, 120,
                       "the rod at the reference")
        first = probe.latest() or {}
        x_first = x_now()
        c.value("first_run", {k: first.get(k) for k in ("supervisor", "trip_reason",
                                                        "trip_message", "sample_time_s")})
        c.check(first.get("supervisor") == "armed" and abs(x_first - ref_mm) < TRACK_TOLERANCE_MM,
                "the first bridge runs and the rod tracks the reference")
        # -- the kill
        os.kill(graph.procs["daq"].pid, signal.SIGKILL)
        graph.procs["daq"].wait(timeout=5)
        # -- the restart: a respawned node on the rig may not arm by itself
        restart = [NodeSpec(s.name, s.module, {**s.parameters, "autostart": False}, s.role)
                   for s in specs]
        rwork = ctx.workdir / "restart"
        rwork.mkdir(exist_ok=True)
        t_restart = time.time_ns()
        ctx.start(restart, rwork)
        up = probe.wait_for(lambda s: s.get("lifecycle") == "unconfigured", 60,
                            "the new bridge (unconfigured)", since_ns=t_restart)
        hold(UNCONFIGURED_WATCH_S)
        with probe.lock:
            written_unconfigured = sum(o[3] > int(up["received_ns"]) for o in probe.outputs)
        from hydro_experiments.daq_client import DaqClient

        with DaqClient("/daq", timeout=30) as client:
            configured, why = client.change("configure")
        c.check(configured, f"configure succeeded{'' if configured else ': ' + why}")
        t_cfg = time.time_ns()
        disarmed = probe.wait_for(lambda s: s["supervisor"] == "disarmed"
                                  and float(s.get("sample_time_s", 0)) > 0.2, 30,
                                  "the disarmed loop running", since_ns=t_cfg)
        t0 = time.time_ns()
        first_out = wait_for(lambda: next((o for o in judging.outputs_after(probe, 0)
                                           if o[3] >= t0), None),
                             WINDOW_TIMEOUT_S, "disarmed outputs")
        s0, s1 = first_out[0], first_out[0] + DISARMED_WINDOW_NS
        wait_for(lambda: judging.outputs_after(probe, s1), WINDOW_TIMEOUT_S,
                 f"{DISARMED_WINDOW_NS / 1e9:g} s of disarmed samples")
        # since the configuration: the killed bridge's statuses (armed, further in sample
        # time when it ran longer than the window before the kill) are in the history too
        still = probe.wait_for(lambda s: float(s.get("sample_time_s", 0))
                               >= float(disarmed["sample_time_s"]) + DISARMED_WINDOW_NS / 1e9,
                               WINDOW_TIMEOUT_S, "a status after the disarmed window",
                               since_ns=t_cfg)
        with probe.lock:
            window = [o for o in probe.outputs if s0 <= o[0] <= s1]
            xs = [x for s, x, _ in probe.truth if s0 <= s <= s1]
        # -- re-arm with the operator's command
        t_arm = time.time_ns()
        arm = ctx.hydro("daq", "arm")
        armed = probe.wait_for(lambda s: s["supervisor"] == "armed", 20, "armed again",
                               since_ns=t_arm)
        t_armed = int(armed["received_ns"])

        def truth_after_arming() -> list[tuple[int, float, int]]:
            with probe.lock:
                return [row for row in probe.truth if row[2] > t_armed]

        arm_stamp = wait_for(lambda: truth_after_arming()[:1], WINDOW_TIMEOUT_S,
                             "the rod's position after arming")[0][0]
        settled = poll_until(lambda: next((s for s, x, _ in truth_after_arming()
                                           if abs(x * 1e3 - ref_mm) < TRACK_TOLERANCE_MM),
                                          None), WINDOW_TIMEOUT_S)
        settled_ns = None if settled is None else settled - arm_stamp

        def enabled_outputs() -> list[tuple[int, Any, Any, int]]:
            with probe.lock:
                return [o for o in probe.outputs if o[3] > t_armed and o[2][-1] == 1.0]

        poll_until(lambda: len(enabled_outputs()) > ENABLED_OUTPUTS, WINDOW_TIMEOUT_S)
        # statuses come at the diagnostics rate: the newest may be from the moment of
        # arming (commands_applied 0, seen once); the first one after the enabled outputs
        t_enabled = time.time_ns()

        def status_after_enabled() -> dict[str, Any] | None:
            with probe.lock:
                return next((dict(s) for s in probe.statuses
                             if s["received_ns"] >= t_enabled), None)

        after = poll_until(status_after_enabled, STATUS_WAIT_S) or probe.latest()
        enabled = enabled_outputs()
        with probe.lock:
            x_end = probe.truth[-1][1] * 1e3 if probe.truth else math.nan
    c.value("unconfigured_outputs_written", written_unconfigured)
    c.check(up["lifecycle"] == "unconfigured" and written_unconfigured == 0,
            "the new bridge comes up unconfigured and writes nothing")
    ignored = judging.increase(disarmed, still, "commands_ignored")
    c.value("disarmed_outputs_messages", len(window))
    c.value("disarmed_commands_ignored", ignored)
    travel = c.value("disarmed_rod_travel_mm", (max(xs) - min(xs)) * 1e3 if xs else math.nan)
    c.value("disarmed_rod_displacement_mm", (xs[-1] - xs[0]) * 1e3 if xs else math.nan)
    c.value("disarmed_rod_position_mm", xs[0] * 1e3 if xs else math.nan)
    c.value("disarmed_loop_rate_hz", (float(still["sample_time_s"])
                                      - float(disarmed["sample_time_s"])) * 1e9
            / max(1, int(still["received_ns"]) - int(disarmed["received_ns"])) * 1e3)
    c.check(len(window) > 500 and all(judging.is_safe(o[2]) for o in window),
            "disarmed: every output safe (0 V, enables off)")
    c.check(ignored > 0 and still["supervisor"] == "disarmed",
            "disarmed while the controller commands (commands received and ignored)")
    c.timing(ignored > 500, "the controller kept commanding (> 500 commands ignored in the "
                            "disarmed second)")
    c.check(bool(xs) and travel < 0.1, "the rod does not move while disarmed (< 0.1 mm in 1 s)")
    c.check(arm.returncode == 0 and "armed" in arm.stdout,
            f"`hydro daq arm` exits 0 (exit {arm.returncode}: "
            f"{(arm.stdout + arm.stderr).strip()[-200:]})")
    settle = c.value("arm_to_reference_sample_s", settled_ns / 1e9
                     if settled_ns is not None else math.nan)
    applied = judging.int_field(after, "commands_applied")
    c.value("commands_applied_after_arm", applied)
    c.check(len(enabled) > ENABLED_OUTPUTS and applied > 0,
            "after arming, commands reach the outputs (enabled)")
    # how many of the realtime stand-in's commands were applied is its rate, not the
    # bridge's behaviour: 46-253 in these 0.5 s of samples, by the machine's load
    c.timing(applied > 100, "more than 100 commands applied in the first "
                            f"{ENABLED_OUTPUTS} enabled outputs")
    c.check(settled_ns is not None and settle < SETTLE_SAMPLE_S,
            f"the rod reaches the reference within {SETTLE_SAMPLE_S:g} s of sample time")
    c.value("after_arm", {k: after.get(k) for k in ("supervisor", "trip_reason", "trip_message",
                                                    "missed_deadlines", "max_consecutive_misses")})
    c.check(after["supervisor"] == "armed" and judging.int_field(after, "trips") == 0, "no trip")
    return (f"killed while tracking ({x_first:.2f} mm); restarted: unconfigured, "
            f"{written_unconfigured} outputs written; configured: disarmed for 1 s, "
            f"{len(window)} outputs all safe, {ignored} commands ignored, rod travel "
            f"{travel:.4f} mm; `hydro daq arm` exit {arm.returncode}; armed: {applied} "
            f"commands applied, {len(enabled)} enabled outputs, rod at the reference "
            f"{settle:.2f} s of sample time after arming ({x_end:.2f} mm)")

