"""The DAQ bridge in the composed fast loop (``composed_node --delivery direct``): lockstep
bit for bit as over DDS, realtime with its services answered while the loop runs, and
the wall-clock watchdog driving the outputs safe when the loop stalls inside the chain."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from support.daq import Probe

from hydro_analysis.records import records_from_bag
from hydro_analysis.runconfig import run_config
from hydro_bag import BagReader
from hydro_experiments.faults.harness import poll_until, wait_for
from hydro_experiments.faults.judging import is_safe
from hydro_experiments.launch import Graph, graph_nodes, launch, write_params
from hydro_msgs_py import interface as hi
from hydro_plant.params import save_params

pytestmark = pytest.mark.graph

STALL_GRAPH = Path(__file__).resolve().parents[1] / "_lib" / "support" / "stall_graph.py"


def _hydro(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hydro_experiments.cli", *args],
                          capture_output=True, text=True, timeout=timeout)


def _stop(graph: Graph) -> None:
    """The composed process first, the recorder last (the bag holds everything)."""
    graph.stop(["graph"])
    graph.stop()
    graph.kill_all()


# --------------------------------------------------------------------------- lockstep
def test_lockstep_direct_runs_are_bit_identical_and_equal_the_dds_run(tmp_path,
                                                                       ros_domain) -> None:
    config = run_config(mode="pump", reference="step", duration=1.0, seed=5)
    records = {}
    for name, fast_path in (("direct_a", True), ("direct_b", True), ("dds", False)):
        result = launch(config, source="daq-sim", record=tmp_path / f"{name}_bag",
                        workdir=tmp_path / f"{name}_work", fast_path=fast_path)
        assert result.ok, result.message
        assert set(result.exit_codes) == {"graph", "recorder"}  # composed by default
        assert result.plant_stats["samples"] == config.steps
        assert result.plant_stats["commands_applied"] == config.steps
        records[name] = records_from_bag(tmp_path / f"{name}_bag")
    a, b, dds = records["direct_a"], records["direct_b"], records["dds"]
    assert set(a) == set(b) == set(dds)
    for key in sorted(a):
        if not isinstance(a[key], np.ndarray):
            continue
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"direct twice: {key}")
        np.testing.assert_array_equal(a[key], dds[key], err_msg=f"direct against dds: {key}")
    # the run tracked its reference (the arrays compared are a closed loop's, not empty)
    have = np.isfinite(a["x"][:config.steps])
    assert have.mean() > 0.95 and np.ptp(a["x"][:config.steps][have]) > 5e-3


# --------------------------------------------------------------------------- realtime
def _realtime_graph(tmp_path: Path, bag: Path) -> Graph:
    config = run_config(mode="pump", reference="sine", duration=100.0)
    rig_file = tmp_path / "rig.yaml"
    save_params(config.params, rig_file)
    specs = graph_nodes(config, clock="realtime", source="daq-sim", record=bag,
                        rig_file=rig_file, stats_file=tmp_path / "stats.json", composed=True)
    # until stopped; the largest watchdog time: the subject is the services, and the
    # Python estimator and controller do not hold 1 kHz on a loaded 2-core machine
    specs[0].parameters.update({"duration": 0.0, "watchdog_timeout": 1.0})
    graph = Graph(specs, write_params(specs, tmp_path / "params.yaml"), tmp_path,
                  composed=True, delivery="direct")
    graph.start()
    return graph


@pytest.mark.realtime
def test_realtime_direct_loop_answers_lifecycle_and_parameters_and_publishes_every_topic(
        tmp_path, ros_domain) -> None:
    bag = tmp_path / "bag"
    graph = _realtime_graph(tmp_path, bag)
    try:
        with Probe("pump", outputs=False) as probe:
            armed = probe.wait_for(lambda s: s["supervisor"] == "armed"
                                   and float(s.get("sample_time_s", 0)) >= 0.5, 120,
                                   "an armed run")
            disarmed = _hydro("daq", "disarm")
            t = time.time_ns()
            # inactive: disarmed (a trip the loaded machine caused would stay until arm)
            probe.wait_for(lambda s: s["lifecycle"] == "inactive", 20, "disarmed", since_ns=t)
            status = _hydro("daq", "status")
            parameter = probe.set_parameter("sim_fault", "")  # the parameter service
            rearm: list[subprocess.CompletedProcess] = []

            def arm() -> bool:
                rearm.append(_hydro("daq", "arm"))
                return rearm[-1].returncode == 0

            poll_until(arm, 60, poll=0.5)
            t = time.time_ns()
            again = probe.wait_for(lambda s: s["supervisor"] == "armed"
                                   and int(s["last_command_wall_ns"]) > t, 30,
                                   "armed again, the outputs following the commands",
                                   since_ns=t)
        codes_running = graph.poll()
    finally:
        _stop(graph)
    codes = graph.poll()
    assert codes_running == {"graph": None, "recorder": None}, codes_running
    assert codes == {"graph": 0, "recorder": 0}, {n: graph.tail(n) for n in codes}
    assert disarmed.returncode == 0, disarmed.stdout + disarmed.stderr
    assert "inactive" in status.stdout, status.stdout + status.stderr
    assert parameter
    assert rearm and rearm[-1].returncode == 0, rearm[-1].stdout + rearm[-1].stderr
    assert float(again["sample_time_s"]) > float(armed["sample_time_s"])
    assert int(again["commands_applied"]) > int(armed["commands_applied"])
    expected = {hi.ROD_POSITION, hi.PRESSURE_A, hi.PRESSURE_B, hi.PUMP_SPEED, hi.SIM_STATE,
                hi.DAQ_OUTPUTS, hi.PUMP_COMMAND, hi.REFERENCE, hi.ESTIMATE,
                hi.ESTIMATE_PRESSURE_A, hi.ESTIMATE_PRESSURE_B, hi.DIAGNOSTICS}
    with BagReader(bag) as reader:
        counts = {t.name: t.message_count for t in reader.info.topics}
    assert {t for t in expected if counts.get(t, 0) > 0} == expected, counts


# --------------------------------------------------------------------------- watchdog
WATCHDOG_S = 0.1  # the stall test's watchdog_timeout (its hold: the outputs safe)


@pytest.mark.realtime
def test_a_loop_stalled_inside_the_chain_gets_safe_outputs_from_the_watchdog(
        tmp_path, ros_domain) -> None:
    params = {"daq": {"ros__parameters": {
        "mode": "pump", "clock": "realtime", "backend": "sim", "autostart": True,
        "duration": 0.0, "watchdog_timeout": WATCHDOG_S, "lockstep_trip_timeout": 1.0,
        "expected_subscribers": 1, "stats_file": str(tmp_path / "stats.json")}}}
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump(params), encoding="utf-8")
    marker = tmp_path / "stall"
    log = open(tmp_path / "stall_graph.log", "wb")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen([sys.executable, str(STALL_GRAPH), str(marker), "--ros-args",
                             "--params-file", str(params_file)], stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        with Probe("pump") as probe:
            wait_for(lambda: probe.outputs, 120, "the bridge's outputs at the probe")
            marker.with_suffix(".go").write_text("")  # the stall may begin
            wait_for(marker.exists, 120, "the stall (armed and commanded first)")
            stalled_ns = int(poll_until(lambda: marker.read_text() or None, 5))

            def after_stall() -> list:
                with probe.lock:
                    return [o for o in probe.outputs if o[3] > stalled_ns]

            wait_for(lambda: any(is_safe(o[2]) for o in after_stall()), 30,
                     "a safe outputs message while the loop is stalled")
            alive = proc.poll() is None
            with probe.lock:
                outputs = list(probe.outputs)
        marker.with_suffix(".release").write_text("")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        log.close()
    before = [o for o in outputs if o[3] <= stalled_ns]
    during = [o for o in outputs if o[3] > stalled_ns]
    assert alive  # the process ran on: only the loop's thread was blocked
    assert before and not is_safe(before[-1][2]), "commanded (enabled) before the stall"
    first_safe = next(i for i, o in enumerate(during) if is_safe(o[2]))
    # the loop wrote nothing after the stall began but what was in flight: the safe
    # message came from the watchdog thread, for the stalled sample
    assert all(o[0] <= during[first_safe][0] for o in during[:first_safe])
    assert during[first_safe][0] == max(o[0] for o in outputs)
    print(f"\nsafe outputs {(during[first_safe][3] - stalled_ns) / 1e6:.1f} ms after the "
          f"stall began (watchdog_timeout {WATCHDOG_S * 1e3:g} ms)")
