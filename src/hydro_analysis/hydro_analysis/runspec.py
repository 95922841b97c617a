"""What an experiment ran: the runs, their options and rig parameters, as ``run.json``.

An experiment (``hydro experiment``) writes one ``run.json`` next to its bags::

    {"format": "hydro-experiment/1", "experiment": "compare",
     "settings": {...what the user asked for...},
     "runs": [{"name": "pump_step", "analysis": "step", "bag": "bag_pump_step",
               "options": {...run_config keyword arguments...},
               "params_yaml": "...the rig parameters...", "inferred": [],
               "launch": {...wall time, plant statistics...}}, ...]}

so that ``hydro analyze`` can rebuild every run's :class:`~hydro_analysis.runconfig.RunConfig`
(and with it the design, the model curves and the expected signal) from the bag's
directory alone. A bag without ``run.json`` (a rig's, or one from ``hydro launch``) gets
a spec *inferred* from its records by :func:`infer_run_spec`: the mode from its topics,
the kind from its reference (a drive voltage: open loop; constant: hold; a square
wave of a few levels: step; else a sweep — the friction sweep when the recorded
controller gains are proportional), the sweep band from the reference's zero
crossings, the bandwidth from the slowest pole of the recorded gains.

Pure: no ROS, no bag reading (the records and diagnostics come in as arguments).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hydro_analysis.runconfig import RunConfig, run_config
from hydro_msgs_py.errors import HydroError
from hydro_plant.params import RigParams, params_from_dict, params_to_yaml

__all__ = ["ANALYSES", "EXPERIMENTS", "EXPERIMENT_OF_ANALYSIS", "FORMAT", "ExperimentError",
           "RunSpec", "ExperimentPlan", "read_plan", "write_plan", "infer_run_spec",
           "parse_gains", "OPTIONS_TAG"]

FORMAT = "hydro-experiment/1"
ANALYSES = ("step", "closedloop", "openloop", "hold", "friction", "identify")
EXPERIMENTS = ("step", "closedloop", "openloop", "leakage", "friction", "compare", "identify")
EXPERIMENT_OF_ANALYSIS = {"step": "step", "closedloop": "closedloop", "openloop": "openloop",
                          "hold": "leakage", "friction": "friction", "identify": "identify"}
RUN_FILE = "run.json"
OPTIONS_TAG = "_options"  # compare: the runs on the rig with --plant-option (pump_options_step)
# thesis defaults for a foreign bag whose controller gains were not recorded
DEFAULT_BANDWIDTH = {"step": 2.0, "hold": 2.0, "closedloop": 5.0, "friction": 5.0,
                     "openloop": 5.0, "identify": 2.0}
_OPTION_KEYS = ("mode", "reference", "duration", "amplitude", "offset", "frequency", "f0", "f1",
                "bandwidth", "p_sum", "supply_pressure", "seed", "dead_band", "law",
                "proportional_gain", "design", "changes")


class ExperimentError(HydroError):
    """An experiment cannot be planned, run or analysed as asked."""


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment.

    Attributes
    ----------
    name : str
        Run name (``step``, ``pump_closedloop``, ``p12MPa``...); prefixes its figures.
    analysis : str
        One of ``ANALYSES``.
    bag : str
        The bag directory, relative to the experiment directory.
    options : dict
        Keyword arguments of :func:`~hydro_analysis.runconfig.run_config` (JSON
        values; SI signal options), without ``params``.
    params_yaml : str
        The rig parameters of the run (YAML of :func:`~hydro_plant.params.params_to_yaml`).
    inferred : tuple of str
        What was inferred from a foreign bag (empty for an experiment's own runs).
    """

    name: str
    analysis: str
    bag: str
    options: dict[str, Any]
    params_yaml: str
    inferred: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.analysis not in ANALYSES:
            raise ExperimentError(f"run {self.name!r}: analysis = {self.analysis!r} is not "
                                  f"allowed (allowed: {', '.join(ANALYSES)})")
        unknown = sorted(set(self.options) - set(_OPTION_KEYS))
        if unknown:
            raise ExperimentError(f"run {self.name!r}: unknown option(s) {', '.join(unknown)} "
                                  f"(allowed: {', '.join(_OPTION_KEYS)})")

    @property
    def params(self) -> RigParams:
        """The rig parameters."""
        return params_from_dict(yaml.safe_load(self.params_yaml) or None,
                                source=f"run {self.name!r} parameters")

    def config(self) -> RunConfig:
        """The run's configuration (the one the graph ran)."""
        return run_config(**self.options, params=self.params)

    @property
    def mode(self) -> str:
        return str(self.options["mode"])

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "analysis": self.analysis, "bag": self.bag,
                "options": dict(self.options), "params_yaml": self.params_yaml,
                "inferred": list(self.inferred)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunSpec:
        try:
            return cls(name=str(d["name"]), analysis=str(d["analysis"]), bag=str(d["bag"]),
                       options=dict(d["options"]), params_yaml=str(d["params_yaml"]),
                       inferred=tuple(d.get("inferred", ())))
        except KeyError as err:
            raise ExperimentError(f"a run in {RUN_FILE} lacks the key {err.args[0]!r}") from None


