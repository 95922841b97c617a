"""The experiments of chapter 5 on the node graph: plan, run, record, analyse, report.

:func:`plan_experiment` turns the user's options into an
:class:`~hydro_experiments.runspec.ExperimentPlan` whose defaults are the thesis' tests:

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
friction    chirp 5 mm 0.1 -> 4 Hz over 66 s around 50 mm,              ``bag``
            proportional law K_p = 1 rev/(s mm), 12 MPa (5.1.2)
compare     both drives: the step (6 s, 2 Hz design) and the chirp      ``bag_pump_step``,
            (30 s by default, 5 Hz design)                              ``bag_valve_closedloop``
                                                                        ...
==========  ==========================================================  ====================

``duration`` shortens (or lengthens) the sweeps, the step record, the hold runs; for
``compare`` it is the chirp's (the thesis' full test is ``duration=100``).

:func:`run_experiment` launches every run on the graph
(:func:`~hydro_experiments.launch.launch`: lockstep clock for the simulator, realtime for
the DAQ sources), records each into its bag and writes ``run.json``;
:func:`analyse_directory` reads the bags back and writes ``metrics.json``, the PNG
figures and ``report.html``. ``hydro analyze`` runs the same analysis
(:func:`analyse_path`), so an experiment's bags give the experiment's metrics.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hydro_experiments.evaluate import RunResult, analyse_run, clean_json, summarise
from hydro_experiments.report import experiment_figures, run_figures, write_report
from hydro_experiments.report.figures import FigureInfo
from hydro_experiments.report.html import describe_reference
from hydro_experiments.runspec import (
    EXPERIMENT_OF_ANALYSIS,
    EXPERIMENTS,
    RUN_FILE,
    ExperimentError,
    ExperimentPlan,
    RunSpec,
    infer_run_spec,
    read_plan,
    write_plan,
)
from hydro_msgs_py.errors import HydroError
from hydro_plant.params import RigParams, load_params, params_to_yaml

__all__ = ["ExperimentError", "LaunchFailed", "Analysis", "plan_experiment", "run_experiment",
           "analyse_directory", "analyse_path", "load_run", "DEFAULTS", "METRICS_FILE",
           "REPORT_FILE"]

METRICS_FILE = "metrics.json"
REPORT_FILE = "report.html"
LOG_DIR = "logs"
LEAKAGE_P_SUMS = (8.0, 12.0, 16.0)  # [MPa]
DEFAULTS: dict[str, dict[str, Any]] = {
    "step": {"duration": 6.0, "bandwidth": 2.0},
    "closedloop": {"duration": 100.0, "bandwidth": 5.0},
    "openloop": {"duration": {"pump": 70.0, "valve": 100.0}},
    "leakage": {"duration": 10.0, "bandwidth": 2.0},
    "friction": {"duration": 66.0, "p_sum": 12.0, "proportional_gain": 1.0},
    "compare": {"duration": 30.0, "step_duration": 6.0, "step_bandwidth": 2.0,
                "bandwidth": 5.0},
}
Progress = Callable[[str], None]


class LaunchFailed(ExperimentError):
    """A run of the experiment did not run to its end on the graph."""


@dataclass
class Analysis:
    """What an analysis wrote."""

    metrics: dict[str, Any]
    results: list[RunResult]
    figures: list[str]
    report: Path
    metrics_file: Path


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
                    design: str = "continuous") -> ExperimentPlan:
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
        Leakage: the pressure sums of the operating points [MPa].
    step_duration
        Compare: the step runs' record length [s] (default 6 s).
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
    if kind in ("step", "closedloop", "openloop") and mode is None:
        raise ExperimentError(f"experiment {kind} needs --mode (allowed: pump, valve)")
    if kind == "leakage" and mode not in (None, "pump"):
        raise ExperimentError("the leakage identification is of the pump drive (5.1.1) "
                              "(allowed: --mode pump)")
    if kind in ("leakage", "friction") and mode is None:
        mode = "pump"
    d = DEFAULTS[kind]
    runs: list[RunSpec] = []

    def add(name: str, analysis: str, bag: str, options: dict[str, Any]) -> None:
        runs.append(RunSpec(name, analysis, bag, options, params_yaml))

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
    elif kind == "friction":
        add("friction", "friction", "bag",
            _options(mode, "friction", duration or d["duration"], law="proportional",  # type: ignore[arg-type]
                     proportional_gain=d["proportional_gain"], amplitude=amplitude,
                     p_sum=p_sum, **common))
    else:  # compare
        chirp = duration or d["duration"]
        for m in ("pump", "valve"):
            add(f"{m}_step", "step", f"bag_{m}_step",
                _options(m, "step", step_duration or d["step_duration"],
                         bandwidth=d["step_bandwidth"],
                         p_sum=p_sum, **common))
            add(f"{m}_closedloop", "closedloop", f"bag_{m}_closedloop",
                _options(m, "chirp", chirp, bandwidth=bandwidth or d["bandwidth"], p_sum=p_sum,
                         **common))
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
    if duration is not None:
        settings["duration_s"] = duration
    if kind in ("step", "closedloop", "openloop", "leakage", "friction") and duration is None:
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
                   progress: Progress | None = None, executor: str = "events") -> ExperimentPlan:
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
        result = launch(config, clock=clock, source=source, record=out / spec.bag,
                        workdir=out / LOG_DIR / spec.name, executor=executor)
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


# --------------------------------------------------------------------------- analysis
def load_run(bag: str | Path) -> tuple[dict[str, Any], dict[str, dict[str, str]]]:
    """The records of a bag and the last diagnostics of each node (``{name: {key: value}}``)."""
    from hydro_experiments.bag import BagReader
    from hydro_experiments.records import records_from_bag
    from hydro_msgs_py.interface import DIAGNOSTICS

    records = records_from_bag(bag)
    diagnostics: dict[str, dict[str, str]] = {}
    with BagReader(bag) as reader:
        if any(c.topic == DIAGNOSTICS for c in reader.connections):
            for message in reader.messages(topics=[DIAGNOSTICS]):
                for status in reader.deserialize(message).status:
                    diagnostics[status.name] = {kv.key: kv.value for kv in status.values}
    return records, diagnostics


def _clean_output(out: Path) -> None:
    old = out / METRICS_FILE
    if old.is_file():
        try:
            names = json.loads(old.read_text(encoding="utf-8")).get("figures", [])
        except (OSError, json.JSONDecodeError):
            names = []
        for name in names:
            p = out / Path(str(name)).name
            if p.suffix == ".png" and p.is_file():
                p.unlink()


def _analyse(plan: ExperimentPlan, bags: dict[str, Path], out: Path,
             progress: Progress | None) -> Analysis:
    say = progress or (lambda _line: None)
    out.mkdir(parents=True, exist_ok=True)
    _clean_output(out)
    results = []
    for spec in plan.runs:
        say(f"analyse {spec.name}: {bags[spec.name]}")
        records, diagnostics = load_run(bags[spec.name])
        results.append(analyse_run(spec, records, diagnostics=diagnostics))
    summary = summarise(plan.kind, results)
    single = len(plan.runs) == 1
    per_run: dict[str, list[FigureInfo]] = {}
    for res in results:
        per_run[res.spec.name] = run_figures(res, out, prefix="" if single else
                                             f"{res.spec.name}_")
    exp_figs = experiment_figures(plan.kind, results, summary, out)
    figures = [f.file for f in exp_figs] + [f.file for fs in per_run.values() for f in fs]
    settings = {k: v for k, v in plan.settings.items() if k not in ("clock",)}
    metrics = clean_json({"format": "hydro-metrics/1", "experiment": plan.kind,
                          "settings": settings, **summary,
                          "runs": {r.spec.name: r.metrics for r in results},
                          "figures": figures})
    metrics_file = out / METRICS_FILE
    metrics_file.write_text(json.dumps(metrics, indent=1) + "\n", encoding="utf-8")
    report = write_report(out / REPORT_FILE, plan=plan, results=results, summary=summary,
                          run_figures=per_run, experiment_figures=exp_figs)
    say(f"wrote {metrics_file}, {report} and {len(figures)} figures")
    return Analysis(metrics=metrics, results=results, figures=figures, report=report,
                    metrics_file=metrics_file)


def analyse_directory(directory: str | Path, *, out: str | Path | None = None,
                      progress: Progress | None = None) -> Analysis:
    """Analyse the experiment recorded in ``directory`` (its ``run.json`` and bags); the
    metrics, figures and report go to ``out`` (default: ``directory``)."""
    directory = Path(directory)
    plan = read_plan(directory)
    bags = {r.name: directory / r.bag for r in plan.runs}
    return _analyse(plan, bags, Path(out) if out is not None else directory, progress)


def analyse_path(path: str | Path, out: str | Path, *, kind: str | None = None,
                 params: str | None = None, bandwidth: float | None = None,
                 progress: Progress | None = None) -> Analysis:
    """``hydro analyze``: an experiment directory, one of its bags, or a foreign bag.

    * a directory with ``run.json``: the whole experiment (:func:`analyse_directory`);
    * a bag whose parent has ``run.json`` listing it: that run, as recorded (a
      single-run experiment's bag gives the experiment's metrics);
    * any other bag: the run is inferred (:func:`~hydro_experiments.runspec.infer_run_spec`;
      ``kind``, ``params``, ``bandwidth`` override what is inferred).
    """
    path = Path(path)
    out = Path(out)
    if (path / RUN_FILE).is_file():
        if kind or params or bandwidth:
            raise ExperimentError("--kind, --params and --bandwidth apply to bags without "
                                  "run.json; this is an experiment directory")
        return analyse_directory(path, out=out, progress=progress)
    if not (path / "metadata.yaml").is_file() and not any(path.glob("*.mcap")):
        raise ExperimentError(f"{str(path)!r} is neither an experiment directory (run.json) "
                              f"nor a bag (metadata.yaml)")
    parent = path.parent
    if (parent / RUN_FILE).is_file() and not (kind or params or bandwidth):
        try:
            plan = read_plan(parent).only(path.name)
        except ExperimentError:
            plan = None
        if plan is not None:
            return _analyse(plan, {plan.runs[0].name: path}, out, progress)
    records, diagnostics = load_run(path)
    rig: RigParams = load_params(params)
    spec = infer_run_spec(records, bag=path.name, diagnostics=diagnostics, params=rig,
                          kind=kind, bandwidth=bandwidth)
    plan = ExperimentPlan(kind=EXPERIMENT_OF_ANALYSIS[spec.analysis],
                          settings={"experiment": EXPERIMENT_OF_ANALYSIS[spec.analysis],
                                    "mode": spec.mode, "source": records["meta"].get("source"),
                                    "params": params or "defaults", "bag": str(path),
                                    "notes": [f"Run inferred from the bag: "
                                              f"{', '.join(spec.inferred)}."]},
                          runs=(spec,))
    try:
        return _analyse(plan, {spec.name: path}, out, progress)
    except HydroError as err:
        raise ExperimentError(f"{err} (inferred: {spec.analysis} run of the {spec.mode} "
                              f"drive; --kind, --params or --bandwidth may help)") from None
