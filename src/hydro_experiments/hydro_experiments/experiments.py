"""The experiments of chapter 5 on the node graph: plan, run, record, analyse, report.

:func:`plan_experiment` turns the user's options into an
:class:`~hydro_analysis.runspec.ExperimentPlan` whose defaults are the thesis' tests:

==========  ==========================================================  ====================
experiment  runs (defaults)                                             bags
==========  ==========================================================  ====================
step        square wave 10 mm at 0.5 Hz around 50 mm, 2 Hz design, 6 s   ``bag``
            (Tables 5-1, 5-3)
closedloop  chirp 4 mm 0.1 -> 10 Hz over 100 s, 5 Hz design (Tables     ``bag``
            5-5, 5-6)
openloop    pump: 10 V decaying sweep 10 -> 0.1 Hz, 70 s (5.4.2);       ``bag``
            valve: 1 V around -0.1 V, 0.1 -> 10 Hz, 100 s (5.4.4)
leakage     pump drive held at 50 mm (closed loop, 2 Hz design) at      ``bag_p8MPa``,
            pressure sums 8, 12, 16 MPa, 10 s each, noise seeds         ``bag_p12MPa``...
            seed, seed + 1, ... (5.1.1)
friction    chirp 5 mm 0.1 -> 4 Hz over 66 s around 50 mm,              ``bag_friction``,
            proportional law K_p = 1 rev/(s mm), 12 MPa (5.1.2), and    ``bag_friction_p12.3MPa``
            the same at 3 more pressure sums that dither the pressure   ...
            transducers' resolution (per-direction friction; one
            sweep, ``bag``, without a resolution step or with
            ``p_sums=(12,)``)
identify    square wave 20 mm (pump; valve 10 mm) at 0.5 Hz around      ``bag``
            50 mm, 2 Hz design,
            100 s (``excitation="step_chirp"``: plus a chirp of 0.4
            times the amplitude, 0.1 -> 5 Hz); the online identifier
            (hydro_estimator.identify)
            runs over the recorded measurements and commands
compare     both drives: the step (6 s, 2 Hz design) and the chirp      ``bag_pump_step``,
            (30 s by default, 5 Hz design)                              ``bag_valve_closedloop``
                                                                        ...
==========  ==========================================================  ====================

``duration`` shortens (or lengthens) the sweeps, the step record, the hold runs; for
``compare`` it is the chirp's (the thesis' full test is ``duration=100``).

:func:`run_experiment` launches every run on the graph
(:func:`~hydro_experiments.launch.launch`: lockstep clock for the simulator, realtime for
the DAQ sources), records each into its bag and writes ``run.json``;
:func:`~hydro_analysis.analyze.analyse_directory` reads the bags back and writes ``metrics.json``, the PNG
figures and ``report.html``. ``hydro analyze`` runs the same analysis
(:func:`analyse_path`), so an experiment's bags give the experiment's metrics.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

from hydro_analysis.analyze import METRICS_FILE, REPORT_FILE, Progress
from hydro_analysis.identification import dithered_pressure_sums
from hydro_analysis.report.html import describe_reference
from hydro_analysis.runspec import (
    EXPERIMENTS,
    OPTIONS_TAG,
    RUN_FILE,
    ExperimentError,
    ExperimentPlan,
    RunSpec,
    read_plan,
    write_plan,
)
from hydro_plant.changes import parse_options
from hydro_plant.params import load_params, params_to_yaml

__all__ = ["ExperimentError", "LaunchFailed", "plan_experiment", "run_experiment", "DEFAULTS"]

LOG_DIR = "logs"
LEAKAGE_P_SUMS = (8.0, 12.0, 16.0)  # [MPa]
IDENTIFY_EXCITATIONS = ("step", "step_chirp")
DEFAULTS: dict[str, dict[str, Any]] = {
    "step": {"duration": 6.0, "bandwidth": 2.0},
    "closedloop": {"duration": 100.0, "bandwidth": 5.0},
    "openloop": {"duration": {"pump": 70.0, "valve": 100.0}},
    "leakage": {"duration": 10.0, "bandwidth": 2.0},
    "friction": {"duration": 66.0, "p_sum": 12.0, "proportional_gain": 1.0, "sweeps": 4},
    # the pump drive's square wave 20 mm: E learns from the pressure ringing at each step,
    # +-0.3 MPa at 10 mm against the 0.4 MPa transducer step (converged 52-56 s on three
    # rigs; 12-28 s at 20 mm, docs/experiments.md)
    "identify": {"duration": 100.0, "bandwidth": 2.0, "amplitude": {"pump": 0.02}},
    "compare": {"duration": 30.0, "step_duration": 6.0, "step_bandwidth": 2.0,
                "bandwidth": 5.0},
}


class LaunchFailed(ExperimentError):
    """A run of the experiment did not run to its end on the graph."""


# --------------------------------------------------------------------------- planning
def _options(mode: str, reference: str, duration: float, *, seed: int, **kw: Any) -> dict[str, Any]:
    return {"mode": mode, "reference": reference, "duration": float(duration), "seed": seed,
            **{k: v for k, v in kw.items() if v is not None}}


def plan_experiment(kind: str, *, mode: str | None = None, bandwidth: float | None = None,
                    duration: float | None = None, params: str | None = None, seed: int = 0,
                    source: str = "sim", amplitude: float | None = None,
                    p_sum: float = 12.0, supply_pressure: float = 8.3,
                    p_sums: tuple[float, ...] | None = None,
                    step_duration: float | None = None,
                    design: str = "continuous",
                    changes: tuple[str, ...] = (),
                    plant_options: tuple[str, ...] = (),
                    excitation: str = "step") -> ExperimentPlan:
    """The runs of an experiment with the thesis' defaults (see the module docstring).

    Parameters
    ----------
    kind
        One of ``EXPERIMENTS``.
    mode
        ``pump`` or ``valve`` (needed for step, closedloop, openloop; leakage and
        friction default to the pump drive; compare runs both).
    bandwidth
        Design bandwidth [Hz] (compare: of the chirp; its step keeps 2 Hz).
    duration
        Record length [s] of the sweep / step / each hold (compare: the chirp's).
    params
        Rig parameter file (YAML), default the thesis' rig.
    amplitude
        Step or chirp amplitude [m] (open loop: [V]); default the thesis'.
    p_sum, supply_pressure
        Pump drive pressure sum [MPa] / valve supply pressure [MPa].
    p_sums
        Leakage: the pressure sums of the operating points [MPa]; friction: of the
        sweeps (default :func:`~hydro_analysis.identification.dithered_pressure_sums`
        of ``p_sum``).
    step_duration
        Compare: the step runs' record length [s] (default 6 s).
    changes
        Identify, simulated rig: its parameter changes during the run, each
        ``T:SECTION.KEY=VALUE`` (:mod:`hydro_plant.changes`; a worn pump:
        ``30:pump_circuit.internal_leakage_mm3_per_s_MPa=2194``).
    excitation
        Identify: the closed loop's reference, ``step`` (the square wave, 20 mm for the
        pump drive, 10 mm for the valve drive) or ``step_chirp`` (the same plus a chirp
        of 0.4 times its amplitude, 0.1 -> 5 Hz over the run,
        :class:`~hydro_controller.references.Reference`).
    plant_options
        Compare: rig parameters ``SECTION.KEY=VALUE`` (the future-work options of 6.3,
        e.g. ``pump_circuit.motor_dead_band_rpm=5``); each drive whose sections they change
        (``load``, ``oil`` and its own circuit's) runs its step and chirp a second time on
        the rig with them (runs
        ``<drive>_options_step`` / ``_closedloop``), next to the plain model.
    """
    if kind not in EXPERIMENTS:
        raise ExperimentError(f"experiment = {kind!r} is not allowed "
                              f"(allowed: {', '.join(EXPERIMENTS)})")
    for name, value in (("duration", duration), ("step duration", step_duration)):
        if value is not None and not (value > 0):
            raise ExperimentError(f"{name} = {value!r} s is out of range (allowed: > 0)")
    rig = load_params(params)
    params_yaml = params_to_yaml(rig)
    common: dict[str, Any] = {"seed": seed, "design": design,
                              "supply_pressure": supply_pressure}
    notes: list[str] = []
    if kind in ("step", "closedloop", "openloop", "identify") and mode is None:
        raise ExperimentError(f"experiment {kind} needs --mode (allowed: pump, valve)")
    if changes and (kind != "identify" or source != "sim"):
        raise ExperimentError(f"--change is for the identify experiment on the simulated rig "
                              f"(got experiment {kind}, source {source})")
    if excitation not in IDENTIFY_EXCITATIONS:
        raise ExperimentError(f"excitation = {excitation!r} is not allowed "
                              f"(allowed: {', '.join(IDENTIFY_EXCITATIONS)})")
    if plant_options and kind != "compare":
        raise ExperimentError(f"--plant-option is for the compare experiment (got {kind})")
    if kind == "leakage" and mode not in (None, "pump"):
        raise ExperimentError("the leakage identification is of the pump drive (5.1.1) "
                              "(allowed: --mode pump)")
    if kind in ("leakage", "friction") and mode is None:
        mode = "pump"
    d = DEFAULTS[kind]
    runs: list[RunSpec] = []

    def add(name: str, analysis: str, bag: str, options: dict[str, Any],
            rig_yaml: str = params_yaml) -> None:
        runs.append(RunSpec(name, analysis, bag, options, rig_yaml))

    if kind == "step":
        add("step", "step", "bag", _options(mode, "step", duration or d["duration"],  # type: ignore[arg-type]
                                            bandwidth=bandwidth or d["bandwidth"],
                                            amplitude=amplitude, p_sum=p_sum, **common))
    elif kind == "closedloop":
        add("closedloop", "closedloop", "bag",
            _options(mode, "chirp", duration or d["duration"],  # type: ignore[arg-type]
                     bandwidth=bandwidth or d["bandwidth"], amplitude=amplitude, p_sum=p_sum,
                     **common))
    elif kind == "openloop":
        add("openloop", "openloop", "bag",
            _options(mode, "openloop", duration or d["duration"][mode],  # type: ignore[arg-type,index]
                     amplitude=amplitude, p_sum=p_sum, **common))
    elif kind == "leakage":
        for i, ps in enumerate(p_sums or LEAKAGE_P_SUMS):
            if not 0 < ps <= 40:
                raise ExperimentError(f"pressure sum {ps!r} MPa is out of range "
                                      f"(allowed: > 0 to 40)")
            # each point its own noise (seed + i), as separate tests on a rig
            add(f"p{ps:g}MPa", "hold", f"bag_p{ps:g}MPa",
                _options("pump", "hold", duration or d["duration"],
                         bandwidth=bandwidth or d["bandwidth"], p_sum=float(ps),
                         **{**common, "seed": seed + i}))
    elif kind == "identify":
        add("identify", "identify", "bag",
            _options(mode, excitation, duration or d["duration"],  # type: ignore[arg-type]
                     bandwidth=bandwidth or d["bandwidth"], p_sum=p_sum,
                     amplitude=d["amplitude"].get(mode) if amplitude is None else amplitude,
                     changes=list(changes) or None, **common))
    elif kind == "friction":
        sums = p_sums or dithered_pressure_sums(p_sum, params=rig, count=d["sweeps"])
        for i, ps in enumerate(sums):
            if not 0 < ps <= 40:
                raise ExperimentError(f"pressure sum {ps!r} MPa is out of range "
                                      f"(allowed: > 0 to 40)")
            # the thesis' sweep first ("friction"), then the dither sweeps, each its own noise
            name = "friction" if i == 0 else f"friction_p{ps:g}MPa"
            add(name, "friction", "bag" if len(sums) == 1 else f"bag_{name}",
                _options(mode, "friction", duration or d["duration"], law="proportional",  # type: ignore[arg-type]
                         proportional_gain=d["proportional_gain"], amplitude=amplitude,
                         p_sum=float(ps), **{**common, "seed": seed + i}))
        if len(sums) > 1:
            notes.append(f"The friction sweep runs at {len(sums)} pressure sums "
                         f"({', '.join(f'{ps:g}' for ps in sums)} MPa) that shift the chamber "
                         f"pressures by fractions of the transducers' "
                         f"{rig.sensors.pressure_resolution_MPa:g} MPa resolution; the "
                         f"per-direction friction is fitted to all of them pooled "
                         f"(--p-sums {p_sum:g} runs the thesis' single sweep).")
    else:  # compare
        chirp = duration or d["duration"]
        optioned = parse_options(plant_options, rig)
        for m in ("pump", "valve"):
            variants = [("", params_yaml)]
            if any(getattr(optioned, section) != getattr(rig, section)
                   for section in ("load", "oil", f"{m}_circuit")):  # this drive's sections
                variants.append((OPTIONS_TAG, params_to_yaml(optioned)))
            for tag, rig_yaml in variants:
                add(f"{m}{tag}_step", "step", f"bag_{m}{tag}_step",
                    _options(m, "step", step_duration or d["step_duration"],
                             bandwidth=d["step_bandwidth"], p_sum=p_sum, **common), rig_yaml)
                add(f"{m}{tag}_closedloop", "closedloop", f"bag_{m}{tag}_closedloop",
                    _options(m, "chirp", chirp, bandwidth=bandwidth or d["bandwidth"],
                             p_sum=p_sum, **common), rig_yaml)
        if plant_options and len(runs) == 4:
            raise ExperimentError(f"--plant-option {', '.join(plant_options)} changes "
                                  f"neither drive's model (allowed: values that differ from the "
                                  f"rig's in load, oil, pump_circuit or valve_circuit)")
        if plant_options:
            notes.append(f"With --plant-option {' '.join(plant_options)}: the drives whose "
                         f"model it changes run their step and chirp again on that rig "
                         f"(runs *{OPTIONS_TAG}_*), reported next to the plain model.")
        if chirp != 100.0:
            notes.append(f"The chirp runs {chirp:g} s (0.1 -> 10 Hz) instead of the thesis' "
                         f"100 s, to keep the comparison short on a small machine; "
                         f"--duration 100 runs the thesis' full test.")
    for spec in runs:  # validate now, not after an hour of running
        spec.config()
    settings: dict[str, Any] = {"experiment": kind, "mode": "pump, valve" if kind == "compare"
                                else mode, "source": source, "params": params or "defaults",
                                "seed": seed}
    if bandwidth is not None:
        settings["bandwidth_hz"] = bandwidth
    if changes:
        settings["changes"] = list(changes)
    if plant_options:
        settings["plant_options"] = list(plant_options)
    if duration is not None:
        settings["duration_s"] = duration
    if kind in ("step", "closedloop", "openloop", "leakage", "friction", "identify") \
            and duration is None:
        full = d["duration"] if not isinstance(d["duration"], dict) else d["duration"][mode]
        settings["duration_s"] = full
    settings["notes"] = notes
    return ExperimentPlan(kind=kind, settings=settings, runs=tuple(runs))


# --------------------------------------------------------------------------- running
def _prepare(out: Path, plan: ExperimentPlan) -> None:
    """Make ``out`` ready: a previous experiment's results there are replaced."""
    if (out / RUN_FILE).exists():
        try:
            old = read_plan(out)
            stale = [out / r.bag for r in old.runs]
        except ExperimentError:
            stale = []
        for p in [*stale, out / LOG_DIR]:
            if p.is_dir():
                shutil.rmtree(p)
        for p in [out / METRICS_FILE, out / REPORT_FILE, out / RUN_FILE, *out.glob("*.png")]:
            if p.is_file():
                p.unlink()
    for r in plan.runs:
        if (out / r.bag).exists():
            raise ExperimentError(f"{str(out / r.bag)!r} exists and is not a previous "
                                  f"experiment's bag (allowed: a new or an experiment's "
                                  f"directory)")
    out.mkdir(parents=True, exist_ok=True)


def run_experiment(plan: ExperimentPlan, out: str | Path, *, source: str = "sim",
                   progress: Progress | None = None, executor: str = "events",
                   foxglove: int | None = None, show_samples: bool = False,
                   composed: bool | None = None) -> ExperimentPlan:
    """Run every run of ``plan`` on the node graph, recording ``out/<bag>``.

    Parameters
    ----------
    out
        The experiment directory (created; a previous experiment's results in it are
        replaced).
    source
        ``sim`` (plant node, lockstep clock), ``daq-sim`` or ``daq`` (DAQ node,
        realtime clock).
    progress
        Called with one line per run (start and end).
    foxglove
        Also run the live view (``foxglove_node``) with every run, on this port (0: any
        free one); a Foxglove client reconnects to each run's graph.
    show_samples
        Show each run's progress in samples (:mod:`hydro_experiments.progress`: a bar
        on a terminal, start and end lines otherwise).
    composed
        The loop's nodes in one process (True), each its own (False); None: the
        launch's default (:func:`~hydro_experiments.launch.composed_by_default`).

    Returns
    -------
    ExperimentPlan
        ``plan`` with each run's launch report; also written to ``out/run.json``.

    Raises
    ------
    LaunchFailed
        When a run fails (the bags recorded so far and ``run.json`` are kept).
    """
    from hydro_experiments.launch import launch
    from hydro_experiments.progress import sample_progress

    out = Path(out)
    _prepare(out, plan)
    clock = "lockstep" if source == "sim" else "realtime"
    say = progress or (lambda _line: None)
    launched: dict[str, dict[str, Any]] = {}
    plan = replace(plan, settings={**plan.settings, "source": source, "clock": clock})
    for i, spec in enumerate(plan.runs, 1):
        config = spec.config()
        say(f"run {i}/{len(plan.runs)} {spec.name}: {config.mode} drive, "
            f"{describe_reference(config.reference)}, {config.duration:g} s ({clock})")
        with sample_progress(f"run {i}/{len(plan.runs)} {spec.name}", config.duration,
                             enabled=show_samples) as samples_done:
            result = launch(config, clock=clock, source=source, record=out / spec.bag,
                            workdir=out / LOG_DIR / spec.name, executor=executor,
                            composed=composed, foxglove=foxglove, progress=samples_done)
        samples = int(result.plant_stats.get("samples", 0))
        launched[spec.name] = {"ok": result.ok, "wall_time_s": round(result.wall_time_s, 3),
                               "clock": clock, "source": source, "samples": samples,
                               "plant_stats": result.plant_stats,
                               "exit_codes": result.exit_codes}
        write_plan(replace(plan, launch=launched), out)
        if not result.ok:
            raise LaunchFailed(f"run {spec.name!r} failed: {result.message}")
        say(f"run {i}/{len(plan.runs)} {spec.name}: done, {samples} samples in "
            f"{result.wall_time_s:.1f} s ({samples / max(result.wall_time_s, 1e-9):.0f} "
            f"samples/s), bag {out / spec.bag}")
    plan = replace(plan, launch=launched)
    write_plan(plan, out)
    return plan