@dataclass(frozen=True)
class ExperimentPlan:
    """An experiment: its kind, settings and runs.

    Attributes
    ----------
    kind : str
        One of ``EXPERIMENTS``.
    settings : dict
        What the user asked for (mode, source, bandwidth, durations, parameter file,
        seed, notes) — shown in the report, not used by the analysis.
    runs : tuple of RunSpec
    launch : dict
        Per run name: what the launch reported (wall time, plant statistics); not
        part of the metrics (a re-analysis has the same metrics without it).
    """

    kind: str
    settings: dict[str, Any]
    runs: tuple[RunSpec, ...]
    launch: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EXPERIMENTS:
            raise ExperimentError(f"experiment = {self.kind!r} is not allowed "
                                  f"(allowed: {', '.join(EXPERIMENTS)})")
        if not self.runs:
            raise ExperimentError(f"experiment {self.kind!r} has no runs")
        names = [r.name for r in self.runs]
        if len(set(names)) != len(names):
            raise ExperimentError(f"run names must be unique, got {names}")

    def only(self, bag: str) -> ExperimentPlan:
        """The plan of the one run recorded in ``bag`` (its own experiment kind)."""
        for run in self.runs:
            if run.bag == bag:
                if len(self.runs) == 1:
                    return self
                return ExperimentPlan(EXPERIMENT_OF_ANALYSIS[run.analysis],
                                      {**self.settings, "part_of": self.kind}, (run,),
                                      {k: v for k, v in self.launch.items() if k == run.name})
        raise ExperimentError(f"bag {bag!r} is not a run of this experiment "
                              f"(runs: {', '.join(r.bag for r in self.runs)})")

    def to_dict(self) -> dict[str, Any]:
        runs = []
        for r in self.runs:
            d = r.to_dict()
            if r.name in self.launch:
                d["launch"] = self.launch[r.name]
            runs.append(d)
        return {"format": FORMAT, "experiment": self.kind, "settings": self.settings,
                "runs": runs}

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = RUN_FILE) -> ExperimentPlan:
        if d.get("format") != FORMAT:
            raise ExperimentError(f"{source}: format = {d.get('format')!r} is not supported "
                                  f"(allowed: {FORMAT})")
        runs = tuple(RunSpec.from_dict(r) for r in d.get("runs", ()))
        launch = {r["name"]: r["launch"] for r in d.get("runs", ()) if "launch" in r}
        return cls(kind=str(d.get("experiment")), settings=dict(d.get("settings", {})),
                   runs=runs, launch=launch)


def write_plan(plan: ExperimentPlan, directory: str | Path) -> Path:
    """Write ``run.json`` into ``directory``."""
    path = Path(directory) / RUN_FILE
    path.write_text(json.dumps(plan.to_dict(), indent=1, default=_json_default) + "\n",
                    encoding="utf-8")
    return path


def read_plan(directory: str | Path) -> ExperimentPlan:
    """Read ``run.json`` from ``directory``."""
    path = Path(directory) / RUN_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ExperimentError(f"cannot read {str(path)!r}: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise ExperimentError(f"{str(path)!r} is not valid JSON: {err}") from None
    return ExperimentPlan.from_dict(data, source=str(path))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, complex):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


