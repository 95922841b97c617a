"""The benchmark: per-sample costs, offline real-time factor, graph throughput and latency.

Every figure is measured in one run next to its baseline:

* **per-sample cost** [us] of the plant step (compiled batched RK4; baseline: the same
  right-hand side through :func:`scipy.integrate.solve_ivp` for the sample), the Kalman
  filter step, compiled (baselines: the estimator's ``filterpy`` backend,
  ``kf_step_us_filterpy``, and filterpy's bare ``predict``/``update``), the unscented
  Kalman filter step, compiled (baselines: the ``filterpy`` backend with every sigma
  point in one batched call, ``ukf_step_us_filterpy``, and stock filterpy, one model
  call per sigma point), the controller step
  (baseline: the same law as a numpy matrix product);
* **offline real-time factor** of the closed-loop chirp for both drives (100 s; 10 s with
  ``quick``), and its scaling: a 10x longer run against a short one (time ratio, peak
  memory);
* **lockstep graph throughput** [samples/s] for both drives, the nodes composed in one
  process on the fast path (direct calls between them; baselines: the same process with
  the samples through DDS, ``_dds``; a process per node with the events executor, and
  with rclpy's SingleThreadedExecutor: ``GRAPH_VARIANTS``), and the fast path with the
  recorder taking every topic (``lockstep_recorded_steps_per_s_*``); next to each, the
  CPU time per sample of the plant's thread (the whole loop on the fast path);
* **realtime loop** of both drives: latency from a sample's stamp to the arrival of
  its command (p50, p99, max [us]), missed 1 ms deadlines (ratio, longest run of misses)
  over 30 s (5 s with ``quick``), the same four ways, each next to the loop thread's CPU
  time per sample as a fraction of the period (``loop_cpu_fraction``) and the host's
  steal time during the run (``/proc/stat``, as a fraction of all CPU time:
  ``steal_ratio``); and the DAQ bridge on its simulated card (``daq-sim``, composed on
  the fast path, the bridge's loop driving the graph: ``daq_realtime_*``);
* **memory** of a long lockstep run with the recorder (pump, composed, 60 s of samples;
  10 s with ``quick``): every process' resident set size, sampled once a second, from a quarter of
  the run to its end (growth [MiB] per node; the bag's size for comparison). Not part of
  the default run (``--only memory``).

:func:`run` returns one dict with the keys of ``hydro bench --json`` (the worst of the
two drives for the realtime figures) and ``detail`` with everything else.
"""

from __future__ import annotations

import gc
import math
import os
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.integrate import solve_ivp

from hydro_analysis.runconfig import run_config
from hydro_controller.laws import LawConfig, make_law
from hydro_estimator import EstimatorConfig, PerSigmaPointUKF, make_estimator
from hydro_experiments.launch import launch
from hydro_experiments.simulate import simulate
from hydro_plant.linear import pump_offset_speeds
from hydro_plant.model import N_STATES, rig_rhs
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant

__all__ = ["run", "KEYS"]

KEYS = ("plant_step_us", "kf_step_us", "ukf_step_us", "ukf_naive_step_us", "controller_step_us",
        "offline_rtf_pump", "offline_rtf_valve", "lockstep_steps_per_s_pump",
        "lockstep_steps_per_s_valve", "realtime_latency_p50_us", "realtime_latency_p99_us",
        "realtime_missed_ratio", "lockstep_recorded_steps_per_s_pump",
        "lockstep_recorded_steps_per_s_valve", "daq_realtime_latency_p99_us",
        "daq_realtime_missed_ratio", "loop_cpu_fraction", "realtime_steal_ratio")
PROC_STAT = "/proc/stat"


def _per_call_us(fn: Callable[[], Any], *, seconds: float, warmup: int = 50) -> float:
    """Median over 5 batches of the time per call [us]."""
    for _ in range(warmup):
        fn()
    n = 1
    while True:  # calibrate a batch to about seconds / 5
        t = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t > seconds / 25 or n > 10 ** 6:
            break
        n *= 2
    batches = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        batches.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(batches))


