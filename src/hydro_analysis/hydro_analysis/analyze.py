"""Analysis of recorded runs: an experiment directory, one of its bags, or any bag.

:func:`~hydro_analysis.analyze.analyse_directory` reads an experiment's bags back (its ``run.json``) and writes
``metrics.json``, the PNG figures and ``report.html``; :func:`analyse_path` is ``hydro
analyze``: the same for an experiment, one of its bags, or a foreign bag whose run is
inferred from its records. No ROS: a rig's bag is analysed on any machine.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_analysis.evaluate import RunResult, analyse_run, clean_json, summarise
from hydro_analysis.report import experiment_figures, run_figures, write_report
from hydro_analysis.report.figures import FigureInfo
from hydro_analysis.runspec import (
    EXPERIMENT_OF_ANALYSIS,
    RUN_FILE,
    ExperimentError,
    ExperimentPlan,
    infer_run_spec,
    read_plan,
)
from hydro_msgs_py.errors import HydroError
from hydro_plant.params import RigParams, load_params

__all__ = ["Analysis", "analyse_directory", "analyse_path", "load_run", "summary_lines",
           "METRICS_FILE", "REPORT_FILE"]

METRICS_FILE = "metrics.json"
REPORT_FILE = "report.html"
Progress = Callable[[str], None]


@dataclass
class Analysis:
    """What an analysis wrote."""

    metrics: dict[str, Any]
    results: list[RunResult]
    figures: list[str]
    report: Path
    metrics_file: Path


def load_run(bag: str | Path) -> tuple[dict[str, Any], dict[str, dict[str, str]]]:
    """The records of a bag and the last diagnostics of each node (``{name: {key: value}}``)."""
    from hydro_analysis.records import records_from_bag
    from hydro_bag import BagReader
    from hydro_msgs_py.topics import DIAGNOSTICS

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
    * any other bag: the run is inferred (:func:`~hydro_analysis.runspec.infer_run_spec`;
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


def summary_lines(metrics: dict) -> list[str]:  # type: ignore[type-arg]
    """The headline results of an experiment's metrics, one line each."""
    kind = metrics["experiment"]

    def ms(v: float | None) -> str:
        return "-" if v is None else f"{1e3 * v:.1f} ms"

    def num(v: float | None, fmt: str = ".3g") -> str:
        return "-" if v is None else format(v, fmt)

    if kind == "compare":
        lines = []
        for mode in ("pump", "valve"):
            m = metrics[mode]
            s, e = m["step"], m["energy"]
            lines.append(f"{mode}: -3 dB bandwidth {num(m['bandwidth_hz'])} Hz, time constant "
                         f"{ms(s['time_constant_s'])}, overshoot {num(s['overshoot_pct'])} %, "
                         f"steady-state error {num(1e3 * s['steady_state_error_m'])} mm, "
                         f"input energy {num(e['input_j'], '.4g')} J, efficiency "
                         f"{num(100 * (e['efficiency'] or 0))} %")
        lines.append(f"constant-pressure valve circuit maximum (2.10): "
                     f"{100 * metrics['cp_valve_limit']['max_efficiency']:.1f} %")
        for mode, entry in (metrics.get("plant_options") or {}).items():
            for label in ("plain", "with_options"):
                e = entry[label]
                sse = e["steady_state_error_m"]
                lines.append(f"{mode} {label.replace('_', ' ')}: -3 dB bandwidth "
                             f"{num(e['bandwidth_hz'])} Hz, phase at 5 Hz "
                             f"{num(e['phase_at_5hz_deg'])} deg, steady-state error "
                             f"{'-' if sse is None else format(1e3 * sse, '.3g')} mm")
        return lines
    if kind == "step":
        return [f"time constant {ms(metrics['time_constant_s'])} (design "
                f"{ms(metrics['design_time_constant_s'])}), overshoot "
                f"{num(metrics['overshoot_pct'])} %, steady-state error "
                f"{num(1e3 * metrics['steady_state_error_m'])} mm"]
    if kind == "closedloop":
        return [f"-3 dB bandwidth {num(metrics['bandwidth_hz'])} Hz (H1 "
                f"{num(metrics['bandwidth_h1_hz'])}, model {num(metrics['model_bandwidth_hz'])}, "
                f"design {num(metrics['design_bandwidth_hz'])} Hz)"]
    if kind == "openloop":
        return [f"low-frequency slope {num(metrics['low_frequency_slope_db_per_decade'])} dB/dec,"
                f" closest model {metrics['closest_model']}"]
    if kind == "leakage":
        return [f"C_i = {num(metrics['c_i'], '.4g')}, C_e = {num(metrics['c_e'], '.4g')} "
                f"mm^3/(s MPa) (flow balance; speed ratio "
                f"{num(metrics['methods']['speed_ratio']['c_i'], '.4g')} / "
                f"{num(metrics['methods']['speed_ratio']['c_e'], '.4g')})"]
    if kind == "identify":
        return [f"{k} = {num(v['final'], '.4g')} +- {num(v['std'], '.2g')} {v['unit']}"
                + (f" (truth {num(v['truth'], '.4g')}, converged "
                   f"{num(v['converged_s'], '.3g')} s)" if "truth" in v else "")
                for k, v in metrics["identified"].items()]
    if kind == "friction":
        return [f"b = {num(metrics['b'], '.4g')} N s/mm, Coulomb "
                f"{num(metrics['coulomb_extension_N'], '.4g')} / "
                f"{num(metrics['coulomb_retraction_N'], '.4g')} N"]
    return []

