"""A command flood: 10x the loop rate of valid commands on the realtime bridge, then
commands with wrong stamps."""

from __future__ import annotations

import json
import math
import signal
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from hydro_experiments.faults import judging
from hydro_experiments.faults.harness import MS, Context, hold, poll_until, scenario
from hydro_experiments.faults.limits import DAQ_MAXIMA, pump_limits
from hydro_experiments.faults.results import Checks
from hydro_msgs_py.interface import HISTORY_DEPTH, SAMPLE_PERIOD_NS

# ------------------------------------------------------------------ 6: command flood
FLOOD_RATE_HZ = 10_000.0
FLOOD_SECONDS = 4.0  # [s] at least; RSS read each second, judged over the last 2
FLOOD_STALE_MS = 2000.0  # wrong stamps: older than the largest command age below
# The bridge's watchdog time and largest command age in this scenario: the stand-in
# flooder, publishing 10 kHz from Python on a 2-core machine shared with the bridge,
# stalls its own sample subscription for up to ~100 ms now and then on a quiet machine
# (its commands then carry an old stamp and the 100 ms of the other realtime scenarios
# tripped command_stale), and for several hundred ms with two CPU-bound processes beside
# it (300 ms tripped command_timeout before the flood began): the bridge's largest
# watchdog time, 1 s. The flood's own checks do not depend on it.
FLOOD_WATCHDOG_S = float(DAQ_MAXIMA["watchdog_timeout"])  # [s]
# The bridge's resident memory settles during the first ~2 s of a flood (the command
# reader's history and the allocator's arenas filling: a CI run saw +1.4 MiB, +2.1 MiB,
# +0.03 MiB in its first three seconds); a leak keeps growing. Judged over the flood's
# last MEMORY_WINDOW_S seconds, after that warm-up, on the private memory (RssAnon,
# where a leak of the heap shows): the whole resident set also counts library pages
# read in as new code paths first run and the DDS transport's shared-memory segments
# paged in as they are first written, neither a leak. And only once every topic's
# transient-local writer history is full (HISTORY_DEPTH samples, 5 s at 1 kHz): until
# then each sample adds to it (a CI run on a slow host, the loop at a third of its
# rate, saw +1.3 MiB in the last 2 s of a 4 s flood, 6.7 s into the run); the flood
# goes on, up to MEMORY_WAIT_S, until the window opens after that.
MEMORY_FIELD = "RssAnon"
HISTORY_FULL_S = HISTORY_DEPTH * SAMPLE_PERIOD_NS / 1e9 + 0.5  # [s] of sample time
MEMORY_WAIT_S = 30.0
MEMORY_GROWTH_KIB = 1024
MEMORY_WINDOW_S = 2
FLOOD_LAG_GROWTH_MS = 20.0
BASELINE_S = 2.0  # [s] the loop watched without the flood
FLOOD_START_S = 0.2  # [s] the flood under way before its window opens
AFTER_TRIP_SAMPLES = 100  # outputs after the wrong-stamp trip judged safe
LIMITS = pump_limits()  # the thesis rig's, as the scenario's run configuration
LOOP_HZ = 1.0 / LIMITS.period_s  # [Hz] the bridge's sample rate (the channel map's)


def _loop_timing(outputs: Sequence[tuple[int, Any, Any, int]]) -> tuple[float, float]:
    """From the bridge's outputs messages (stamp = the sample's time on the wall clock):
    samples per wall-clock second [Hz], and how much further the loop fell behind the
    wall clock from the first to the last quarter of the window [ms] (median of
    ``received - stamp``; it grows when the loop cannot keep its rate)."""
    if len(outputs) < 8:
        return 0.0, math.inf
    stamps = np.array([o[0] for o in outputs], dtype=np.int64)
    received = np.array([o[3] for o in outputs], dtype=np.int64)
    wall = (received[-1] - received[0]) / 1e9
    rate = (stamps[-1] - stamps[0]) / MS / wall if wall > 0 else 0.0
    lag = (received - stamps) / MS
    q = len(lag) // 4
    return float(rate), float(np.median(lag[-q:]) - np.median(lag[:q]))


def _armed_throughout(b0: dict[str, Any], b1: dict[str, Any]) -> bool:
    """Whether the bridge was armed at both statuses with no trip between them."""
    return (b0["supervisor"] == b1["supervisor"] == "armed"
            and judging.increase(b0, b1, "trips") == 0)


