"""The node graph: lockstep runs against the offline simulator, determinism, realtime,
bad parameters, shutdown, and no DDS traffic off this host."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import psutil
import pytest
from support.graph import RtpsCapture, node_command, run_node_expecting_exit

from hydro_analysis.records import records_from_bag
from hydro_analysis.runconfig import run_config
from hydro_experiments import launch as launch_module
from hydro_experiments.faults.harness import poll_until, wait_for
from hydro_experiments.launch import launch, read_stats
from hydro_experiments.simulate import simulate
from hydro_msgs_py import interface as hi

pytestmark = pytest.mark.graph


def _run(tmp_path, name: str, **kw):
    mode = kw.pop("mode")
    clock = kw.pop("clock", "lockstep")
    composed = kw.pop("composed", False)
    ways = {k: kw.pop(k) for k in ("fast_path", "alone") if k in kw}
    config = run_config(mode=mode, **kw)
    result = launch(config, clock=clock, record=tmp_path / f"{name}_bag",
                    workdir=tmp_path / f"{name}_work", composed=composed, **ways)
    assert result.ok, result.message
    return config, result, records_from_bag(tmp_path / f"{name}_bag")


# composed: the fast path (direct calls between the nodes); composed-dds: the same process,
# the samples through DDS
WAYS = {"separate": {"composed": False}, "composed": {"composed": True},
        "composed-dds": {"composed": True, "fast_path": False}}


@pytest.mark.parametrize("way", list(WAYS))
@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_lockstep_graph_equals_the_offline_simulator(tmp_path, ros_domain, mode, way) -> None:
    config, result, graph = _run(tmp_path, "run", mode=mode, reference="chirp", duration=2.0,
                                 seed=11, **WAYS[way])
    assert set(result.exit_codes) == ({"graph", "recorder"} if WAYS[way]["composed"] else
                                      {"plant", "estimator", "controller", "reference",
                                       "recorder"})
    _assert_equals_offline(config, result, graph)


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_fast_path_publishes_every_topic_of_a_lockstep_run_to_the_recorder(
        tmp_path, ros_domain, mode) -> None:
    """The nodes hand each other the samples by direct calls; the recorder, another
    process, still receives every /hydro topic of the drive, every sample of it."""
    config, result, graph = _run(tmp_path, "run", mode=mode, reference="step", duration=1.0,
                                 seed=3, composed=True)
    stamps = graph["meta"]["stamps"]
    data_topics = set(hi.topics_for_mode(mode)) - {hi.DIAGNOSTICS}
    assert data_topics <= set(stamps), sorted(data_topics - set(stamps))
    for topic in data_topics:
        assert stamps[topic]["missing"] == 0, topic
        assert stamps[topic]["n_samples"] >= config.steps, topic


def test_controller_in_its_own_process_beside_a_composed_graph_equals_the_offline_simulator(
        tmp_path, ros_domain) -> None:
    """Plant, estimator and reference composed on the fast path, the controller alone:
    its edges (estimate and reference in, command out) go through DDS, and the composed
    nodes take each command once (no DDS subscription beside a direct call, none missing)."""
    config, result, graph = _run(tmp_path, "run", mode="pump", reference="chirp",
                                 duration=2.0, seed=11, composed=True, alone=("controller",))
    assert set(result.exit_codes) == {"graph", "controller", "recorder"}
    # a resent sample (the controller's process stalled 0.5 s on a loaded machine) can be
    # answered twice, the second answer stale; a command taken twice would be thousands
    assert result.plant_stats["stale_commands"] <= result.plant_stats["resends"]
    assert result.plant_stats["future_commands"] == 0
    _assert_equals_offline(config, result, graph)


def _assert_equals_offline(config, result, graph) -> None:
    offline = simulate(config)
    n = len(offline["t"])
    assert result.plant_stats["samples"] == n
    resends = result.plant_stats["resends"]
    for topic, report in graph["meta"]["stamps"].items():
        assert report["missing"] == 0, topic
        assert report["duplicates"] <= hi.duplicates_allowed(topic, resends), topic
    rms = np.sqrt(np.mean((graph["x"][:n] - offline["x"]) ** 2))
    assert rms < 1e-6  # [m]: the bound is 1 um
    np.testing.assert_array_equal(graph["x_meas"][:n], offline["x_meas"])  # same noise
    assert np.sqrt(np.mean((graph["x_hat"][:n] - offline["x_hat"]) ** 2)) < 1e-9


def _after_start(monkeypatch, action) -> None:
    """Call ``action(procs)`` (name -> Popen) in a thread as soon as a launch has started
    its processes."""
    original = launch_module.Graph.start

    def start(self):
        original(self)
        threading.Thread(target=action, args=(self.procs,), daemon=True).start()

    monkeypatch.setattr(launch_module.Graph, "start", start)


def test_lockstep_graph_with_resent_samples_equals_the_offline_simulator(
        tmp_path, ros_domain, monkeypatch) -> None:
    """The controller is frozen (SIGSTOP) for 0.8 s of every 1.2 s, longer than the
    plant's 0.5 s resend timeout: the plant resends, the nodes pass the resends on, the
    reference sends its lead window again, and the data still equal the offline run."""
    done = threading.Event()
    freezes = []

    def freeze_controller(procs: dict[str, subprocess.Popen]) -> None:
        # Popen.send_signal does nothing once the process has been waited for (its pid may
        # be another process' by then)
        proc = procs["controller"]
        while not done.wait(0.4) and proc.poll() is None:
            try:
                proc.send_signal(signal.SIGSTOP)
                freezes.append(proc.pid)
                done.wait(0.8)
            finally:
                proc.send_signal(signal.SIGCONT)

    _after_start(monkeypatch, freeze_controller)
    config = run_config(mode="pump", reference="chirp", duration=3.0, seed=5)
    try:
        result = launch(config, record=tmp_path / "bag", workdir=tmp_path / "w", timeout=120,
                        composed=False)  # the controller's own process is frozen
    finally:
        done.set()
    assert result.ok, result.message
    assert freezes and result.plant_stats["resends"] >= 1
    _assert_equals_offline(config, result, records_from_bag(tmp_path / "bag"))


def test_two_lockstep_runs_give_identical_data(tmp_path, ros_domain) -> None:
    _, _, a = _run(tmp_path, "a", mode="valve", reference="step", duration=1.0, seed=4)
    _, _, b = _run(tmp_path, "b", mode="valve", reference="step", duration=1.0, seed=4)
    for key in ("x", "x_meas", "x_hat", "v_hat", "p_a_hat", "p_b_hat", "u", "p_s"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.realtime
@pytest.mark.parametrize("composed", [False, True], ids=["separate", "composed"])
def test_realtime_run_counts_latency_and_deadlines(tmp_path, ros_domain, composed) -> None:
    config = run_config(mode="pump", reference="sine", duration=2.0)
    result = launch(config, clock="realtime", workdir=tmp_path / "rt", composed=composed)
    assert result.ok, result.message
    s = result.plant_stats
    assert s["samples"] == 2000
    # commands arrived, each for a sample the plant sent (at most one a sample), and
    # their latency figures are reported and ordered; how many were in time depends on
    # the machine's load (the figures on a quiet machine are the benchmark's, not a
    # test's)
    assert 0 < s["latency_count"] <= s["samples"]
    assert 0 < s["latency_p50_us"] <= s["latency_p99_us"] <= s["latency_max_us"]
    # misses counted consistently
    assert 0 <= s["max_consecutive_misses"] <= s["missed_deadlines"] <= s["samples"]
    assert s["missed_ratio"] == pytest.approx(s["missed_deadlines"] / s["samples"])
    assert s["loop_cpu_fraction"] > 0  # the loop thread's CPU time per sample, reported


# One start-up test per executable: the node stops with exit status 2 and the message
# (every parameter's refusals: tests/hydro_msgs_py/test_parameter_specs.py).
BAD = [
    ("hydro_plant.node", ["-p", "mode:=hydraulic"], "parameter 'mode' = 'hydraulic' is not "
     "allowed (allowed: one of pump, valve)"),
    ("hydro_estimator.node", ["-p", "q_diagonal:=[1.0, 2.0]"], "parameter 'q_diagonal'"),
    ("hydro_controller.node", ["-p", "poles:=[1.0, -600.0, -700.0]"], "parameter 'poles'"),
    ("hydro_controller.reference_node", ["-p", "signal:=ramp"], "parameter 'signal'"),
]


def test_composed_node_refuses_what_is_not_a_node(ros_domain) -> None:
    from hydro_experiments.composed_node import main

    assert main(["plant=hydro_plant.node", "estimator=no.such.module"]) == 2
    assert main(["plant"]) == 2
    assert main(["a=hydro_plant.node", "a=hydro_estimator.node"]) == 2


def test_composed_node_stops_on_a_bad_parameter_of_one_node(tmp_path, ros_domain) -> None:
    params = tmp_path / "params.yaml"
    params.write_text("estimator:\n  ros__parameters:\n    substeps: 0\n", encoding="utf-8")
    out = subprocess.run([sys.executable, "-m", "hydro_experiments.composed_node",
                          "plant=hydro_plant.node", "estimator=hydro_estimator.node",
                          "--ros-args", "--params-file", str(params)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "parameter 'substeps' = 0" in out.stderr


@pytest.mark.parametrize("module, args, message", BAD, ids=[f"{m}:{a[1]}" for m, a, _ in BAD])
def test_nodes_refuse_bad_parameters(ros_domain, module, args, message) -> None:
    result = run_node_expecting_exit(module, *args)
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stderr


def test_node_refuses_a_params_file_that_is_not_yaml(tmp_path, ros_domain) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text("cylinder: [unclosed\n")
    result = run_node_expecting_exit("hydro_plant.node", "-p", f"params_file:={rig}")
    assert result.returncode == 2
    assert "is not valid YAML" in result.stderr


def test_launch_fails_when_a_node_dies(tmp_path, ros_domain, monkeypatch) -> None:
    config = run_config(mode="pump", reference="sine", duration=30.0)
    killed = {}

    stats = tmp_path / "w" / "plant_stats.json"

    def kill_estimator(procs: dict[str, subprocess.Popen]) -> None:  # once the loop runs
        wait_for(lambda: read_stats(stats).get("samples", 0) >= 1000, 60, "1 s of the run")
        procs["estimator"].send_signal(signal.SIGKILL)
        killed["pid"] = procs["estimator"].pid

    _after_start(monkeypatch, kill_estimator)
    t0 = time.monotonic()
    result = launch(config, workdir=tmp_path / "w", timeout=40, composed=False)
    assert "pid" in killed
    assert not result.ok
    assert "estimator exited early" in result.message
    assert time.monotonic() - t0 < 30  # noticed, not waited out
    assert all(code is not None for code in result.exit_codes.values())  # all stopped


def test_a_node_prints_its_stacks_on_the_dump_signal_and_runs_on(tmp_path, ros_domain) -> None:
    from hydro_msgs_py.node_support import STACK_DUMP_SIGNAL

    log = tmp_path / "reference.log"
    with open(log, "wb") as out:  # lockstep, no /clock: it waits, spinning
        proc = subprocess.Popen(node_command("hydro_controller.reference_node"), stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    def logged(needle: str) -> bool:
        return needle in log.read_text(encoding="utf-8", errors="replace")

    try:  # the node logs its reference once built, after the dump handler is registered
        wait_for(lambda: logged("reference ") or proc.poll() is not None, 60, "the node up")
        proc.send_signal(STACK_DUMP_SIGNAL)
        # faulthandler writes the dump frame by frame, innermost first: wait for its end
        # (run_node's frame in node_support.py), not its first line
        wait_for(lambda: (logged("most recent call first") and logged("node_support.py"))
                 or proc.poll() is not None, 20, "the stack dump")
        assert proc.poll() is None  # a dump, not an exit
        text = log.read_text(encoding="utf-8", errors="replace")
        assert "most recent call first" in text and "node_support.py" in text, text
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)


def test_stopping_a_process_that_ignores_sigint_dumps_its_stacks_then_kills_it() -> None:
    from hydro_experiments.launch import stop_processes

    code = ("import faulthandler, signal, time\n"
            "from hydro_msgs_py.node_support import STACK_DUMP_SIGNAL\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "faulthandler.register(STACK_DUMP_SIGNAL)\n"
            "print('ready', flush=True)\n"
            "time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline() == "ready\n"
        t0 = time.monotonic()
        stop_processes([proc], timeout=0.5)
        assert time.monotonic() - t0 < 5.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    assert proc.returncode == -signal.SIGKILL
    err = proc.stderr.read()
    assert "most recent call first" in err and 'File "<string>", line 6' in err, err  # sleep


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["ctrl_c", "sigterm"])
def test_ctrl_c_or_sigterm_stops_the_whole_graph(tmp_path, ros_domain, sig, status) -> None:
    cmd = [sys.executable, "-m", "hydro_experiments.cli", "launch", "--mode", "valve",
           "--reference", "sine", "--duration", "300", "--workdir", str(tmp_path / "w")]
    # SIGINT as at a terminal: a pytest started in the background by a script (an
    # asynchronous list of a shell without job control) has it ignored, and so would
    # the launcher (POSIX; Python then installs no KeyboardInterrupt handler)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:  # the signal once the graph runs (its plant has written its first statistics)
        wait_for(lambda: read_stats(tmp_path / "w" / "plant_stats.json").get("samples", 0)
                 > 0 or proc.poll() is not None, 60, "the graph running")
        proc.send_signal(sig)
        # the launcher's own limit: STOP_TIMEOUT for the nodes, then SIGKILL
        out, err = proc.communicate(timeout=3 * launch_module.STOP_TIMEOUT + 30)
    finally:
        if proc.poll() is None:  # its nodes run in sessions of their own: stop them too
            nodes = psutil.Process(proc.pid).children(recursive=True)
            proc.send_signal(signal.SIGUSR1)  # its threads' stacks, into its stderr
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.communicate(timeout=2)  # read them (it keeps running)
            proc.kill()
            _, err = proc.communicate(timeout=10)
            for node in nodes:
                with contextlib.suppress(psutil.NoSuchProcess):
                    node.kill()
            psutil.wait_procs(nodes, timeout=10)
            logs = "".join(f"\n--- {p.name}:\n{p.read_text()[-2000:]}"
                           for p in sorted((tmp_path / "w").glob("*.log")))
            pytest.fail(f"hydro launch did not stop within its limit after {sig.name}; "
                        f"its stderr:\n{err}{logs}")
    started = next((line for line in err.splitlines()
                    if line.startswith("launch:") and "(pid " in line), "")
    pids = [int(p.split("pid ")[1].rstrip(")")) for p in started.split(", ") if "pid " in p]

    def gone(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False

    try:
        assert pids, err
        assert proc.returncode == status, err
        poll_until(lambda: all(gone(pid) for pid in pids), 5)
        assert [pid for pid in pids if not gone(pid)] == []
    finally:  # a launcher that died of the signal left its nodes: stop them here
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_no_dds_traffic_leaves_the_host(tmp_path, ros_domain) -> None:
    with RtpsCapture() as capture:
        config = run_config(mode="pump", reference="step", duration=1.0)
        result = launch(config, workdir=tmp_path / "w")
    assert result.ok, result.message
    assert capture.count == 0, f"{capture.count} RTPS packets on a non-loopback interface"
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    _ = json
