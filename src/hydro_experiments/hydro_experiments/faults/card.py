"""The card failing in the composed realtime loop: a read that times out, a read that
overran (NI-DAQmx -200284 / -200279, the sim backend's ``read_timeout`` / ``overrun``).

The graph is ``hydro launch --composed --source daq-sim --clock realtime`` with a
recorder: the bridge, estimator, controller and reference in one process, the recorder
in its own. The bridge's command watchdog is its largest (1 s), as in ``command_flood``:
the subject is the card, and the Python estimator and controller do not hold 1 kHz on
a loaded 2-core machine, so a shorter watchdog would trip on them first.
"""

from __future__ import annotations

from typing import Any

from hydro_experiments.faults.harness import MS, Context, scenario, stop_graph, wait_for
from hydro_experiments.faults.judging import (
    check_safe_from_trip,
    is_tripped,
    pump_config,
    recorder_idle,
)
from hydro_experiments.faults.limits import DAQ_MAXIMA
from hydro_experiments.faults.results import Checks
from hydro_msgs_py import interface as hi

FAULT_TIME_S = 2.0  # [s] of sample time from the loop's start (armed and commanding by then)
WATCHDOG_S = float(DAQ_MAXIMA["watchdog_timeout"])
MEASUREMENTS = (hi.ROD_POSITION, hi.PRESSURE_A, hi.PRESSURE_B)  # one message per sample
STATUS_PERIOD_S = 0.1  # [s] the recorder's status lines (its written count)
# [s] the recorder idle this long after the trip has everything: longer than Fast DDS's
# heartbeat period (3 s), with which a writer offers the repair of a lost sample (a
# reliable reader delivers in order: one lost sample holds back every later one)
IDLE_S = 5.0
DRAIN_TIMEOUT_S = 90.0  # [s] wall for the recorder to write its backlog after the trip


def _read_fault(ctx: Context, c: Checks, kind: str, error: str) -> str:
    bag = ctx.workdir / "bag"
    graph = ctx.graph(pump_config(), clock="realtime", composed=True, record=bag,
                      daq={"sim_fault": kind, "sim_fault_time": FAULT_TIME_S,
                           "watchdog_timeout": WATCHDOG_S},
                      overrides={"recorder": {"status_period": STATUS_PERIOD_S}})
    with ctx.probe(mode="pump", clock="realtime") as probe:
        tripped = probe.wait_for(is_tripped, 120, "the trip")
        trip_ns = int(tripped["trip_sample_ns"])
        # the recorder (its own process, behind the 1 kHz loop on 2 cores) gets and writes
        # its backlog before the graph stops: samples it has not received yet would go
        # with their publisher
        wait_for(lambda: recorder_idle(ctx.log_of(graph, "recorder"),
                                       lines=round(IDLE_S / STATUS_PERIOD_S)),
                 DRAIN_TIMEOUT_S, f"the recorder idle for {IDLE_S:g} s after the trip")
        with probe.lock:
            outputs = list(probe.outputs)
    stop_graph(graph)  # the recorder last: its bag closed
    c.value("trip", {k: tripped.get(k) for k in ("trip_reason", "trip_message", "sample_time_s")})
    c.value("trip_sample_ms", trip_ns / MS)
    before = [o for o in outputs if o[0] < trip_ns]
    later = [o for o in outputs if o[0] >= trip_ns]
    c.check(tripped["trip_reason"] == "daq_fault", "trip daq_fault")
    c.check(error in tripped["trip_message"], f"the trip names NI-DAQmx error {error}")
    check_safe_from_trip(c, tripped, before, later)
    reports = _bag_reports(bag, trip_ns)
    c.value("bag", reports)
    c.check(reports and all(r.get("ok") for r in reports.values()),
            "the bag holds every sample before the fault, on every measurement topic "
            "(the bag's stamp check: none missing, duplicate or out of order)")
    counts = {t: r.get("n_samples") for t, r in reports.items()}
    return (f"trip {tripped['trip_reason']} at sample {trip_ns / 1e9:.3f} s: "
            f"{tripped['trip_message'][:140]}; {len(later)} outputs from then on all safe; "
            f"bag: {counts} samples up to the fault, none missing")


def _bag_reports(bag: Any, trip_ns: int) -> dict[str, dict[str, Any]]:
    """Per measurement topic, the stamp check of the bag from its first sample to the
    last one before the trip's (which must be in it)."""
    from hydro_bag import read_arrays
    from hydro_bag.stamps import check_stamps

    arrays = read_arrays(bag)
    out: dict[str, dict[str, Any]] = {}
    for topic in MEASUREMENTS:
        a = arrays.get(topic)
        if a is None or a.stamp is None or not len(a.stamp):
            out[topic] = {"ok": False, "n_samples": 0}
            continue
        report = check_stamps(a.stamp, first_ns=int(a.stamp.min()), last_ns=trip_ns - MS)
        out[topic] = {**report.to_dict(max_gaps=5),
                      "last_before_fault": bool(int(a.stamp.max()) == trip_ns - MS)}
        out[topic]["ok"] = report.ok and out[topic]["last_before_fault"]
    return out


@scenario("daq_read_timeout",
          "the card's read times out (NI-DAQmx -200284) at 2 s of a composed realtime "
          "daq-sim run with a recorder: trip daq_fault, outputs safe (0 V, enables off), "
          "and the bag holds every sample before the fault (stamp check)", realtime=True)
def daq_read_timeout(ctx: Context, c: Checks) -> str:
    return _read_fault(ctx, c, "read_timeout", "-200284")


@scenario("daq_overrun",
          "the card's read reports an overrun (NI-DAQmx -200279) at 2 s of a composed "
          "realtime daq-sim run with a recorder: trip daq_fault, outputs safe (0 V, enables "
          "off), and the bag holds every sample before the fault (stamp check)",
          realtime=True)
def daq_overrun(ctx: Context, c: Checks) -> str:
    return _read_fault(ctx, c, "overrun", "-200279")
