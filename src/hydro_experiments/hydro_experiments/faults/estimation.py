"""A filter that diverges: a pressure transducer with an offset under the estimator's
consistency test (:mod:`hydro_estimator.consistency`)."""

from __future__ import annotations

import time

from hydro_experiments.faults.harness import MS, Context, scenario
from hydro_experiments.faults.judging import first_line, int_field, is_safe, pump_config
from hydro_experiments.faults.results import Checks
from hydro_msgs_py import interface as hi

FAULT_TIME_S = 2.0  # [s] of sample time (as the sensor faults: outputs commanded before)
OFFSET_MPA = 2.0  # chamber A's transducer reads this much high from FAULT_TIME_S on
DETECT_MS = 200.0  # [ms] of sample time: the promise
NIS_WINDOW = 50  # samples of the estimator's NIS test (its nis_window)
SAFE_TIMEOUT_S = 30.0  # [s] wall: the lockstep bridge's watchdog and trip after the flag


@scenario("estimator_divergence",
          f"chamber A's transducer {OFFSET_MPA:g} MPa high from {FAULT_TIME_S:g} s (lockstep "
          f"daq-sim, the estimator's NIS test on, {NIS_WINDOW}-sample window): the estimator "
          f"flags it within {DETECT_MS:g} ms of sample time (diverged on /diagnostics, "
          "level ERROR) and publishes no estimate from that sample on; the controller stops "
          "commanding; the bridge's command watchdog makes the outputs safe and trips "
          "command_timeout")
def estimator_divergence(ctx: Context, c: Checks) -> str:
    ctx.graph(pump_config(), daq={"sim_fault": f"offset:pressure_a={OFFSET_MPA:g}",
                                  "sim_fault_time": FAULT_TIME_S},
              overrides={"estimator": {"nis_window": NIS_WINDOW}})
    with ctx.probe(mode="pump", estimates=True) as probe:
        diverged = probe.wait_for(lambda s: s.get("consistency") == "diverged", 120,
                                  "the estimator's divergence flag", name="hydro/estimator")
        flag_ns = int(diverged["diverged_at_ns"])
        tripped = probe.wait_for(lambda s: s.get("supervisor") == "tripped"
                                 and s.get("outputs_safe") == "True", SAFE_TIMEOUT_S,
                                 "the bridge safe and tripped", since_ns=time.time_ns())
        # two controller reports after the trip (0.5 s apart): the same command count
        ctrl_a = probe.wait_for(lambda s: True, 5, "controller diagnostics",
                                since_ns=time.time_ns(), name="hydro/controller")
        ctrl_b = probe.wait_for(lambda s: True, 5, "later controller diagnostics",
                                since_ns=int(ctrl_a["received_ns"]) + 1,
                                name="hydro/controller")
        with probe.lock:
            estimates = [ns for ns, _ in probe.estimates]
            outputs = list(probe.outputs)
    fault_ns = round(FAULT_TIME_S * 1e9)
    delay = c.value("fault_to_flag_ms", (flag_ns - fault_ns) / MS)
    last_estimate = max(estimates) if estimates else -1
    last_command = int(tripped["last_command_sample_ns"])
    c.value("nis_peak_per_dof", diverged.get("nis_peak"))
    c.value("last_estimate_ms", last_estimate / MS)
    c.value("last_command_sample_ms", last_command / MS)
    c.value("trip", {k: tripped.get(k) for k in ("trip_reason", "trip_message",
                                                  "trip_sample_ns")})
    commanded = [o for o in outputs if o[0] < fault_ns]
    c.check(0 <= delay <= DETECT_MS, f"flagged within {DETECT_MS:g} ms of sample time of the "
                                     f"offset (and not before it)")
    c.check(diverged["level"] == hi.ERROR[0], "/diagnostics: the estimator at level ERROR")
    c.check("diverged" in diverged["message"] and "chi-square" in diverged["message"],
            "/diagnostics names the divergence and the test")
    c.check(0 < last_estimate < flag_ns, "no estimate published from the flagged sample on")
    c.check(last_command < flag_ns, "no command for the flagged sample or later (the "
                                    "controller stopped)")
    c.check(int_field(ctrl_a, "commands") == int_field(ctrl_b, "commands") > 0,
            "the controller's command count stopped")
    c.check(tripped["trip_reason"] == "command_timeout" and tripped["enable"] == "False",
            "the bridge tripped command_timeout, enables off")
    c.check(bool(commanded) and not all(is_safe(o[2]) for o in commanded),
            "the outputs were commanded before the fault")
    c.check(bool(outputs) and is_safe(outputs[-1][2]), "the last outputs message is safe")
    return (f"offset at {FAULT_TIME_S:g} s, flagged at {flag_ns / 1e9:.3f} s ({delay:.0f} ms "
            f"later; NIS peak {diverged.get('nis_peak')} per dof); last estimate "
            f"{last_estimate / 1e9:.3f} s, last command {last_command / 1e9:.3f} s; bridge "
            f"{tripped['supervisor']} ({tripped['trip_reason']}), outputs safe; "
            f"{first_line(diverged['message'], 'diverged')[:160]}")
