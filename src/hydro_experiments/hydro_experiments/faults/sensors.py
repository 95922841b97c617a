"""Sensor faults and the stroke: the position wire cut, chamber A over pressure, a
pressure transducer stuck at one value, a reference beyond the stroke."""

from __future__ import annotations

import math
import time

import numpy as np

from hydro_analysis.runconfig import run_config
from hydro_experiments.faults.harness import MS, Context, poll_until, scenario, stop_graph
from hydro_experiments.faults.judging import (
    check_safe_from_trip,
    first_line,
    int_field,
    is_tripped,
    outputs_after,
    pump_config,
)
from hydro_experiments.faults.results import Checks

# ------------------------------------------------------------------ 7, 8: sensor faults
# [s] of sample time: the probe (volatile, matched after the graph has started) must see
# commanded outputs before the fault; at 0.6 s it once matched too late on 2 cores
FAULT_TIME_S = 2.0
AFTER_TRIP_SAMPLES = 200  # outputs from the trip's sample on judged safe (0.2 s of samples)
LATCH_SAMPLE_S = 0.3  # [s] of sample time after the repair the trip must still be latched


def _sensor_fault(ctx: Context, c: Checks, fault: str, reason: str, *, rearm: bool,
                  within_samples: int = 1) -> str:
    """Inject ``fault`` (a ``sim_fault``) at :data:`FAULT_TIME_S` into a lockstep daq-sim
    graph; the trip ``reason`` must come within ``within_samples`` samples of it, and be
    in the graph's bag (an ERROR status of hydro/daq on /diagnostics naming it)."""
    bag = ctx.workdir / "bag"
    graph = ctx.graph(pump_config(), record=bag,
                      daq={"sim_fault": fault, "sim_fault_time": FAULT_TIME_S})
    with ctx.probe(mode="pump") as probe:
        tripped = probe.wait_for(is_tripped, 120, "the trip")
        trip_ns = int(tripped["trip_sample_ns"])
        poll_until(lambda: len(outputs_after(probe, trip_ns - 1)) >= AFTER_TRIP_SAMPLES, 10)
        with probe.lock:
            later = [o for o in probe.outputs if o[0] >= int(tripped["trip_sample_ns"])]
            before = [o for o in probe.outputs if o[0] < int(tripped["trip_sample_ns"])]
        status = ctx.hydro("daq", "status")
        refused = ctx.hydro("daq", "arm")
        text = ""
        if rearm:
            t = time.time_ns()
            c.check(probe.set_parameter("sim_fault", ""), "the fault cleared (sim_fault '')")
            healthy = probe.wait_for(lambda s: s["measurement_faults"] == "", 20,
                                     "healthy measurements", since_ns=t)
            latched = probe.wait_for(
                lambda s: float(s.get("sample_time_s", 0))
                >= float(healthy["sample_time_s"]) + LATCH_SAMPLE_S, 20,
                f"{LATCH_SAMPLE_S:g} s of samples after the repair")
            rearmed = ctx.hydro("daq", "arm")
            t = time.time_ns()
            follows = probe.wait_for(lambda s: s["supervisor"] == "armed"
                                     and s["enable"] == "True"
                                     and int(s["last_command_wall_ns"]) > t, 20,
                                     "outputs following commands again", since_ns=t)
            c.check(latched["supervisor"] == "tripped" and latched["outputs_safe"] == "True",
                    "repaired, the trip stays latched (outputs safe) until re-armed")
            c.check(rearmed.returncode == 0 and "armed" in rearmed.stdout,
                    f"`hydro daq arm` re-arms (exit {rearmed.returncode})")
            c.check(int(follows["trips"]) == 1, "the outputs follow the commands again")
            text = (f"; repaired: still tripped, `hydro daq arm` exit {rearmed.returncode}, "
                    f"outputs follow commands again")
    stop_graph(graph)  # the recorder last: its bag closed
    recorded = c.value("trip_reasons_in_bag", _recorded_trips(bag))
    c.check(reason in recorded, f"the trip is in the bag (/diagnostics hydro/daq ERROR, "
                                f"trip_reason {reason})")
    delay = c.value("fault_to_trip_samples", (int(tripped["trip_sample_ns"])
                                              - round(FAULT_TIME_S * 1e9)) / MS)
    c.check(tripped["trip_reason"] == reason, f"trip {reason}")
    c.check(0 <= delay <= within_samples,
            "within one sample of the fault" if within_samples == 1
            else f"within {within_samples} samples of the fault")
    check_safe_from_trip(c, tripped, before, later)
    c.check(status.returncode == 1 and f"trip: {reason}" in status.stdout,
            f"`hydro daq status` exit 1 with trip: {reason}")
    c.check(refused.returncode == 1 and "arm refused" in refused.stderr
            and reason in refused.stderr, "`hydro daq arm` refused while the fault is there")
    return (f"trip {tripped['trip_reason']} at sample {int(tripped['trip_sample_ns']) / 1e9:.3f}"
            f" s ({delay:.0f} samples after the fault), {len(later)} outputs from then on all "
            f"safe; `hydro daq status` exit {status.returncode}; arm refused (exit "
            f"{refused.returncode}): {first_line(refused.stderr, 'refused')[:160]}{text}")