def micro(params: RigParams, *, seconds: float = 1.0) -> dict[str, Any]:
    """Per-sample costs [us] and their baselines."""
    out: dict[str, Any] = {}
    n1o, n2o = pump_offset_speeds(params, 12.0, p_static=params.static_load_pressure_MPa)
    pump, valve = Plant(params, "pump"), Plant(params, "valve")
    out["plant_step_us_pump"] = _per_call_us(lambda: pump.step((n1o, n2o)), seconds=seconds)
    out["plant_step_us_valve"] = _per_call_us(lambda: valve.step((0.2,)), seconds=seconds)
    coeffs, state = valve.coeffs, valve.state.copy()
    buf = np.zeros((1, N_STATES))
    u = np.array([0.2, coeffs.supply_speed])

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        rig_rhs(y[None, :], u, coeffs, buf)
        return buf[0].copy()

    out["plant_step_us_valve_solve_ivp"] = _per_call_us(
        lambda: solve_ivp(rhs, (0.0, 1e-3), state, rtol=1e-6, atol=1e-9), seconds=seconds,
        warmup=5)

    z = np.array([50.0, 4.1, 7.9])
    kf = make_estimator(params, "pump")
    kf.step(z, np.array([n1o, n2o]))
    speeds = np.array([n1o, n2o])
    out["kf_step_us"] = _per_call_us(lambda: kf.step(z, speeds), seconds=seconds)
    filterpy_backend = EstimatorConfig(filter_backend="filterpy")
    kf_filterpy = make_estimator(params, "pump", filterpy_backend)
    kf_filterpy.step(z, speeds)
    out["kf_step_us_filterpy"] = _per_call_us(lambda: kf_filterpy.step(z, speeds),
                                              seconds=seconds)
    bare = KalmanFilter(dim_x=4, dim_z=3, dim_u=3)
    bare.F, bare.B, bare.H, bare.Q, bare.R = kf.kf.F, kf.kf.B, kf.kf.H, kf.kf.Q, kf.kf.R
    u3 = np.array([n1o, n2o, 1.0])

    def bare_step() -> None:
        bare.predict(u=u3)
        bare.update(z)

    out["kf_bare_filterpy_us"] = _per_call_us(bare_step, seconds=seconds)

    zv = np.array([50.0, 1.0, 1.9])
    ukf, naive = make_estimator(params, "valve", EstimatorConfig()), PerSigmaPointUKF(params)
    ukf.step(zv, 0.1)
    naive.step(zv, 0.1)
    out["ukf_step_us"] = _per_call_us(lambda: ukf.step(zv, 0.1), seconds=seconds)
    ukf_filterpy = make_estimator(params, "valve", filterpy_backend)
    ukf_filterpy.step(zv, 0.1)
    out["ukf_step_us_filterpy"] = _per_call_us(lambda: ukf_filterpy.step(zv, 0.1),
                                               seconds=seconds)
    out["ukf_naive_step_us"] = _per_call_us(lambda: naive.step(zv, 0.1), seconds=seconds)

    law = make_law(params, "pump", LawConfig())
    pls = params.static_load_pressure_MPa
    out["controller_step_us"] = _per_call_us(lambda: law.command(50.5, 50.0, 1.0, pls),
                                             seconds=seconds)
    K = law.K.reshape(1, 3)
    e = np.array([-0.5, 1.0, 0.0])
    out["controller_numpy_us"] = _per_call_us(lambda: -(K @ e), seconds=seconds)
    vlaw = make_law(params, "valve", LawConfig())
    out["controller_step_us_valve"] = _per_call_us(lambda: vlaw.command(50.5, 50.0, 1.0, pls),
                                                   seconds=seconds)
    out["plant_step_us"] = max(out["plant_step_us_pump"], out["plant_step_us_valve"])
    out["ukf_speedup"] = out["ukf_naive_step_us"] / out["ukf_step_us"]
    return out


def offline(*, duration: float) -> dict[str, Any]:
    """Real-time factor of a closed-loop chirp of each drive, and the scaling."""
    out: dict[str, Any] = {}
    for mode in ("pump", "valve"):
        config = run_config(mode=mode, reference="chirp", duration=duration)
        simulate(run_config(mode=mode, reference="chirp", duration=0.2))  # compile, warm up
        t = time.perf_counter()
        simulate(config, progress=False)
        wall = time.perf_counter() - t
        out[f"offline_rtf_{mode}"] = duration / wall
        out[f"offline_wall_s_{mode}"] = wall
    # scaling: a 10x longer run against a short one (pump drive)
    short = max(duration / 10.0, 1.0)
    walls, peaks = {}, {}
    for d in (short, 10 * short):
        gc.collect()
        tracemalloc.start()
        t = time.perf_counter()
        simulate(run_config(mode="pump", reference="chirp", duration=d), progress=False)
        walls[d] = time.perf_counter() - t
        peaks[d] = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
    out["scaling"] = {"short_s": short, "long_s": 10 * short,
                      "time_ratio": walls[10 * short] / walls[short],
                      "peak_mib_short": peaks[short], "peak_mib_long": peaks[10 * short],
                      "record_mib_per_s": 17 * 8 * 1000 / 2 ** 20}
    return out