# --------------------------------------------------------------------------- inference
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def parse_gains(text: str | None) -> dict[str, list[float]]:
    """The controller's gains from its diagnostics string.

    ``"[0.2404, -0.0601, 1.6191]"`` (pump) gives ``{"pump": [...]}``;
    ``"ext [...], ret [...]"`` (valve) gives ``{"extension": [...], "retraction": [...]}``;
    anything else ``{}``.
    """
    if not text:
        return {}
    if "ext" in text and "ret" in text:
        ext, _, ret = text.partition("ret")
        k_ext = [float(v) for v in _NUMBER.findall(ext)]
        k_ret = [float(v) for v in _NUMBER.findall(ret)]
        if len(k_ext) == 3 and len(k_ret) == 3:
            return {"extension": k_ext, "retraction": k_ret}
        return {}
    k = [float(v) for v in _NUMBER.findall(text)]
    return {"pump": k} if len(k) == 3 else {}


def _zero_crossing_band(ref: np.ndarray, fs: float) -> tuple[float, float, float, float]:
    """(f_start, f_end, amplitude, offset) of a linear sweep: the frequencies of its
    periods (between upward crossings of the median), fitted by a straight line in time
    (:func:`numpy.polyfit`) and read at the record's start and end."""
    centred = ref - float(np.median(ref))
    up = np.flatnonzero((centred[:-1] < 0) & (centred[1:] >= 0))
    if up.size < 4:
        raise ExperimentError("the reference crosses its median fewer than 4 times; it is "
                              "not a sweep (give --kind)")
    periods = np.diff(up) / fs
    mid = 0.5 * (up[1:] + up[:-1]) / fs
    slope, intercept = np.polyfit(mid, 1.0 / periods, 1)
    end = ref.size / fs
    f_start = max(float(intercept), 0.01)
    f_end = max(float(intercept + slope * end), 0.01)
    high, low = float(np.max(ref)), float(np.min(ref))
    return f_start, f_end, 0.5 * (high - low), 0.5 * (high + low)


def _round(value: float, digits: int = 2) -> float:
    if value == 0 or not math.isfinite(value):
        return value
    return float(round(value, digits - 1 - int(math.floor(math.log10(abs(value))))))


