"""Bad data: NaN and +-inf on the measurement and command topics; stale,
out-of-order and future stamps."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from hydro_analysis.runconfig import run_config
from hydro_experiments.faults import judging
from hydro_experiments.faults.harness import MS, Context, poll_until, scenario, wait_for
from hydro_experiments.faults.results import Checks
from hydro_experiments.launch import LaunchResult, launch
from hydro_msgs_py import interface as hi

# ------------------------------------------------------------------ 4: NaN and inf
_SENSOR_INJECTIONS = ((hi.ROD_POSITION, math.nan), (hi.ROD_POSITION, math.inf),
                      (hi.PRESSURE_A, -math.inf), (hi.PRESSURE_B, math.nan),
                      (hi.PRESSURE_A, math.inf), (hi.ROD_POSITION, -math.inf))
_COMMAND_INJECTIONS = ((math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0))
# stamps this far ahead of the newest sample the probe saw, so they arrive before the
# genuine ones: the lockstep graph runs at about 1200 samples/s and the probe can lag it
# by 100 ms and more on a loaded machine (100 ms let every injection arrive too late)
INJECTION_LEAD_MS = 500  # < the estimator's max_pending (1000 samples)


def _sensor_message(topic: str, ns: int, value: float) -> Any:
    from sensor_msgs.msg import FluidPressure, JointState

    if topic == hi.ROD_POSITION:
        msg = JointState()
        msg.header.stamp, msg.header.frame_id = hi.to_stamp(ns), hi.FRAME_ID
        msg.name, msg.position = [hi.ROD], [value]
        return msg
    p = FluidPressure()
    p.header.stamp, p.header.frame_id = hi.to_stamp(ns), topic.split("/")[2]
    p.fluid_pressure = value
    return p


AFTER_TRIP_SAMPLES = 50  # outputs after a trip's sample judged safe (50 ms of samples)
INJECT_POLL_S = 0.002  # [s] how often the stamp injector looks for a newer sample


def _wait_sample(probe: Any, ns: int, timeout: float) -> None:
    """Wait until the probe saw the sample stamped ``ns`` [ns] (``timeout`` [s])."""
    wait_for(lambda: (probe.newest_sample_ns or -1) >= ns, timeout,
             f"the run reaching sample {ns / 1e9:.3f} s")


@scenario("nan_inf",
          "NaN/+-inf injected on the measurement topics and the command topic: no non-finite "
          "value on any output or estimate; the estimator leaves the channels out (partial "
          "updates) and ignores the commands (counted); the injecting publisher is a second "
          "command source: multiple_command_sources at once (its node named), none of its "
          "commands reaches an output, arming refused while it is there, re-armed after it "
          "left (command_not_finite from the one source: tests/hydro_daq/test_node.py)")
def nan_inf(ctx: Context, c: Checks) -> str:
    from sensor_msgs.msg import FluidPressure, JointState

    from hydro_experiments.daq_client import DaqClient
    from hydro_experiments.probe import pump_command

    ctx.graph(judging.pump_config(seed=2))
    est = "hydro/estimator"
    with ctx.probe(mode="pump", estimates=True, samples=True) as probe:
        for topic, kind in ((hi.ROD_POSITION, JointState), (hi.PRESSURE_A, FluidPressure),
                            (hi.PRESSURE_B, FluidPressure)):
            probe.publisher(topic, kind)
        judging.wait_armed(probe, 0.5)
        for topic in (hi.ROD_POSITION, hi.PRESSURE_A, hi.PRESSURE_B):
            probe.wait_for_subscribers(topic, 1)
        # -- measurements
        t = time.time_ns()
        before = probe.wait_for(lambda s: True, 5, "estimator diagnostics", since_ns=t,
                                name=est)
        base = probe.newest_sample_ns or 0
        stamps = []
        for i, (topic, value) in enumerate(_SENSOR_INJECTIONS):
            ns = base + (INJECTION_LEAD_MS + 10 * i) * MS
            probe.publisher(topic, None).publish(_sensor_message(topic, ns, value))
            stamps.append(ns)
        _wait_sample(probe, stamps[-1] + 50 * MS, 30)
        t = time.time_ns()
        after = probe.wait_for(lambda s: True, 5, "estimator diagnostics", since_ns=t, name=est)
        partial = judging.increase(before, after, "partial_updates")
        skipped = judging.increase(before, after, "skipped_updates")
        dropped = judging.increase(before, after, "duplicate_channels")
        # -- commands: the probe's publisher is a second command source
        name = probe.node.get_fully_qualified_name()
        t = time.time_ns()
        probe.publisher(hi.PUMP_COMMAND, JointState)
        probe.wait_for_subscribers(hi.PUMP_COMMAND, 2)  # the bridge and the estimator
        tripped = probe.wait_for(judging.is_tripped, 10, "the second source's trip", since_ns=t)
        for n1, n2 in _COMMAND_INJECTIONS:
            probe.publisher(hi.PUMP_COMMAND, None).publish(
                pump_command((probe.newest_sample_ns or 0) + 50 * MS, n1, n2))
        trip_ns = int(tripped["trip_sample_ns"])
        poll_until(lambda: len(judging.outputs_after(probe, trip_ns)) >= AFTER_TRIP_SAMPLES, 10)
        _wait_sample(probe, (probe.newest_sample_ns or 0) + 100 * MS, 30)  # past the stamps
        later = judging.outputs_after(probe, trip_ns)
        named = probe.wait_for(lambda s: name in s.get("trip_message", ""), 10,
                               "the second source named", since_ns=t)
        with DaqClient("/daq", timeout=20) as client:
            client.change("deactivate")
            refused, why = client.change("activate")
            probe.drop_publisher(hi.PUMP_COMMAND)
            answers: list[tuple[bool, str]] = []

            def rearmed() -> bool:
                answers.append(client.change("activate"))
                return answers[-1][0]

            # the bridge sees the publisher gone once discovery tells it: ask until then
            poll_until(rearmed, 20, poll=0.2)
        ok, why_not = answers[-1]
        c.check(ok, f"re-armed after the second source left{'' if ok else ': ' + why_not}")
        t = time.time_ns()
        probe.wait_for(lambda s, t=t: s["supervisor"] == "armed"
                       and int(s["last_command_wall_ns"]) > t, 20,
                       "commands reaching the outputs again", since_ns=t)
        t = time.time_ns()
        last = probe.wait_for(lambda s: True, 5, "estimator diagnostics", since_ns=t, name=est)
        with probe.lock:
            outputs = list(probe.outputs)
            estimates = list(probe.estimates)
    ignored = judging.increase(before, last, "invalid_commands")
    c.value("sensor_values_injected", len(_SENSOR_INJECTIONS))
    c.value("partial_updates", partial)
    c.value("skipped_updates", skipped)
    c.value("genuine_channels_dropped_as_duplicates", dropped)
    c.value("command_trip", [tripped["trip_reason"], named["trip_message"]])
    c.value("estimator_invalid_commands", ignored)
    volts = np.array([o[2] for o in outputs])
    values = [v for _, vs in estimates for v in vs]
    c.value("outputs_checked", len(outputs))
    c.value("estimate_values_checked", len(values))
    c.check(len(outputs) > 1000 and np.all(np.isfinite(volts))
            and np.all(np.abs(volts[:, :-1]) <= 10.0), "every output finite, within +-10 V")
    c.check(len(values) > 1000 and all(math.isfinite(v) for v in values),
            "every estimate (position, velocity, load force, filtered pressures) finite")
    c.check(partial + skipped >= len(_SENSOR_INJECTIONS),
            "every injected measurement left out of its update (partial/skipped, counted)")
    c.check(judging.int_field(last, "covariance_resets") == 0, "the filter never needed a reset")
    c.check(tripped["trip_reason"] == "multiple_command_sources",
            "the injecting publisher tripped multiple_command_sources")
    c.check(name in named["trip_message"], "the second source's node named in the trip")
    c.check(bool(later) and all(judging.is_safe(o[2]) for o in later),
            "outputs safe after the trip: none of its commands reached an output")
    c.check(not refused and name in why, "arming refused while the second source is there")
    c.check(ignored >= len(_COMMAND_INJECTIONS), "the estimator ignored them (invalid_commands)")
    return (f"{len(_SENSOR_INJECTIONS)} NaN/inf measurements: {partial} partial and {skipped} "
            f"skipped updates ({dropped} genuine channels then dropped as duplicates); "
            f"{len(_COMMAND_INJECTIONS)} NaN/inf commands from a second source: trip "
            f"{tripped['trip_reason']}, outputs safe, estimator invalid_commands +{ignored}; "
            f"{len(outputs)} outputs and "
            f"{len(values)} estimate values checked, all finite")


# ------------------------------------------------------------------ 5: stale stamps
# future: 1 s ahead of the newest sample the probe has seen. At +100 ms a busy machine's
# probe lagged that far behind the lockstep graph: the injected command reached the
# estimator before the real one of its stamp, no longer in the future, and was used
STALE_MS, OUT_OF_ORDER_MS, FUTURE_MS = 100, 2, 1000


@scenario("stale_stamps",
          "stale (-100 ms), out-of-order (-2 ms) and future (+1 s) stamps on measurements "
          "and commands of a lockstep sim run: rejected and counted (plant, estimator); the "
          "run equals the offline simulation (position RMS < 1 um, estimate RMS < 1 nm)")
def stale_stamps(ctx: Context, c: Checks) -> str:
    from sensor_msgs.msg import FluidPressure, JointState

    from hydro_analysis.records import records_from_bag
    from hydro_experiments.probe import pump_command
    from hydro_experiments.simulate import simulate

    config = run_config(mode="pump", reference="chirp", duration=2.5, seed=7)
    bag = ctx.workdir / "bag"
    results: list[LaunchResult] = []
    errors: list[BaseException] = []
    injected = {"stale_measurements": 0, "stale_commands": 0, "future_commands": 0}
    with ctx.probe(mode="pump", outputs=False, clock_samples=True) as probe:
        for topic, kind in ((hi.ROD_POSITION, JointState), (hi.PRESSURE_A, FluidPressure),
                            (hi.PUMP_COMMAND, JointState)):
            probe.publisher(topic, kind)

        def run() -> None:
            try:
                # a process per node: the injected messages reach the nodes' inputs over
                # DDS (composed, an input fed by direct calls has no DDS subscription)
                results.append(launch(config, record=bag, workdir=ctx.workdir / "graph",
                                      env=ctx.env, composed=False))
            except BaseException as err:  # noqa: BLE001 - reported below
                errors.append(err)

        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        last = -10**12
        while runner.is_alive():
            ns = probe.newest_sample_ns
            if ns is None or ns < 200 * MS or ns - last < 25 * MS or ns > 2.0e9:
                time.sleep(INJECT_POLL_S)  # the injector's poll for the next sample
                continue
            last = ns
            pubs = {t: probe.publisher(t, None) for t in (hi.ROD_POSITION, hi.PRESSURE_A,
                                                           hi.PUMP_COMMAND)}
            pubs[hi.ROD_POSITION].publish(_sensor_message(hi.ROD_POSITION, ns - STALE_MS * MS,
                                                          0.09))
            pubs[hi.PRESSURE_A].publish(_sensor_message(hi.PRESSURE_A,
                                                        ns - OUT_OF_ORDER_MS * MS, 1.0e7))
            injected["stale_measurements"] += 2
            for offset in (-STALE_MS, -OUT_OF_ORDER_MS):
                pubs[hi.PUMP_COMMAND].publish(pump_command(ns + offset * MS, 5.0, -5.0))
                injected["stale_commands"] += 1
            pubs[hi.PUMP_COMMAND].publish(pump_command(ns + FUTURE_MS * MS, 5.0, -5.0))
            injected["future_commands"] += 1
        runner.join()
        est = probe.latest("hydro/estimator")
    if errors:
        raise errors[0]
    result = results[0]
    c.value("injected", injected)
    c.check(result.ok, f"the run finished{'' if result.ok else ': ' + result.message[:300]}")
    c.check(injected["stale_commands"] >= 20, "at least 20 injections of each kind")
    plant = result.plant_stats
    counted = {"plant_stale_commands": int(plant.get("stale_commands", 0)),
               "plant_future_commands": int(plant.get("future_commands", 0)),
               "estimator_stale_samples": judging.int_field(est, "stale_samples"),
               "estimator_stale_commands": judging.int_field(est, "stale_commands"),
               "estimator_duplicate_commands": judging.int_field(est, "duplicate_commands"),
               "estimator_future_commands": judging.int_field(est, "future_commands")}
    c.value("counted", counted)
    c.check(counted["plant_stale_commands"] >= injected["stale_commands"],
            "plant: every stale/out-of-order command counted (stale_commands)")
    c.check(counted["plant_future_commands"] >= injected["future_commands"],
            "plant: every future command counted (future_commands)")
    c.check(counted["estimator_stale_samples"] >= injected["stale_measurements"],
            "estimator: every stale/out-of-order measurement counted (stale_samples)")
    c.check(counted["estimator_stale_commands"] + counted["estimator_duplicate_commands"]
            >= injected["stale_commands"], "estimator: every stale/out-of-order command "
                                           "counted (stale_commands, or duplicate_commands "
                                           "for the stamp of its newest command)")
    # a "future" stamp is future for the plant; the estimator may have received that
    # sample by the time the command arrives (the probe that stamps it lags behind): then
    # it is counted stale or duplicate instead — every bad command still counted once
    est_rejected = (counted["estimator_stale_commands"] + counted["estimator_duplicate_commands"]
                    + counted["estimator_future_commands"])
    c.check(est_rejected >= injected["stale_commands"] + injected["future_commands"],
            "estimator: every future command counted (future_commands, or stale/duplicate "
            "when the estimator had that sample already)")
    graph = records_from_bag(bag)
    offline = simulate(config, progress=False)
    n = len(offline["t"])
    rms_x = c.value("position_rms_m", float(np.sqrt(np.mean((graph["x"][:n] - offline["x"]) ** 2))))
    rms_est = c.value("estimate_rms_m", float(np.sqrt(np.mean(
        (graph["x_hat"][:n] - offline["x_hat"]) ** 2))))
    c.check(int(plant.get("samples", 0)) == n, "every sample of the run")
    c.check(rms_x < 1e-6, "true position equals the offline simulation (RMS < 1 um)")
    c.check(rms_est < 1e-9, "estimate equals the offline simulation (RMS < 1 nm)")
    return (f"injected {injected['stale_measurements']} stale/out-of-order measurements, "
            f"{injected['stale_commands']} stale/out-of-order and {injected['future_commands']}"
            f" future commands; counted: plant stale {counted['plant_stale_commands']}, "
            f"future {counted['plant_future_commands']}; estimator stale samples "
            f"{counted['estimator_stale_samples']}, stale commands "
            f"{counted['estimator_stale_commands']} (+{counted['estimator_duplicate_commands']} "
            f"duplicates), future "
            f"{counted['estimator_future_commands']}; against the offline simulation: "
            f"position RMS {rms_x:.2e} m, estimate RMS {rms_est:.2e} m")