# How the graph runs in the graph sections: (suffix of the keys, executor, composed,
# fast path). The first is the headline (the keys of KEYS), the default graph: the nodes
# in one process, handing each other the samples by direct calls; the others are its
# baselines: the same process with the samples through DDS (the composed graph before the
# fast path), a process per node with the events executor and with rclpy's
# SingleThreadedExecutor.
GRAPH_VARIANTS = (("", "events", True, True), ("_dds", "events", True, False),
                  ("_separate", "events", False, True),
                  ("_separate_single", "single", False, True))
RUN_FIGURES = ("latency_p50_us", "latency_p99_us", "latency_max_us", "missed_ratio",
               "max_consecutive_misses", "loop_cpu_fraction", "steal_ratio")


def cpu_jiffies(path: str = PROC_STAT) -> tuple[int, int] | None:
    """(steal, total) of the host's ``cpu`` line of ``/proc/stat`` [clock ticks]: steal is
    its 8th field, total the sum of the first 8 (user ... steal; guest time is counted in
    user); None where there is no such file."""
    try:
        with open(path, encoding="ascii") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    values = [int(v) for v in fields[1:9]]
    return values[7], sum(values)


def steal_ratio(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float:
    """The fraction of the host's CPU time stolen (by the hypervisor) between two
    :func:`cpu_jiffies` readings; NaN when unknown."""
    if before is None or after is None or after[1] <= before[1]:
        return math.nan
    return (after[0] - before[0]) / (after[1] - before[1])


def _launch_measured(config: Any, **kw: Any) -> dict[str, Any]:
    """The source's statistics of a launch (empty when it failed), with the host's steal
    ratio over the run (``steal_ratio``)."""
    before = cpu_jiffies()
    r = launch(config, **kw)
    steal = steal_ratio(before, cpu_jiffies())
    return {**r.plant_stats, "steal_ratio": steal} if r.ok else {}


def _graph_runs(clock: str, reference: str, *, duration: float, workdir: Path
                ) -> dict[str, dict[str, Any]]:
    """The plant's statistics of a run of each drive in each of ``GRAPH_VARIANTS``
    (key: mode + suffix; empty when the run failed)."""
    out = {}
    for mode in ("pump", "valve"):
        for suffix, executor, composed, fast_path in GRAPH_VARIANTS:
            config = run_config(mode=mode, reference=reference, duration=duration)
            out[mode + suffix] = _launch_measured(
                config, clock=clock, executor=executor, composed=composed,
                fast_path=fast_path, workdir=workdir / f"{clock}_{mode}{suffix}")
    return out


def lockstep(*, duration: float, workdir: Path) -> dict[str, Any]:
    """Lockstep samples per second of each drive in each of ``GRAPH_VARIANTS``, and on
    the fast path with the recorder taking every topic."""
    runs = _graph_runs("lockstep", "chirp", duration=duration, workdir=workdir)
    out = {f"lockstep_steps_per_s_{name}": s.get("steps_per_s", math.nan)
           for name, s in runs.items()}
    # the plant's thread: on the fast path, the whole loop's CPU time per sample (what a
    # busy host does not change, unlike samples per second)
    out.update({f"lockstep_cpu_us_per_sample_{name}": s.get("loop_cpu_us_per_sample", math.nan)
                for name, s in runs.items()})
    for mode in ("pump", "valve"):
        config = run_config(mode=mode, reference="chirp", duration=duration)
        s = _launch_measured(config, clock="lockstep", composed=True,
                             record=workdir / f"recorded_{mode}_bag",
                             workdir=workdir / f"lockstep_recorded_{mode}")
        out[f"lockstep_recorded_steps_per_s_{mode}"] = s.get("steps_per_s", math.nan)
    return out


def _worst(out: dict[str, Any], prefix: str, key: str, names: tuple[str, ...]) -> float:
    values = [out[f"{prefix}{key}_{n}"] for n in names]
    return max(values) if not any(math.isnan(v) for v in values) else math.nan


def realtime(*, duration: float, workdir: Path) -> dict[str, Any]:
    """Realtime latency, missed deadlines, the loop's CPU time and the host's steal of
    each drive in each of ``GRAPH_VARIANTS``, and of the DAQ bridge on its simulated card
    (composed, on the fast path: :mod:`hydro_daq.direct`); the headline figures are the
    worst drive's of the default graph."""
    out: dict[str, Any] = {}
    runs = _graph_runs("realtime", "sine", duration=duration, workdir=workdir)
    for mode in ("pump", "valve"):
        config = run_config(mode=mode, reference="sine", duration=duration)
        runs[f"daq_{mode}"] = _launch_measured(config, clock="realtime", source="daq-sim",
                                               composed=True, fast_path=True,
                                               workdir=workdir / f"realtime_daq_{mode}")
    for name, s in runs.items():
        for key in RUN_FIGURES:
            out[f"realtime_{key}_{name}"] = float(s.get(key, math.nan))
    for key in ("latency_p50_us", "latency_p99_us", "missed_ratio", "max_consecutive_misses"):
        out[f"realtime_{key}"] = _worst(out, "realtime_", key, ("pump", "valve"))
    out["loop_cpu_fraction"] = _worst(out, "realtime_", "loop_cpu_fraction", ("pump", "valve"))
    out["realtime_steal_ratio"] = _worst(out, "realtime_", "steal_ratio", ("pump", "valve"))
    for key in ("latency_p99_us", "missed_ratio"):
        out[f"daq_realtime_{key}"] = _worst(out, "realtime_", key, ("daq_pump", "daq_valve"))
    return out


def _node_name(proc: Any) -> str:
    """The node (or module) a child process runs, from its command line."""
    cmd = proc.cmdline()
    for arg in cmd:
        if arg.startswith("__node:="):
            return arg.split(":=", 1)[1]
    if "-m" in cmd[:-1]:  # the composed graph's process
        return cmd[cmd.index("-m") + 1].rsplit(".", 1)[-1]
    return Path(cmd[0]).name if cmd else str(proc.pid)


def memory(*, duration: float, workdir: Path, period_s: float = 1.0) -> dict[str, Any]:
    """RSS of every process of a lockstep run with the recorder, a quarter in and at the
    end; the graph composed (its fastest: the most samples per second for the recorder
    to take and write)."""
    import threading

    import psutil

    config = run_config(mode="pump", reference="chirp", duration=duration)
    bag = workdir / "memory_bag"
    result: dict[str, Any] = {}
    thread = threading.Thread(target=lambda: result.update(run=launch(
        config, clock="lockstep", record=bag, workdir=workdir / "memory", composed=True)),
        daemon=True)
    me = psutil.Process()
    samples: list[tuple[float, dict[str, float]]] = []
    t0 = time.monotonic()
    thread.start()
    while thread.is_alive():
        rss: dict[str, float] = {}
        for child in me.children(recursive=True):
            try:
                rss[_node_name(child)] = child.memory_info().rss / 2 ** 20
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        if rss:
            samples.append((time.monotonic() - t0, rss))
        thread.join(timeout=period_s)
    run = result.get("run")
    out: dict[str, Any] = {"memory_run_ok": bool(run is not None and run.ok),
                           "memory_duration_s": duration}
    most = max((len(r) for _, r in samples), default=0)
    full = [(t, r) for t, r in samples if len(r) == most]  # every node up
    if len(full) >= 4:
        start = full[len(full) // 4]
        end = full[-1]
        out["memory_wall_s"] = end[0] - start[0]
        out["memory_rss_mib"] = {n: [round(start[1][n], 1), round(end[1][n], 1)]
                                 for n in end[1] if n in start[1]}
        growth = {n: end[1][n] - start[1][n] for n in end[1] if n in start[1]}
        out["memory_growth_mib"] = {n: round(g, 2) for n, g in growth.items()}
        out["memory_max_growth_mib"] = max(growth.values()) if growth else math.nan
    if bag.exists():
        out["memory_bag_mib"] = sum(f.stat().st_size for f in bag.iterdir()) / 2 ** 20
    return out


def run(*, quick: bool = False, sections: tuple[str, ...] = ("micro", "offline", "lockstep",
                                                              "realtime"),
        workdir: str | Path | None = None, progress: Callable[[str], None] | None = None
        ) -> dict[str, Any]:
    """Run the benchmark sections; the result has every key of ``KEYS`` (NaN if skipped)."""
    say = progress or (lambda _m: None)
    work = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="hydro-bench-"))
    params = RigParams()
    detail: dict[str, Any] = {"quick": quick, "cpus": os.cpu_count()}
    if "micro" in sections:
        say("per-sample costs")
        detail.update(micro(params, seconds=0.5 if quick else 2.0))
    if "offline" in sections:
        say("offline real-time factor")
        detail.update(offline(duration=10.0 if quick else 100.0))
    if "lockstep" in sections:
        say("lockstep graph throughput")
        detail.update(lockstep(duration=3.0 if quick else 10.0, workdir=work))
    if "realtime" in sections:
        say("realtime latency")
        detail.update(realtime(duration=5.0 if quick else 30.0, workdir=work))
    if "memory" in sections:
        say("memory of a long lockstep run with the recorder")
        detail.update(memory(duration=10.0 if quick else 60.0, workdir=work))
    result = {k: float(detail.get(k, math.nan)) for k in KEYS}
    result["detail"] = detail
    return result