@scenario("command_flood",
          "10 kHz of valid commands (10x the loop rate; a proportional law asking beyond the "
          "drives' span after reference steps) on the realtime bridge, after 2 s at 1 kHz: "
          f"outputs within +-{LIMITS.max_abs_V:g} V and {LIMITS.rate_V_per_sample:g} V per "
          "sample (both limits acting), the bridge's private memory flat (< 1 MiB over the last "
          "2 s), "
          f"no trip (watchdog {FLOOD_WATCHDOG_S * 1e3:g} ms); then flood commands with wrong "
          f"({FLOOD_STALE_MS:g} ms old) stamps: "
          "rejected (command_stale trip), outputs safe; timing targets (reported): the loop "
          f"at {LOOP_HZ / 1e3:g} kHz (+-5 %) with and without the flood", realtime=True)
def command_flood(ctx: Context, c: Checks) -> str:
    graph = ctx.graph(judging.pump_config(), clock="realtime", nodes=("daq",),
                      daq={"watchdog_timeout": FLOOD_WATCHDOG_S})
    flooder = ctx.standin("flooder", "--mode", "pump", "--clock", "realtime", "--law",
                       "flood", "--wait-signal", "--rate", str(FLOOD_RATE_HZ), "--stale-ms",
                       str(FLOOD_STALE_MS))
    pid = graph.procs["daq"].pid
    with ctx.probe(mode="pump", clock="realtime") as probe:
        judging.wait_armed(probe, 0.5)
        fresh = lambda: probe.wait_for(lambda s: True, 5, "a status",  # noqa: E731
                                       since_ns=time.time_ns())
        b0 = fresh()
        hold(BASELINE_S)
        b1 = fresh()
        stalls = []  # a trip before the flood is the machine's stall, not the subject: re-arm
        while not _armed_throughout(b0, b1) and len(stalls) < judging.STALL_RETRIES:
            stalls.append(f"{b1.get('trip_reason')}: {b1.get('trip_message', '')}"[:160])
            b0 = judging.wait_rearmed(probe, judging.rearm())
            hold(BASELINE_S)
            b1 = fresh()
        c.value("stalls_before_flood", stalls)
        with probe.lock:
            baseline = [o for o in probe.outputs if int(b0["received_ns"]) <= o[3]
                        <= int(b1["received_ns"])]
        # -- the flood
        flooder.send_signal(signal.SIGUSR2)
        hold(FLOOD_START_S)
        s0 = fresh()
        rss = [judging.rss_kib(pid)]
        heap = [judging.rss_kib(pid, MEMORY_FIELD)]
        sample_s = [float((probe.latest() or {}).get("sample_time_s", 0.0))]
        while len(rss) <= FLOOD_SECONDS or (sample_s[-1 - MEMORY_WINDOW_S] < HISTORY_FULL_S
                                            and len(rss) <= MEMORY_WAIT_S):
            hold(1.0)
            rss.append(judging.rss_kib(pid))
            heap.append(judging.rss_kib(pid, MEMORY_FIELD))
            sample_s.append(float((probe.latest() or {}).get("sample_time_s", 0.0)))
        s1 = fresh()
        with probe.lock:
            window = [o for o in probe.outputs if int(s0["received_ns"]) <= o[3]
                      <= int(s1["received_ns"])]
        # -- wrong stamps
        t_bad = time.time_ns()
        flooder.send_signal(signal.SIGUSR1)
        tripped = probe.wait_for(judging.is_tripped, 10, "the trip on wrong stamps", since_ns=t_bad)
        trip_ns = int(tripped["trip_sample_ns"])
        poll_until(lambda: len(judging.outputs_after(probe, trip_ns)) >= AFTER_TRIP_SAMPLES, 10)
        later = judging.outputs_after(probe, trip_ns)
    flooder.send_signal(signal.SIGINT)
    flooder.wait(timeout=10)
    stats: dict[str, Any] = {}
    for line in ctx.log("flooder").splitlines():
        if line.startswith("{"):
            stats = json.loads(line)
    baseline_hz, baseline_lag = _loop_timing(baseline)
    loop_hz, lag = _loop_timing(window)
    c.value("loop_rate_baseline_hz", baseline_hz)
    c.value("loop_lag_growth_baseline_ms", baseline_lag)
    c.value("loop_rate_flood_hz", loop_hz)
    c.value("loop_lag_growth_flood_ms", lag)
    wall = (int(s1["received_ns"]) - int(s0["received_ns"])) / 1e9
    received = judging.increase(s0, s1, "commands_received")
    c.value("commands_taken_by_the_bridge_hz", received / wall if wall > 0 else 0.0)
    c.value("flooder", stats)
    c.value("rss_kib", rss)
    c.value("rss_anon_kib", heap)
    c.value("rss_sample_time_s", sample_s)
    missed = {"baseline": judging.increase(b0, b1, "missed_deadlines"),
              "flood": judging.increase(s0, s1, "missed_deadlines")}
    c.value("missed_deadlines", missed)
    volts = np.array([o[2][:-1] for o in window])
    stamps = np.array([o[0] for o in window])
    steps = np.diff(volts, axis=0) if len(volts) > 1 else np.zeros((0, 2))
    gaps = np.diff(stamps) // MS if len(stamps) > 1 else np.zeros(0)
    rate_ok = bool(len(steps)) and bool(np.all(
        np.abs(steps) <= LIMITS.rate_V_per_sample * gaps[:, None] + 1e-9))
    max_v = c.value("max_abs_output_V", float(np.max(np.abs(volts))) if len(volts) else 0.0)
    max_step = c.value("max_step_V_per_sample", float(np.max(
        np.abs(steps) / np.maximum(gaps, 1)[:, None])) if len(steps) else 0.0)
    c.value("outputs_in_window", len(window))
    at_rate_limit = c.value("samples_at_rate_limit", int(np.sum(
        np.any(np.abs(steps) >= LIMITS.rate_V_per_sample - 1e-6, axis=1))) if len(steps) else 0)
    at_clip = c.value("samples_at_magnitude_limit", int(np.sum(
        np.any(np.abs(volts) >= LIMITS.max_abs_V - 1e-6, axis=1))) if len(volts) else 0)
    growth = c.value("rss_anon_growth_last_2s_kib", heap[-1] - heap[-1 - MEMORY_WINDOW_S])
    c.check(int(stats.get("valid", 0)) > 0 and received > 0,
            "the flood's valid commands reached the bridge")
    c.timing(float(stats.get("rate_hz", 0.0)) >= 0.9 * FLOOD_RATE_HZ,
             f"the flood reached {FLOOD_RATE_HZ:g} Hz (within 10 %)")
    c.timing(0.95 <= baseline_hz / LOOP_HZ <= 1.05,
             f"without the flood the loop runs at {LOOP_HZ:g} Hz (+-5 %)")
    c.check(b1["supervisor"] == "armed", "armed without the flood")
    c.check(s1["supervisor"] == "armed" and judging.increase(b1, s1, "trips") == 0,
            "no trip during the valid flood")
    c.timing(len(window) > 0.9 * wall * LOOP_HZ, "outputs published every sample")
    c.check(len(window) > 1, "outputs published during the flood")
    c.check(max_v <= LIMITS.max_abs_V + 1e-9,
            f"outputs magnitude-limited (+-{LIMITS.max_abs_V:g} V)")
    c.check(rate_ok, f"outputs rate-limited ({LIMITS.rate_V_per_sample:g} V per sample)")
    c.check(at_rate_limit > 0 and at_clip > 0, "both limits acted (the flood asked for more)")
    c.timing(0.95 <= loop_hz / LOOP_HZ <= 1.05 and lag < FLOOD_LAG_GROWTH_MS,
             f"the loop keeps {LOOP_HZ:g} Hz (+-5 %) during the flood, falling no further "
             f"behind the wall clock (< {FLOOD_LAG_GROWTH_MS:g} ms)")
    c.check(sample_s[-1 - MEMORY_WINDOW_S] >= HISTORY_FULL_S,
            f"the memory window opened once the writer histories were full ({HISTORY_FULL_S:g}"
            f" s of samples, within {MEMORY_WAIT_S:g} s of flood)")
    c.check(growth < MEMORY_GROWTH_KIB, f"the bridge's private memory ({MEMORY_FIELD}) does "
                                        f"not grow (< {MEMORY_GROWTH_KIB} KiB over the last 2 s)")
    c.check(tripped["trip_reason"] == "command_stale"
            and judging.int_field(tripped, "rejected_command_stale") >= 1,
            "wrong stamps rejected: command_stale, counted")
    c.check(bool(later) and all(judging.is_safe(o[2]) for o in later), "outputs safe after it")
    return (f"flood {float(stats.get('rate_hz', 0)):.0f} Hz ({stats.get('valid', 0)} valid, "
            f"{stats.get('stale', 0)} stale commands), the bridge took "
            f"{c.values['commands_taken_by_the_bridge_hz']:.0f}/s; loop {baseline_hz:.1f} Hz "
            f"before, {loop_hz:.1f} Hz during the flood (lag growth {baseline_lag:+.1f} / "
            f"{lag:+.1f} ms, missed deadlines {missed}); "
            f"{len(window)} outputs: max |V| {max_v:.2f} V ({at_clip} samples at "
            f"{LIMITS.max_abs_V:g} V), max "
            f"step {max_step:.3f} V/sample ({at_rate_limit} at the limit); memory {rss} KiB "
            f"({MEMORY_FIELD} {heap} KiB); "
            f"trip {s1['trip_reason'] or 'none'} during the flood; wrong stamps: trip "
            f"{tripped['trip_reason']} "
            f"({judging.int_field(tripped, 'rejected_command_stale')} rejected), "
            f"{len(later)} outputs after it all safe"
            + (f"; re-armed {len(stalls)}x after the machine stalled the loop before the flood"
               f" ({stalls[0]})" if stalls else ""))