def _recorded_trips(bag: object) -> list[str]:
    """The ``trip_reason`` of every ERROR status of hydro/daq on /diagnostics in ``bag``."""
    from hydro_bag import BagReader
    from hydro_msgs_py.topics import DIAGNOSTICS

    reasons = []
    with BagReader(bag) as reader:
        for m in reader.messages(topics=[DIAGNOSTICS]):
            for st in reader.deserialize(m).status:
                if st.name == "hydro/daq" and st.level == 2:
                    reasons.append({kv.key: kv.value for kv in st.values}.get("trip_reason", ""))
    return sorted(set(reasons))


@scenario("wire_break",
          "the position transducer's wire cut: trip wire_break within one sample, outputs "
          "safe; `hydro daq arm` refused while broken; repaired, the trip stays latched "
          "until `hydro daq arm` re-arms; the trip in the bag (/diagnostics ERROR)")
def wire_break(ctx: Context, c: Checks) -> str:
    return _sensor_fault(ctx, c, "broken_wire:position", "wire_break", rearm=True)


@scenario("over_pressure",
          "chamber A held at 25 MPa (limit 20 MPa): trip over_pressure within one sample, "
          "outputs safe; `hydro daq arm` refused while the pressure is there; the trip in "
          "the bag (/diagnostics ERROR)")
def over_pressure(ctx: Context, c: Checks) -> str:
    return _sensor_fault(ctx, c, "pressure:a=25", "over_pressure", rearm=False)


STUCK_WITHIN_SAMPLES = 50  # 50 ms at 1 kHz: the detection promise (hydro_daq.stuck)


@scenario("sensor_stuck",
          "chamber A's transducer frozen at its last reading: trip sensor_stuck within 50 "
          "samples (50 ms), outputs safe; `hydro daq arm` refused while it is stuck; "
          "repaired, the trip stays latched until `hydro daq arm` re-arms")
def sensor_stuck(ctx: Context, c: Checks) -> str:
    return _sensor_fault(ctx, c, "stuck:pressure_a", "sensor_stuck", rearm=True,
                         within_samples=STUCK_WITHIN_SAMPLES)


# ------------------------------------------------------------------ 9: reference off the stroke
OUTSIDE_OFFSET_M = 0.2
OUTSIDE_RUN_S = 3.0
OUTSIDE_MORE_S = 0.6  # [s] of sample time watched after OUTSIDE_RUN_S


@scenario("reference_outside_stroke",
          "a 0.2 m reference on a 0.1 m stroke (lockstep daq-sim): the controller holds the "
          "reference inside the stroke and counts reference_clamped; the bridge's soft "
          "limits catch the rest; the rod never reaches the end stops (max position < "
          "stroke)")
def reference_outside_stroke(ctx: Context, c: Checks) -> str:
    config = run_config(mode="pump", reference="hold", offset=OUTSIDE_OFFSET_M,
                        duration=100.0, seed=3)
    stroke = config.params.cylinder.stroke_mm
    margin = config.law.reference_margin
    # the probe listens before the run starts: a lockstep run reaches the trip in a
    # fraction of a second, and a probe that matched the truth's writer after it had
    # stopped saw none of it (once in a fresh-clone CI run)
    with ctx.probe(mode="pump", truth=True) as probe:
        ctx.graph(config)
        probe.wait_for(lambda s: float(s.get("sample_time_s", 0)) >= OUTSIDE_RUN_S
                       or (is_tripped(s) and float(s.get("sample_time_s", 0)) > 1.0), 180,
                       f"{OUTSIDE_RUN_S:g} s of the run")
        daq = probe.wait_for(lambda s: float(s.get("sample_time_s", 0)) >= OUTSIDE_RUN_S
                             + OUTSIDE_MORE_S or is_tripped(s), 60,
                             f"{OUTSIDE_MORE_S:g} s more of the run")
        ctrl = probe.wait_for(lambda s: True, 5, "controller diagnostics",
                              since_ns=time.time_ns(), name="hydro/controller")
        with probe.lock:
            xs = np.array([x for _, x, _ in probe.truth]) * 1e3
    clamped = c.value("reference_clamped", int_field(ctrl, "reference_clamped"))
    x_max = c.value("max_position_mm", float(np.max(xs)) if len(xs) else math.nan)
    x_min = c.value("min_position_mm", float(np.min(xs)) if len(xs) else math.nan)
    c.value("truth_samples", len(xs))
    c.value("daq_supervisor", daq["supervisor"] if daq else "")
    c.value("trip_reason", daq.get("trip_reason", "") if daq else "")
    c.check(clamped > 1000, "the controller clamped the reference (reference_clamped counted)")
    c.check(len(xs) > 1000 and 0.0 < x_min and x_max < stroke,
            f"the rod never reached an end stop (0 < x < {stroke:g} mm)")
    c.check(x_max > stroke - margin - 1.0, "the rod went to the held reference (near the top)")
    c.check(daq is not None and (daq["supervisor"] == "armed"
                                 or daq.get("trip_reason") == "stroke_limit"),
            "the bridge stayed armed, or its soft limit tripped (stroke_limit)")
    return (f"reference_clamped {clamped}; rod {x_min:.2f}-{x_max:.2f} mm of a {stroke:g} mm "
            f"stroke (held reference {stroke - margin:g} mm); bridge "
            f"{daq['supervisor'] if daq else '?'}"
            + (f" ({daq.get('trip_reason')}: {daq.get('trip_message')})"
               if daq and daq.get("supervisor") == "tripped" else ""))

