"""The DAQ bridge node on the simulated card (real processes): it tracks like the pure
simulation, a killed controller gets safe outputs within the watchdog time, bad commands
never reach an output, sensor faults trip and need a re-arm (``hydro daq``), refused
parameters, the missing NI-DAQmx driver, and the launcher's handling of the rig."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from support.daq import Probe, pump_command
from support.graph import node_command, processes, run_node_expecting_exit

from hydro_analysis.records import records_from_bag
from hydro_analysis.runconfig import run_config
from hydro_experiments.daq_client import DaqClient
from hydro_experiments.faults.harness import poll_until
from hydro_experiments.faults.judging import outputs_after
from hydro_experiments.faults.limits import SAFE_ALLOWANCE_MS, pump_limits
from hydro_experiments.launch import Graph, graph_nodes, launch, write_params
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import HydroError
from hydro_plant.params import save_params

pytestmark = pytest.mark.graph

MS = 1_000_000
LSB_V = 20.0 / 4096.0  # NI 6025E: 12 bits over +-10 V
WATCHDOG_MS = pump_limits().watchdog_ms  # the node's default watchdog_timeout
# the safe-output deadline's allowance beyond the watchdog time, the campaign's: generous
# for a machine 2.5x slower and loaded (the tight 10 ms slack is a timing target there)
ALLOWANCE_MS = SAFE_ALLOWANCE_MS
RESPONDER = Path(__file__).resolve().parents[1] / "_lib" / "support" / "responder.py"


def _hydro(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hydro_experiments.cli", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def rig(tmp_path, ros_domain):
    """Start daq-sim graphs and helper processes; every one is stopped at the end (by pid,
    also on failure): the daq node first, the recorder last, SIGKILL after 10 s."""
    graphs: list[Graph] = []
    extra: list[subprocess.Popen] = []

    def start(mode: str = "pump", clock: str = "lockstep", *, daq: dict | None = None,
              record: Path | None = None, nodes: tuple[str, ...] | None = None) -> Graph:
        config = run_config(mode=mode, reference="sine", duration=100.0)
        work = tmp_path / f"graph{len(graphs)}"
        work.mkdir()
        rig_file = work / "rig.yaml"
        save_params(config.params, rig_file)
        specs = graph_nodes(config, clock=clock, source="daq-sim", record=record,
                            rig_file=rig_file, stats_file=work / "stats.json", only=nodes)
        specs[0].parameters.update({"duration": 0.0, **(daq or {})})
        graph = Graph(specs, write_params(specs, work / "params.yaml"), work)
        graphs.append(graph)
        graph.start()
        return graph

    def spawn(cmd: list[str]) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        extra.append(proc)
        return proc

    start.spawn = spawn  # type: ignore[attr-defined]
    yield start
    for proc in extra:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    for graph in graphs:
        stop(graph)


def stop(graph: Graph) -> None:
    """Source first, recorder last (so that the bag holds everything)."""
    graph.stop(["daq"])
    graph.stop([n.name for n in graph.nodes if n.role == "node"])
    graph.stop()
    graph.kill_all()


def _armed(min_sample_s: float):
    return lambda s: s["supervisor"] == "armed" and float(s.get("sample_time_s", 0)) >= min_sample_s


# --------------------------------------------------------------------------- tracking
# Bounds on the RMS difference of the true positions [mm]. Measured (seed 3, 2 s):
# pump step 0.018, pump chirp 0.017, valve chirp 0.059, valve step 0.24 (the valve law
# limit-cycles by +-0.5 mm on the upper step in both runs, with a different phase).
TRACKING = [("pump", "step", 0.05), ("pump", "chirp", 0.05), ("valve", "step", 0.6),
            ("valve", "chirp", 0.2)]


@pytest.mark.parametrize("mode, reference, bound_mm", TRACKING,
                         ids=[f"{m}-{r}" for m, r, _ in TRACKING])
def test_daq_sim_tracks_like_the_pure_simulation(tmp_path, ros_domain, mode, reference,
                                                 bound_mm) -> None:
    config = run_config(mode=mode, reference=reference, duration=2.0, seed=3)
    records = {}
    for source in ("sim", "daq-sim"):
        result = launch(config, source=source, record=tmp_path / f"{source}_bag",
                        workdir=tmp_path / f"{source}_work")
        assert result.ok, result.message
        assert result.plant_stats["samples"] == config.steps
        records[source] = records_from_bag(tmp_path / f"{source}_bag")
    assert result.plant_stats["trips"] == 0
    sim, daq = records["sim"], records["daq-sim"]
    n = config.steps
    # the reference is the same signal; take it from whichever bag has the sample (a
    # recorder on a busy machine can miss samples: compare where both bags have them)
    x_ref = np.where(np.isfinite(sim["x_ref"][:n]), sim["x_ref"][:n], daq["x_ref"][:n])
    have = np.isfinite(x_ref) & np.isfinite(sim["x"][:n]) & np.isfinite(daq["x"][:n])
    assert have.mean() > 0.95

    def rms(e: np.ndarray) -> float:
        return float(np.sqrt(np.mean(e[have] ** 2)))

    track_sim, track_daq = rms(sim["x"][:n] - x_ref), rms(daq["x"][:n] - x_ref)
    diff = rms(daq["x"][:n] - sim["x"][:n])
    print(f"\n{mode} {reference}: tracking RMS sim {track_sim * 1e3:.3f} mm, daq-sim "
          f"{track_daq * 1e3:.3f} mm; RMS(x_daq - x_sim) {diff * 1e3:.3f} mm, max "
          f"{np.max(np.abs(daq['x'][:n] - sim['x'][:n])[have]) * 1e3:.3f} mm")
    assert track_daq == pytest.approx(track_sim, rel=0.03)  # measured within 0.4 %
    assert diff < bound_mm * 1e-3
    # the measurements went through the card: position volts on the 12-bit grid
    volts = daq["x_meas"][:n][np.isfinite(daq["x_meas"][:n])] * 1e3 / 10.0  # 0-100 mm: 0-10 V
    np.testing.assert_allclose(np.round(volts / LSB_V) * LSB_V, volts, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- watchdog
REALTIME = pytest.param("realtime", marks=pytest.mark.realtime)
# serial like the campaign's controller_killed: it judges a whole graph's safety timing (one
# parallel run had the safe outputs 1 s late, the cause not found: see _after_the_kill)
LOCKSTEP = pytest.param("lockstep", marks=pytest.mark.serial)


def _after_the_kill(graph: Graph, statuses: list[dict], t_kill: int) -> str:
    """What a failure shows: the bridge's statuses after the kill and its log's end."""
    rows = [f"{(int(s['received_ns']) - t_kill) / MS:8.1f} ms: safe {s.get('outputs_safe')} "
            f"since {(int(s.get('safe_since_wall_ns') or 0) - t_kill) / MS:.1f} ms, holds "
            f"{s.get('watchdog_holds')}, {s.get('supervisor')}, sample {s.get('sample_time_s')}"
            for s in statuses if int(s["received_ns"]) > t_kill]
    log = graph.workdir / "daq.log"
    tail = log.read_text(errors="replace").splitlines()[-60:] if log.exists() else []
    return "\n".join(["statuses after the kill:", *rows, "daq.log:", *tail])


@pytest.mark.parametrize("clock", [LOCKSTEP, REALTIME])
def test_a_killed_controller_gets_safe_outputs_within_the_watchdog_time(rig, clock) -> None:
    if clock == "lockstep":  # the whole graph; the controller process is killed
        graph = rig("pump", "lockstep")
        victim = graph.procs["controller"]
    else:  # a small stand-in controller: the estimator and controller do not keep up with
        graph = rig("pump", "realtime", nodes=("daq",))  # 1 kHz on a busy 2-core machine
        victim = rig.spawn([sys.executable, str(RESPONDER), "--mode", "pump",
                            "--clock", "realtime"])
    with Probe("pump", outputs=False) as probe:
        armed = _armed(0.8)  # 0.3 s of sample time past the arming (outputs commanded)
        before = probe.wait_for(lambda s: armed(s) or s["supervisor"] == "tripped", 90,
                                "an armed run")
        if before["supervisor"] != "armed":  # a stall of the machine, before the kill
            pytest.skip(f"this machine stalled the graph before the kill: "
                        f"{before['trip_message']}")
        t_kill = time.time_ns()
        os.kill(victim.pid, signal.SIGKILL)
        safe = probe.wait_for(lambda s: s["outputs_safe"] == "True"
                              and int(s["safe_since_wall_ns"]) > t_kill, 10,
                              "safe outputs after the kill", since_ns=t_kill)
        tripped = probe.wait_for(lambda s: s["supervisor"] == "tripped", 10, "the trip",
                                 since_ns=t_kill)
        with probe.lock:
            statuses = list(probe.statuses)
    safe_ns = int(safe["safe_since_wall_ns"])
    reaction_ms = (safe_ns - t_kill) / MS
    silence_ms = (safe_ns - int(safe["last_command_wall_ns"])) / MS
    # a command the controller sent just before it died can still arrive (a busy machine
    # delays it): the watchdog time counts from the last command that reached the outputs
    in_flight_ms = max(0.0, (int(safe["last_command_wall_ns"]) - t_kill) / MS)
    # the supervisor's time line: from the sample that applied the last command to the trip
    sample_silence_ms = (int(tripped["trip_sample_ns"])
                         - int(tripped["last_command_sample_ns"])) / MS
    print(f"\n{clock}: outputs safe {reaction_ms:.1f} ms after SIGKILL, {silence_ms:.1f} ms "
          f"after the last command (applied {in_flight_ms:.1f} ms after the kill); trip "
          f"{tripped['trip_reason']} {(int(tripped['trip_wall_ns']) - t_kill) / MS:.0f} ms "
          f"after the kill, {sample_silence_ms:.0f} ms of sample time after the last command")
    assert tripped["trip_reason"] == "command_timeout"
    assert safe["enable"] == "False"
    assert float(safe["out_pump1_speed_command_V"]) == float(safe["out_pump2_speed_command_V"]) == 0
    # realtime on the sim backend: how far the 1 kHz loop fell behind the wall clock
    # between the last command and the trip (a CPU-starved machine; 0 when it kept up)
    behind_ms = max(0.0, ((int(tripped["trip_wall_ns"]) - int(tripped["trip_sample_ns"]))
                          - (int(safe["last_command_wall_ns"])
                             - int(tripped["last_command_sample_ns"]))) / MS) \
        if clock == "realtime" else 0.0
    print(f"{clock}: the loop fell {behind_ms:.1f} ms behind the wall clock meanwhile")
    assert reaction_ms <= in_flight_ms + WATCHDOG_MS + ALLOWANCE_MS + behind_ms, \
        _after_the_kill(graph, statuses, t_kill)
    if clock == "lockstep":  # the hold: wall-clock silence
        assert WATCHDOG_MS - 1.0 <= silence_ms <= WATCHDOG_MS + ALLOWANCE_MS
    else:  # the supervisor trips on the sample clock, exactly the watchdog time later
        assert sample_silence_ms == WATCHDOG_MS


# --------------------------------------------------------------------------- bad commands
K = 300 * MS  # the sample whose command is bad
NAN, INF = math.nan, math.inf


def _one_velocity(ns: int):
    msg = pump_command(ns, -1.0, 1.0)
    msg.velocity = msg.velocity[:1]
    return msg


BAD_COMMANDS = {  # case: (commands sent for sample K, reason of the trip)
    "nan": (lambda: [(K, pump_command(K, NAN, 0.0))], "command_not_finite"),
    "+inf": (lambda: [(K, pump_command(K, 0.0, INF))], "command_not_finite"),
    "-inf": (lambda: [(K, pump_command(K, -INF, 0.0))], "command_not_finite"),
    "out_of_range": (lambda: [(K, pump_command(K, 100.0, 0.0))], "command_out_of_range"),
    "stale": (lambda: [(K - 100 * MS, pump_command(K - 100 * MS, -1.0, 1.0)),
                       (K, pump_command(K, -1.0, 1.0))], "command_stale"),
    "future": (lambda: [(K + 5 * MS, pump_command(K + 5 * MS, -1.0, 1.0)),
                        (K, pump_command(K, -1.0, 1.0))], "command_stale"),
    "malformed": (lambda: [(K, _one_velocity(K))], "command_malformed"),
}


@pytest.mark.parametrize("case", list(BAD_COMMANDS))
def test_bad_commands_never_reach_an_output(rig, case) -> None:
    bad, reason = BAD_COMMANDS[case]

    def respond(ns: int):  # the test is the controller: -1 rev/s, 1 rev/s (the rod holds
        return bad() if ns == K else [(ns, pump_command(ns, -1.0, 1.0))]  # still), K is bad

    rig("pump", "lockstep", nodes=("daq",))
    with Probe("pump", responder=respond) as probe:
        tripped = probe.wait_for(lambda s: s["supervisor"] == "tripped", 60, "the trip")
        probe.wait_for(lambda s: float(s.get("sample_time_s", 0)) > 0.4, 30, "more samples")
        with probe.lock:
            outputs = list(probe.outputs)
    assert tripped["trip_reason"] == reason, tripped["trip_message"]
    assert int(tripped.get(f"rejected_{reason}", 0)) >= 1
    names = outputs[0][1]
    assert names == ("pump1_speed_command", "pump2_speed_command", "enable")
    volts = np.array([o[2] for o in outputs])
    stamps = np.array([o[0] for o in outputs])
    assert np.all(np.isfinite(volts)) and np.all(np.abs(volts[:, :2]) <= 10.0)
    before, after = volts[(stamps > 100 * MS) & (stamps < K)], volts[stamps >= K]
    np.testing.assert_allclose(before[-1], [-0.2, 0.2, 1.0], atol=1e-9)  # 1 rev/s = 0.2 V
    assert len(after) > 50
    np.testing.assert_array_equal(after, 0.0)  # safe values, enables off, from sample K on


def test_a_saturated_pump_command_is_clipped_to_the_drive_span_not_refused(rig) -> None:
    def respond(ns: int):  # pump 2 at 60 rev/s for 15 ms: within the pump's 65 rev/s,
        pulse = K <= ns < K + 15 * MS  # beyond the drive's +-10 V = +-50 rev/s
        return [(ns, pump_command(ns, -1.0, 60.0 if pulse else 1.0))]

    rig("pump", "lockstep", nodes=("daq",))
    with Probe("pump", responder=respond) as probe:
        probe.wait_for(lambda s: float(s.get("sample_time_s", 0)) > 0.4, 60, "a run past K")
        latest = probe.latest()
        with probe.lock:
            outputs = list(probe.outputs)
    assert latest["supervisor"] == "armed" and int(latest["trips"]) == 0, latest["trip_message"]
    volts = np.array([o[2] for o in outputs if K <= o[0] < K + 15 * MS])
    # rate limited 5 rev/s per sample from 1 rev/s, then held at 10 V = 50 rev/s
    np.testing.assert_allclose(volts[:3, 1], [1.2, 2.2, 3.2], atol=1e-9)
    np.testing.assert_allclose(volts[10:, 1], 10.0, atol=1e-9)
    assert len(volts) == 15


# Sensor faults (a wire break, over pressure: trip within one sample, `hydro daq status`,
# arming refused while the fault is there, re-arming after the repair, the trip in the bag)
# are scenarios of the fault campaign: tests/hydro_experiments/test_faults.py.


# --------------------------------------------------------------------------- refusals
# The start-up test of daq_node: a refused combination stops it with exit status 2 (each
# rule: tests/hydro_daq/test_bridge_rules.py; each parameter: test_parameter_specs.py).
BAD_PARAMETERS = [
    (["backend:=nidaqmx", "clock:=lockstep"],
     "parameter 'clock' = 'lockstep' is not allowed with backend: nidaqmx"),
]


@pytest.mark.parametrize("args, message", BAD_PARAMETERS, ids=[a[-1] for a, _ in BAD_PARAMETERS])
def test_the_node_refuses_bad_parameters(ros_domain, args, message) -> None:
    ros_args = [x for a in args for x in ("-p", a)]
    result = run_node_expecting_exit("hydro_daq.node", *ros_args)
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stderr


def test_without_the_ni_driver_configure_fails_with_the_daq_error(ros_domain) -> None:
    node = node_command("hydro_daq.node", "-p", "backend:=nidaqmx", "-p", "clock:=realtime")
    with processes(node) as (proc,):
        with DaqClient("/daq", timeout=60) as client:
            assert client.state() == "unconfigured"
            ok, why = client.change("activate")  # not a transition of this state
            assert not ok and "not allowed in state unconfigured" in why
            assert client.state() == "unconfigured"  # answered, not crashed
        arm = _hydro("daq", "arm")
        status = _hydro("daq", "status")
        disarm = _hydro("daq", "disarm")
        assert proc.poll() is None
    assert arm.returncode == 1, arm.stdout + arm.stderr
    assert "configure failed" in arm.stderr and "NI-DAQmx driver is not available" in arm.stderr
    assert status.returncode == 1
    assert "lifecycle unconfigured" in status.stdout and "last error" in status.stdout
    assert disarm.returncode == 0 and "already disarmed" in disarm.stdout


@pytest.mark.realtime
def test_launching_the_rig_without_the_driver_reports_the_configure_error(tmp_path,
                                                                          ros_domain) -> None:
    config = run_config(mode="pump", reference="step", duration=2.0)
    with pytest.raises(HydroError, match="clock = 'lockstep' is not allowed with source = 'daq'"):
        launch(config, source="daq", workdir=tmp_path / "lockstep")
    result = launch(config, clock="realtime", source="daq", workdir=tmp_path / "w", timeout=90)
    assert not result.ok
    assert "daq configure failed" in result.message
    assert "NI-DAQmx driver is not available" in result.message
    assert all(code is not None for code in result.exit_codes.values())  # all stopped


# --------------------------------------------------------------------------- one command source
def _second_controller(probe: Probe, stop: threading.Event) -> None:
    """Publish +5/-5 rev/s commands (the opposite signs of every controller here) for the
    newest sample the probe saw, until ``stop``."""
    pub = probe.publisher(hi.command_topic("pump"), JointState)
    while not stop.is_set():
        ns = probe.newest_sample_ns
        if ns is not None:
            pub.publish(pump_command(ns, 5.0, -5.0))
        stop.wait(0.002)


@pytest.mark.parametrize("clock", ["lockstep", REALTIME])
def test_a_second_command_publisher_trips_and_never_reaches_an_output(rig, clock) -> None:
    daq = {"watchdog_timeout": 1.0}  # the largest allowed: a busy machine's stalls not tested
    if clock == "lockstep":  # the test is the controller: -1 rev/s, 1 rev/s
        rig("pump", "lockstep", nodes=("daq",), daq=daq)
        controller = Probe("pump", responder=lambda ns: [(ns, pump_command(ns, -1.0, 1.0))])
    else:  # a stand-in controller process commanding 0 rev/s
        rig("pump", "realtime", nodes=("daq",), daq=daq)
        rig.spawn([sys.executable, str(RESPONDER), "--mode", "pump", "--clock", "realtime"])
        controller = Probe("pump", clock="realtime")
    stop = threading.Event()
    with controller as probe, Probe("pump", clock=clock, outputs=False, samples=True) as second:
        name = second.node.get_fully_qualified_name()
        t = time.time_ns()  # the second node is there, its publisher not yet
        armed = probe.wait_for(lambda s: _armed(0.3)(s) or s["supervisor"] == "tripped", 90,
                               "an armed run", since_ns=t)
        if armed["supervisor"] != "armed":
            pytest.skip(f"this machine stalled the graph first: {armed['trip_message']}")
        t = time.time_ns()
        sender = threading.Thread(target=_second_controller, args=(second, stop))
        sender.start()
        try:
            tripped = probe.wait_for(lambda s: s["supervisor"] == "tripped", 30, "the trip",
                                     since_ns=t)
            named = probe.wait_for(lambda s: name in s.get("command_sources", ""), 10,
                                   "the second publisher on /diagnostics", since_ns=t)
            trip_ns = int(tripped["trip_sample_ns"])
            poll_until(lambda: len(outputs_after(probe, trip_ns)) >= 200, 30)
            with DaqClient("/daq", timeout=20) as client:
                client.change("deactivate")
                rearmed, why = client.change("activate")
        finally:
            stop.set()
            sender.join(timeout=5)
        with probe.lock:
            outputs = list(probe.outputs)
    assert tripped["trip_reason"] == "multiple_command_sources", tripped["trip_message"]
    assert name in named["trip_message"], named
    assert not rearmed and "publishers of /hydro/pump/speed_command" in why and name in why
    volts = np.array([o[2] for o in outputs])
    assert len(volts) > 300
    # the second publisher's +5/-5 rev/s (+-1 V) never reached an output
    assert np.all(volts[:, 0] <= 1e-9) and np.all(volts[:, 1] >= -1e-9)