def infer_run_spec(records: dict[str, Any], *, bag: str, diagnostics: dict[str, Any] | None = None,
                   params: RigParams | None = None, kind: str | None = None,
                   bandwidth: float | None = None) -> RunSpec:
    """A spec for a bag recorded without ``run.json`` (see the module docstring).

    Parameters
    ----------
    records
        :func:`~hydro_analysis.records.records_from_bag` of the bag.
    bag
        The bag's directory name (relative to where the analysis looks for it).
    diagnostics
        ``{node status name: {key: value}}``, the last diagnostics of each node.
    params
        Rig parameters (default :class:`RigParams`).
    kind
        Force the analysis (one of ``ANALYSES``) instead of inferring it.
    bandwidth
        Force the design bandwidth [Hz] instead of inferring it from the gains.
    """
    from hydro_analysis.model_curves import LoopGains, dominant_bandwidth_hz
    from hydro_plant.linear import pump_state_space_3rd, valve_state_space_3rd

    params = params or RigParams()
    mode = str(records["meta"]["mode"])
    t = np.asarray(records["t"])
    fs = 1.0 / float(t[1] - t[0])
    duration = float(t[-1] - t[0] + 1.0 / fs)
    inferred: list[str] = ["mode"]
    drive = np.asarray(records["u_ref"], dtype=float)  # [V]
    open_loop = bool(np.any(np.isfinite(drive)))
    # the reference as published: the drive voltage [V], or the position [mm]
    ref_raw = drive if open_loop else np.asarray(records["x_ref"], dtype=float) * 1e3
    ref = ref_raw[np.isfinite(ref_raw)]
    if ref.size < 16:
        raise ExperimentError(f"bag {bag!r} has {ref.size} reference samples; a recorded "
                              f"/hydro/reference is needed")
    gains = parse_gains((diagnostics or {}).get("hydro/controller", {}).get("gains"))
    proportional = bool(gains) and all(abs(k[1]) < 1e-9 and abs(k[2]) < 1e-9
                                       for k in gains.values())
    options: dict[str, Any] = {"mode": mode, "duration": duration}
    if kind is None:
        inferred.append("kind")
        if open_loop:
            kind = "openloop"
        elif np.ptp(ref) < 1e-3:  # [mm]
            kind = "hold"
        elif np.unique(np.round(ref, 3)).size <= 4:
            kind = "step"
        else:
            kind = "friction" if proportional else "closedloop"
    if kind not in ANALYSES:
        raise ExperimentError(f"kind = {kind!r} is not allowed (allowed: {', '.join(ANALYSES)})")
    scale = 1.0 if kind == "openloop" else 1e-3  # reference mm -> m options (V stays V)
    if kind == "openloop":
        options["reference"] = "openloop"
    elif kind == "hold":
        options.update(reference="hold", offset=_round(float(np.mean(ref)) * scale, 4))
    elif kind == "step":
        levels = np.unique(np.round(ref, 3))
        high, low = float(levels.max()), float(levels.min())
        jumps = np.flatnonzero(np.abs(np.diff(ref)) > 0.25 * (high - low)) + 1
        half = float(np.median(np.diff(jumps))) / fs if jumps.size > 1 else duration
        options.update(reference="step", amplitude=(high - low) / 2 * scale,
                       offset=(high + low) / 2 * scale, frequency=_round(1.0 / (2 * half), 3))
    if kind in ("openloop", "closedloop", "friction"):
        f_a, f_b, amplitude, offset = _zero_crossing_band(ref, fs)
        options.update(reference="openloop" if kind == "openloop" else
                       ("friction" if kind == "friction" else "chirp"),
                       f0=_round(f_a, 2), f1=_round(f_b, 2),
                       amplitude=_round(amplitude, 3) * scale, offset=_round(offset, 3) * scale)
        inferred.append("sweep band")
    if kind == "friction":
        options["law"] = "proportional"
        options["proportional_gain"] = float(next(iter(gains.values()))[0]) if gains else 1.0
    p = {k: np.asarray(records[k]) for k in ("p_a_meas", "p_b_meas", "p_s_meas") if k in records}
    if mode == "pump" and "p_a_meas" in p:
        p_sum = float(np.nanmean(p["p_a_meas"] + p["p_b_meas"])) / 1e6
        options["p_sum"] = min(max(round(p_sum, 1), 0.0), 40.0)
        inferred.append("p_sum")
    if mode == "valve" and "p_s_meas" in p and np.any(np.isfinite(p["p_s_meas"])):
        options["supply_pressure"] = min(max(round(float(np.nanmean(p["p_s_meas"])) / 1e6, 1),
                                             0.1), 35.0)
        inferred.append("supply_pressure")
    if kind != "openloop":
        if bandwidth is None and gains and not proportional:
            key = "pump" if mode == "pump" else "extension"
            K = np.asarray(gains[key]).reshape(1, 3)
            if mode == "pump":
                A, B = pump_state_space_3rd(params)
            else:
                A, B = valve_state_space_3rd(params, options.get("supply_pressure", 8.3), 0.1,
                                             "extension")
            bandwidth = dominant_bandwidth_hz(LoopGains(A, B, {key: K}))
            # the diagnostics print 4 decimals: snap to 0.1 Hz when that is within 1 %
            snapped = round(bandwidth, 1)
            bandwidth = snapped if abs(bandwidth - snapped) < 0.01 * bandwidth else \
                _round(bandwidth, 3)
            inferred.append("bandwidth (from the recorded gains)")
        elif bandwidth is None:
            bandwidth = DEFAULT_BANDWIDTH[kind]
            inferred.append("bandwidth (thesis default; no gains recorded)")
        options["bandwidth"] = float(bandwidth)
    return RunSpec(name=kind, analysis=kind, bag=bag, options=options,
                   params_yaml=params_to_yaml(params), inferred=tuple(inferred))
