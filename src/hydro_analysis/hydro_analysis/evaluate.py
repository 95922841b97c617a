"""Engineering results of an experiment's runs: records in, metrics (JSON) and plot data out.

One function per kind of run (:data:`~hydro_analysis.runspec.ANALYSES`), each
calling :mod:`hydro_analysis` on the records the way chapter 5 evaluates
its tests, and one summary per experiment (:func:`summarise`):

* ``step`` (5.2, 5.3): edge metrics (63.2 % time constant against ``T = 1/(2 pi f)``
  (5.9), rise and settling time, overshoot, steady-state error) of the measured position
  — smoothed by a zero-phase low-pass, so that the noise's peaks do not count as
  overshoot — and the same of the filtered position, the linear model's trace and, in
  simulation, the truth; rising (extension) and falling edges apart.
* ``closedloop`` (5.4.3, 5.4.5): the FFT ratio of Appendix C and the H1 estimate (with
  coherence) of measured position over reference, the -3 dB bandwidth read against
  0 dB as 5.4.3 reads it, the model (4.24)/(4.45); the filter error of 4.5.5.1 (measured
  minus filtered, over the run and in the detail windows of Figures 5-18/5-19) and,
  in simulation, the errors against the truth.
* ``openloop`` (5.4.2, 5.4.4): position per drive voltage. Appendix C's ratio is taken
  of the position's rate ``dx/dt`` and divided by ``j 2 pi f``: the integrator's drift
  (Figure 5-16) has a ``1/f`` spectrum that would otherwise swamp the low bins, where
  the decaying sweep leaves little input. Against (3.56)/(3.111) times ``1/s``.
* ``hold`` (5.1.1): the settled chamber pressures and pump speeds of the closed loop
  holding the cylinder at rest — one operating point of the leakage identification.
* ``friction`` (5.1.2): (5.7) on the measured pressures (10-sample means) and the
  estimated velocity, 40 velocity bins, viscous ``b`` from the bins above 20 mm/s;
  in simulation the same on the true pressures, which measures what the pressure
  transducers' resolution (0.4 MPa, section 3.1: 785 N of load force on A_A) costs.
  Several sweeps (at dithered pressure sums) are pooled in the experiment's summary.
* ``identify`` (6.3, beyond the thesis): the augmented-state UKF of
  :mod:`hydro_estimator.identify` over the recorded measurements and commands, from the
  thesis' parameter values; per parameter the final estimate, its standard deviation
  and, in simulation, the truth and the time after which the estimate stays within 5 %
  of it (``converged_s``); the position filter error of the identifier next to the
  plain filter's.

Every run also gets its energy (2.1; pump: net pump energy, motoring negative; valve:
supply input with relief and metering losses) and a data-quality record (dropped
samples per topic from the records' stamp reports, saturated commands).

Signals: a simulated run (truth present) uses the truth for energies; a rig's run the
measured pressures, speeds and the estimated velocity. Records are SI; metrics are SI
(m, s, Pa, J, W) except where the thesis' unit is the point (leakage mm^3/(s MPa),
friction N and N s/mm, pressures in MPa where marked ``_MPa``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, signal

import hydro_analysis as an
import hydro_estimator.identify as ident
from hydro_analysis import model_curves
from hydro_analysis.runconfig import RunConfig
from hydro_analysis.runspec import OPTIONS_TAG, ExperimentError, RunSpec
from hydro_msgs_py.units import M_PER_MM, MM_PER_M, MPA_PER_PA, TWO_PI, rev_s_to_rad_s
from hydro_plant.errors import HydroError
from hydro_plant.linear import pump_analysis, valve_characteristics
from hydro_plant.params import RigParams

__all__ = ["RunResult", "analyse_run", "summarise", "clean_json", "SMOOTHING_HZ"]

Array = NDArray[np.float64]
SMOOTHING_HZ = 50.0  # zero-phase low-pass of the measured position for step metrics (min)
HOLD_SETTLE_FRACTION = 0.5  # hold runs: the last half is the settled window


@dataclass
class RunResult:
    """One analysed run.

    Attributes
    ----------
    spec : RunSpec
    config : RunConfig
    records : dict
        The run's SI records as analysed (trimmed to the run's length, a known reference
        restored where samples were dropped; other gaps are NaN).
    metrics : dict
        JSON-ready results.
    data : dict
        Arrays and analysis objects the figures need.
    """

    spec: RunSpec
    config: RunConfig
    records: dict[str, Any]
    metrics: dict[str, Any] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- helpers
def clean_json(value: Any) -> Any:
    """``value`` with numpy scalars/arrays as Python numbers/lists, NaN/inf as None."""
    if isinstance(value, dict):
        return {str(k): clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean_json(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def _fill(a: Any) -> Array | None:
    """A record with its NaN gaps filled by linear interpolation; None if it has no data."""
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    good = np.isfinite(a)
    if not np.any(good):
        return None
    if np.all(good):
        return a
    idx = np.arange(a.size)
    return np.interp(idx, idx[good], a[good])


class _Signals:
    """The records of a run with gaps filled; the truth if simulated, else measurements."""

    def __init__(self, records: dict[str, Any]) -> None:
        self.raw = records
        self.t = np.asarray(records["t"], dtype=float)
        self.fs = 1.0 / float(self.t[1] - self.t[0])
        self._cache: dict[str, Array | None] = {}
        self.truth = self.get("x") is not None and self.get("p_a") is not None

    def get(self, key: str) -> Array | None:
        if key not in self._cache:
            self._cache[key] = _fill(self.raw.get(key))
        return self._cache[key]

    def valid(self, *keys: str) -> NDArray[np.bool_]:
        """Samples at which all ``keys`` were recorded (not gap-filled)."""
        ok = np.ones(self.t.size, dtype=bool)
        for k in keys:
            a = self.raw.get(k)
            if a is not None:
                ok &= np.isfinite(np.asarray(a, dtype=float))
        return ok

    def need(self, key: str) -> Array:
        a = self.get(key)
        if a is None:
            raise ExperimentError(f"the records have no {key!r} samples (the analysis needs "
                                  f"them)")
        return a


def _smooth(x: Array, fs: float, cutoff_hz: float) -> Array:
    """Zero-phase 4th-order Butterworth low-pass (:func:`scipy.signal.sosfiltfilt`)."""
    cutoff = min(cutoff_hz, 0.45 * fs)
    sos = signal.butter(4, cutoff, fs=fs, output="sos")
    return np.asarray(signal.sosfiltfilt(sos, x))


def _stats(e: an.ErrorStatistics, scale: float = 1.0) -> dict[str, float]:
    return {"mean": e.mean * scale, "std": e.std * scale, "rms": e.rms * scale,
            "max_abs": e.max_abs * scale}


def _summary(s: an.StepSummary) -> dict[str, Any]:
    return {"edges": s.count, "time_constant_s": s.time_constant_s,
            "rise_time_s": s.rise_time_s, "settling_time_s": s.settling_time_s,
            "overshoot_pct": s.overshoot_percent, "max_overshoot_pct": s.max_overshoot_percent,
            "steady_state_error_m": s.steady_state_error,
            "max_abs_steady_state_error_m": s.max_abs_steady_state_error}


def _band(config: RunConfig) -> tuple[float, float]:
    ref = config.reference
    return min(ref.f0, ref.f1), max(ref.f0, ref.f1)


def _try(fn: Any, *args: Any, **kw: Any) -> tuple[Any, str | None]:
    """``(fn(...), None)``, or ``(None, reason)`` when the analysis cannot be made."""
    try:
        return fn(*args, **kw), None
    except HydroError as err:
        return None, str(err)


# --------------------------------------------------------------------------- common parts
def _missing_within(report: dict[str, Any], first_ns: int, samples: int) -> int:
    """Missing samples of a topic's stamp report within the analysed ``samples`` from
    ``first_ns`` (a bag may hold a few samples of some topics past the run's end)."""
    period = int(report.get("period_ns") or 1_000_000)
    end = first_ns + samples * period
    gaps = report.get("gaps") or []
    if len(gaps) < int(report.get("n_gaps", len(gaps))):
        return int(report.get("missing", 0))  # gaps list truncated: all of them
    return int(sum(max(0, min(start + n * period, end) - max(start, first_ns)) // period
                   for start, n in gaps))


def _data_quality(sig: _Signals, config: RunConfig, diagnostics: dict[str, Any]) -> dict[str, Any]:
    meta = sig.raw.get("meta", {})
    stamps = meta.get("stamps", {}) or {}
    first_ns = int(meta.get("first_stamp_ns", 0) or 0)
    dropped = {t: _missing_within(r, first_ns, sig.t.size) for t, r in stamps.items()}
    params = config.params
    u = sig.raw.get("u")
    saturated = None
    if config.mode == "pump":
        n1, n2 = sig.get("n1_cmd"), sig.get("n2_cmd")
        if n1 is not None and n2 is not None:
            limit = rev_s_to_rad_s(params.pump_circuit.max_speed_rev_s) * (1 - 1e-6)
            saturated = int(np.count_nonzero(np.maximum(np.abs(n1), np.abs(n2)) >= limit))
    elif u is not None:
        limit = params.valve_circuit.max_command_V * (1 - 1e-6)
        saturated = int(np.count_nonzero(np.abs(_fill(u)) >= limit))  # type: ignore[arg-type]
    controller = diagnostics.get("hydro/controller", {})
    estimator = diagnostics.get("hydro/estimator", {})

    def count(d: dict[str, Any], key: str) -> int | None:
        try:
            return int(float(d[key]))
        except (KeyError, ValueError, TypeError):
            return None

    return {
        "samples": int(sig.t.size),
        "dropped_samples": int(sum(dropped.values())) if stamps else None,
        "max_dropped_per_topic": int(max(dropped.values())) if dropped else None,
        "dropped_by_topic": {t: n for t, n in dropped.items() if n},
        "duplicates": int(sum(int(r.get("duplicates", 0)) for r in stamps.values())),
        "out_of_order": int(sum(int(r.get("out_of_order", 0)) for r in stamps.values())),
        "saturated_samples": saturated,
        "controller_saturated": count(controller, "saturated"),
        "controller_gain_switches": count(controller, "gain_switches"),
        "reference_clamped": count(controller, "reference_clamped"),
        "estimator_skipped_updates": count(estimator, "skipped_updates"),
        "estimator_covariance_resets": count(estimator, "covariance_resets"),
    }


# the rig's counterpart of each truth channel the energies use: measured, or (velocity)
# estimated
_RIG_SIGNAL = {"p_a": "p_a_meas", "p_b": "p_b_meas", "v": "v_hat", "x": "x_meas",
               "n1": "n1_meas", "n2": "n2_meas", "spool": "spool_meas", "p_s": "p_s_meas"}


def _energy(sig: _Signals, config: RunConfig) -> tuple[dict[str, Any], Any]:
    """Energies of the run: from the truth in simulation, else from the measurements and
    the estimated velocity (:data:`_RIG_SIGNAL`)."""
    params, fs = config.params, sig.fs
    used = "truth" if sig.truth else "measured"

    def chan(truth: str) -> Array:
        return sig.need(truth if sig.truth else _RIG_SIGNAL[truth])

    pa, pb, v, x = chan("p_a"), chan("p_b"), chan("v"), chan("x")
    duration = sig.t.size / fs
    if config.mode == "pump":
        n1, n2 = chan("n1"), chan("n2")
        e = an.pump_energy(pa, pb, n1, n2, v, params=params, fs=fs, position=x)
        out = {"signals": used,
               "input_j": e.energy_J, "positive_input_j": e.positive_energy_J,
               "pump_1_j": e.energy_1_J, "pump_2_j": e.energy_2_J,
               "motoring_j": e.energy_J - e.positive_energy_J,
               "load_j": e.load_energy_J, "useful_j": e.useful_energy_J,
               "leakage_loss_j": e.leakage_loss_J, "storage_j": e.storage_J,
               "efficiency": e.useful_energy_J / e.energy_J if e.energy_J > 0 else None,
               "efficiency_pumping_only": e.efficiency,
               "mean_input_power_w": e.energy_J / duration,
               "balance_residual_j": e.balance_residual_J}
        return out, e
    spool, ps = chan("spool"), chan("p_s")
    limit = params.valve_circuit.max_command_V
    # an LVDT reading may be a little beyond the range; the opening is not
    ve = an.valve_energy(np.clip(spool, -limit, limit), pa, pb, ps, v, params=params, fs=fs,
                         position=x)
    cp = an.constant_pressure_valve_limit()
    out = {"signals": used,
           "input_j": ve.input_energy_J, "relief_loss_j": ve.relief_loss_J,
           "metering_loss_j": ve.metering_loss_J, "load_j": ve.load_energy_J,
           "useful_j": ve.useful_energy_J, "storage_j": ve.storage_J,
           "efficiency": ve.efficiency,
           "relief_fraction": ve.relief_loss_J / ve.input_energy_J if ve.input_energy_J else None,
           "metering_fraction": (ve.metering_loss_J / ve.input_energy_J
                                 if ve.input_energy_J else None),
           "cp_max_efficiency": cp.power,
           "mean_input_power_w": ve.input_energy_J / duration,
           "balance_residual_j": ve.balance_residual_J}
    return out, ve


def _gains_metrics(config: RunConfig) -> dict[str, Any]:
    if config.open_loop:
        return {}
    g = model_curves.loop_gains(config)
    out: dict[str, Any] = {k: np.asarray(v).ravel() for k, v in g.K.items()}
    out["dominant_pole_hz"] = model_curves.dominant_bandwidth_hz(g)
    return out


def _model(sig: _Signals, config: RunConfig) -> dict[str, Array] | None:
    if config.open_loop:
        return None
    x_ref = sig.need("x_ref")
    x_hat = sig.get("x_hat")
    x0 = float(x_hat[0]) if x_hat is not None and sig.valid("x_hat")[0] else \
        float(np.mean(sig.need("x_meas")[:20]))
    p_static = config.params.static_load_pressure_MPa
    return model_curves.closed_loop_trace(model_curves.loop_gains(config), sig.t - sig.t[0],
                                          x_ref, x0, p_static)


def _load_pressure(sig: _Signals, params: RigParams, prefix: str) -> Array | None:
    pa, pb = sig.get(f"p_a{prefix}"), sig.get(f"p_b{prefix}")
    if pa is None or pb is None:
        return None
    return params.cylinder.gamma * pa - pb  # (3.21) [Pa]


# --------------------------------------------------------------------------- analyses
def _step(res: RunResult, sig: _Signals) -> None:
    config = res.config
    bw = config.law.bandwidth_hz
    x_ref = sig.need("x_ref")
    model = res.data["model"]
    cutoff = max(SMOOTHING_HZ, 10.0 * bw)
    smooth = _smooth(sig.need("x_meas"), sig.fs, cutoff)
    traces = {"measured": smooth, "filtered": sig.get("x_hat"), "model": model["x"]}
    if sig.truth:
        traces["truth"] = sig.need("x")
    n = _complete_edges(x_ref)  # a segment cut short by the end of the record is left out
    recorded = sig.valid("x_meas")
    by_signal = {}
    analyses = {}
    skipped = 0
    for name, y in traces.items():
        if y is None:
            continue
        full = an.step_response(x_ref[:n], y[:n], fs=sig.fs)
        analyses[name], skipped = _edges_with_data(full, recorded[:n], sig.fs)
        a = analyses[name]
        by_signal[name] = {**_summary(a.overall), "rising": _summary(a.rising),
                           "falling": _summary(a.falling)}
    head = analyses["measured"]
    T = 1.0 / (TWO_PI * bw)  # (5.9)
    res.metrics["step"] = {
        "signal": f"measured position, zero-phase {cutoff:g} Hz low-pass",
        "edges_skipped_for_dropped_samples": skipped,
        "design_bandwidth_hz": bw, "design_time_constant_s": T,
        **_summary(head.overall),
        "time_constant_ratio": head.overall.time_constant_s / T,
        "rising": _summary(head.rising), "falling": _summary(head.falling),
        "by_signal": by_signal,
        "edges": [{"time_s": e.time_s, "direction": e.direction,
                   "reference_m": e.reference_after, "time_constant_s": e.time_constant_s,
                   "rise_time_s": e.rise_time_s, "settling_time_s": e.settling_time_s,
                   "overshoot_pct": e.overshoot_percent,
                   "steady_state_error_m": e.steady_state_error} for e in head.edges],
    }
    res.data.update(step=analyses, smoothed=smooth)


def _edges_with_data(analysis: an.StepAnalysis, recorded: NDArray[np.bool_],
                     fs: float) -> tuple[an.StepAnalysis, int]:
    """The analysis without the edges whose segment lost more than 1 % of its measured
    samples (interpolated positions would pass for a response), re-summarised."""
    kept = []
    for e in analysis.edges:
        seg = recorded[e.index:e.index + int(round(e.segment_s * fs))]
        if seg.size and np.count_nonzero(~seg) <= 0.01 * seg.size:
            kept.append(e)
    if len(kept) == len(analysis.edges):
        return analysis, 0
    return an.StepAnalysis(
        edges=tuple(kept), overall=an.summarise_edges(kept),
        rising=an.summarise_edges([e for e in kept if e.direction == "rising"]),
        falling=an.summarise_edges([e for e in kept if e.direction == "falling"]),
    ), len(analysis.edges) - len(kept)


def _detail_windows(config: RunConfig, t_end: float) -> dict[str, tuple[float, float]]:
    """Time windows around ~1 Hz and the highest frequency of a chirp (Figures 5-18, 5-28)."""
    ref = config.reference
    f_lo, f_hi = _band(config)
    rate = (ref.f1 - ref.f0) / ref.duration

    def time_at(f: float) -> float:
        return min(max((f - ref.f0) / rate, 0.0), ref.duration) if rate else 0.0

    f_low = min(max(1.0, f_lo), f_hi)
    centre = time_at(f_low)
    low = (max(0.0, centre - 1.5 / f_low), min(t_end, centre + 1.5 / f_low))
    t_hi = time_at(f_hi)
    high = (max(0.0, t_hi - 5.0 / f_hi), min(t_end, max(t_hi, 5.0 / f_hi)))
    return {"low": (low[0], low[1]), "high": (high[0], high[1]),
            "f_low_hz": (f_low, f_low), "f_high_hz": (f_hi, f_hi)}


def _closedloop(res: RunResult, sig: _Signals) -> None:
    config = res.config
    f_lo, f_hi = _band(config)
    x_ref, x_meas = sig.need("x_ref"), sig.need("x_meas")
    x_hat = sig.need("x_hat")
    fft = an.fft_response(x_ref, x_meas, f_start=f_lo, f_stop=f_hi, fs=sig.fs)
    h1 = an.h1_response(x_ref, x_meas, fs=sig.fs, f_start=f_lo, f_stop=f_hi)
    f_model = np.logspace(math.log10(f_lo / 2), math.log10(max(f_hi * 3, 50.0)), 600)
    model = model_curves.closed_loop_frequency_response(model_curves.loop_gains(config), f_model)
    # the -3 dB crossing of the FFT ratio, read on a 9-bin running median (single bins
    # scatter by a few tenths of a dB; the crossing should not be a noise dip)
    fft_smooth = an.FrequencyResponse(fft.frequency_hz,
                                      np.asarray(ndimage.median_filter(fft.magnitude_db, 9,
                                                                       mode="nearest")),
                                      fft.phase_deg)
    bw, why = _try(an.bandwidth_hz, fft_smooth, reference_db=0.0)
    bw_h1, _ = _try(an.bandwidth_hz, h1, reference_db=0.0)
    bw_model, _ = _try(an.bandwidth_hz, model, reference_db=0.0)
    design = config.law.bandwidth_hz
    coh = h1.coherence if h1.coherence is not None else np.array([np.nan])
    fr: dict[str, Any] = {
        "signal": "measured position over reference",
        "band_hz": [f_lo, f_hi], "design_bandwidth_hz": design,
        "bandwidth_hz": bw, "bandwidth_h1_hz": bw_h1, "model_bandwidth_hz": bw_model,
        "bandwidth_note": why,
        "coherence_min": float(np.min(coh)), "coherence_mean": float(np.mean(coh)),
    }
    if f_lo <= design <= f_hi:
        fr["magnitude_at_design_db"] = an.magnitude_at(h1, design)
        fr["phase_at_design_deg"] = an.phase_at(h1, design)
        fr["model_phase_at_design_deg"] = an.phase_at(model, design)
    res.metrics["frequency_response"] = fr
    res.data["h1"] = h1
    # filter performance: 4.5.5.1 (measured - filtered) and against the truth
    windows = _detail_windows(config, float(sig.t[-1]))
    ok = sig.valid("x_meas", "x_hat")  # statistics over recorded samples only
    err = np.where(ok, x_meas - x_hat, np.nan)
    filt: dict[str, Any] = {"position_error_m": _stats(an.filter_error(x_meas[ok], x_hat[ok])),
                            "samples": int(np.count_nonzero(ok)),
                            "windows_s": {k: windows[k] for k in ("low", "high")},
                            "window_frequency_hz": {"low": windows["f_low_hz"][0],
                                                    "high": windows["f_high_hz"][0]}}
    for name in ("low", "high"):
        a, b = windows[name]
        w = (sig.t >= a) & (sig.t <= b) & ok
        if np.count_nonzero(w) >= 2:
            filt[f"position_error_{name}_m"] = _stats(an.error_statistics(err[w]))
            if sig.truth:
                truth_err = x_hat[w] - sig.need("x")[w]
                filt[f"truth_error_{name}_m"] = _stats(an.error_statistics(truth_err))
    if sig.truth:
        pos = an.errors_against_truth(sig.need("x")[ok], x_hat[ok], measured=x_meas[ok])
        vel = an.errors_against_truth(sig.need("v")[ok], sig.need("v_hat")[ok])
        filt["truth"] = {
            "position_filtered_m": _stats(pos.estimate),
            "position_measured_m": _stats(pos.measurement),  # type: ignore[arg-type]
            "position_rms_ratio": pos.rms_ratio,
            "velocity_m_per_s": _stats(vel.estimate)}
        for ch in ("p_a", "p_b"):
            okp = sig.valid(f"{ch}_hat", f"{ch}_meas")
            c = an.errors_against_truth(sig.need(ch)[okp], sig.need(f"{ch}_hat")[okp],
                                        measured=sig.need(f"{ch}_meas")[okp])
            filt["truth"][f"{ch}_filtered_MPa"] = _stats(c.estimate, MPA_PER_PA)
            filt["truth"][f"{ch}_measured_MPa"] = _stats(c.measurement, MPA_PER_PA)  # type: ignore[arg-type]
    res.metrics["filter"] = filt
    tracking = (sig.need("x") if sig.truth else x_meas) - x_ref
    res.metrics["tracking_error_m"] = _stats(an.error_statistics(tracking))
    res.metrics["pressures_MPa"] = {
        "p_a_mean": float(np.mean(sig.need("p_a_meas"))) * MPA_PER_PA,
        "p_b_mean": float(np.mean(sig.need("p_b_meas"))) * MPA_PER_PA}
    res.data.update(fft=fft, h1=h1, model_fr=model, windows=windows)


def _openloop(res: RunResult, sig: _Signals) -> None:
    config = res.config
    f_lo, f_hi = _band(config)
    u = sig.need("u_ref")  # the drive voltage [V]
    x_mm = sig.need("x_meas") * MM_PER_M
    rate = np.gradient(x_mm, 1.0 / sig.fs)  # [mm/s]
    fft_v = an.fft_response(u, rate, f_start=f_lo, f_stop=f_hi, fs=sig.fs)
    w = TWO_PI * fft_v.frequency_hz
    # X = V / (j w): -20 log10(w) dB, -90 deg
    fft = an.FrequencyResponse(fft_v.frequency_hz, fft_v.magnitude_db - 20 * np.log10(w),
                               fft_v.phase_deg - 90.0)
    h1 = an.h1_response(u, x_mm, fs=sig.fs, f_start=f_lo, f_stop=f_hi)
    f_model = np.logspace(math.log10(f_lo / 2), math.log10(1000.0), 800)
    models = model_curves.open_loop_frequency_responses(config, f_model)
    coh = h1.coherence if h1.coherence is not None else np.ones_like(h1.frequency_hz)
    # the FFT ratio covers the whole band (H1's segments are too short for its low end)
    f, mag = fft.frequency_hz, fft.magnitude_db
    decade = f <= min(f_hi, 10.0 * f_lo)
    slope = float(np.polyfit(np.log10(f[decade]), mag[decade], 1)[0]) \
        if np.count_nonzero(decade) >= 3 else None
    model_error = {name: float(np.sqrt(np.mean(
        (mag - np.interp(f, m.frequency_hz, m.magnitude_db)) ** 2))) for name, m in models.items()}
    if config.mode == "pump":
        natural = {"model": pump_analysis(config.params).omega_n / TWO_PI}
    else:
        natural = {d: valve_characteristics(config.params, config.law.supply_pressure,
                                            config.law.spool_position, d)[0] / TWO_PI
                   for d in ("extension", "retraction")}
    x = sig.need("x_meas")
    res.metrics["open_loop"] = {
        "signal": "measured position per drive voltage [mm/V]",
        "band_hz": [f_lo, f_hi],
        "low_frequency_slope_db_per_decade": slope,
        "slope_band_hz": [f_lo, min(f_hi, 10.0 * f_lo)],
        "model_error_db_rms": model_error,
        "closest_model": min(model_error, key=lambda k: model_error[k] or math.inf)
        if model_error else None,
        "coherence_mean": float(np.mean(coh)),
        "model_natural_frequency_hz": natural,
        "position_drift_m": float(x[-1] - x[0]),
        "position_range_m": [float(np.min(x)), float(np.max(x))],
        "magnitude_db_at": {f"{q:g}": {"fft": _smoothed_at(fft, q),
                                       **{k: float(np.interp(q, m.frequency_hz, m.magnitude_db))
                                          for k, m in models.items()}}
                            for q in (0.2, 0.5, 1.0, 2.0, 5.0, 9.0) if f_lo <= q <= f_hi},
    }
    res.data.update(fft=fft, h1=h1, models_fr=models, drive=u)


def _smoothed_at(response: an.FrequencyResponse, frequency_hz: float) -> float:
    """Mean magnitude [dB] of the FFT bins within +-5 % of a frequency (one bin is noisy)."""
    f = response.frequency_hz
    near = np.abs(f - frequency_hz) <= 0.05 * frequency_hz
    if not np.any(near):
        return an.magnitude_at(response, frequency_hz)
    return float(np.mean(response.magnitude_db[near]))


def _hold(res: RunResult, sig: _Signals) -> None:
    """One leakage operating point (5.1.1) from a run holding the cylinder at rest.

    The means over the settled window (the run's second half) of the measured chamber
    pressures and pump speeds. The loop holds the cylinder at rest only on average —
    it wanders by some micrometres, about 0.01 mm/s over a few seconds, which moves
    some 10-20 mm^3/s, half a per cent of the pump flows; longer holds average it out.
    """
    config = res.config
    params = config.params
    start = sig.t[0] + HOLD_SETTLE_FRACTION * (sig.t[-1] - sig.t[0])
    w = sig.t >= start
    pa, pb = (float(np.mean(sig.need(k)[w])) for k in ("p_a_meas", "p_b_meas"))
    n1 = float(np.mean(sig.need("n1_meas")[w]))
    n2 = float(np.mean(sig.need("n2_meas")[w]))
    x = sig.need("x_meas")
    point: dict[str, Any] = {
        "window_s": [float(start - sig.t[0]), float(sig.t[-1] - sig.t[0])],
        "p_sum_setpoint_MPa": config.law.p_sum,
        "p_a_MPa": pa * MPA_PER_PA, "p_b_MPa": pb * MPA_PER_PA,
        "p_sum_MPa": (pa + pb) * MPA_PER_PA,
        "n1_rps": n1 / TWO_PI, "n2_rps": n2 / TWO_PI, "speed_source": "measured",
        "beta": n1 / n2 if n2 else None,
        "velocity_mean_m_per_s": float(np.mean(sig.need("v_hat")[w])),
        "position_drift_m": float(np.mean(x[w][-200:]) - np.mean(x[w][:200])),
        "position_range_m": float(np.ptp(_smooth(x, sig.fs, 5.0)[w])),
    }
    sr, why = _try(an.leakage_speed_ratio, pa, pb, n1, n2, params=params)
    point["speed_ratio"] = {"c_i": sr.c_i, "c_e": sr.c_e} if sr else {"error": why}
    fb, why = _try(an.leakage_flow_balance, pa, pb, n1, n2, params=params)
    point["flow_balance"] = {"c_i": fb.c_i, "c_e": fb.c_e} if fb else {"error": why}
    if sig.truth:
        point["truth"] = {"p_a_MPa": float(np.mean(sig.need("p_a")[w])) * MPA_PER_PA,
                          "p_b_MPa": float(np.mean(sig.need("p_b")[w])) * MPA_PER_PA}
    res.metrics["hold"] = point
    res.data.update(window=w)


def _friction_metrics(f: an.FrictionAnalysis) -> dict[str, Any]:
    return {"b": f.viscous_N_s_per_mm, "b_extension": f.viscous_extension_N_s_per_mm,
            "b_retraction": f.viscous_retraction_N_s_per_mm,
            "coulomb_extension_N": f.coulomb_extension_N,
            "coulomb_retraction_N": f.coulomb_retraction_N,
            "peak_extension_N": f.peak_extension_N, "peak_retraction_N": f.peak_retraction_N}


def _friction(res: RunResult, sig: _Signals) -> None:
    params = res.config.params
    v_hat = sig.need("v_hat")
    head = an.friction_from_chirp(sig.need("p_a_meas"), sig.need("p_b_meas"), v_hat,
                                  params=params, fs=sig.fs)
    analyses = {"measured": head}
    filtered, _ = _try(an.friction_from_chirp, sig.need("p_a_hat"), sig.need("p_b_hat"), v_hat,
                       params=params, fs=sig.fs)
    if filtered is not None:
        analyses["filtered"] = filtered
    if sig.truth:
        analyses["truth"] = an.friction_from_chirp(sig.need("p_a"), sig.need("p_b"), v_hat,
                                                   params=params, fs=sig.fs)
    resolution = params.sensors.pressure_resolution_MPa
    m: dict[str, Any] = {
        "signals": "measured chamber pressures (10-sample means), estimated velocity",
        **_friction_metrics(head),
        "threshold_mm_per_s": head.threshold_mm_per_s,
        "inertial_max_N": float(np.max(np.abs(head.inertial_N))),
        "velocity_range_mm_per_s": [float(head.bin_edges_mm_per_s[0]),
                                    float(head.bin_edges_mm_per_s[-1])],
        "binned": {"velocity_mm_per_s": head.bin_velocity_mm_per_s,
                   "friction_N": head.bin_friction_N, "count": head.bin_count},
        "pressure_resolution_MPa": resolution,
        "force_quantum_N": {"chamber_a": params.cylinder.area_a_mm2 * resolution,
                            "chamber_b": params.cylinder.area_b_mm2 * resolution},
        "by_signal": {k: _friction_metrics(v) for k, v in analyses.items()},
        "parameters": {"b": params.load.viscous_friction_N_s_per_mm,
                       "coulomb_N": params.load.coulomb_friction_N,
                       "static_N": params.load.static_friction_N},
    }
    if "truth" in analyses:
        t = analyses["truth"]
        m["measurement_bias"] = {
            "b": head.viscous_N_s_per_mm - t.viscous_N_s_per_mm,
            "b_relative": head.viscous_N_s_per_mm / t.viscous_N_s_per_mm - 1.0,
            "coulomb_extension_N": head.coulomb_extension_N - t.coulomb_extension_N,
            "coulomb_retraction_N": head.coulomb_retraction_N - t.coulomb_retraction_N,
            "note": "measured-pressure identification minus the same on the true pressures "
                    "(transducer resolution and noise)"}
    res.metrics["friction"] = m
    res.data.update(friction=analyses)


def _restore_reference(records: dict[str, Any], config: RunConfig) -> dict[str, Any]:
    """Fill the reference's missing samples from the run's signal (a dropped sample of a
    known test signal is known), when the recorded samples match it to 1 nm / 1 uV."""
    key, scale = ("x_ref", M_PER_MM) if config.reference.unit == "mm" else ("u_ref", 1.0)
    ref = np.asarray(records[key], dtype=float)
    missing = ~np.isfinite(ref)
    if not np.any(missing) or np.all(missing):
        return records
    first_ns = int(records.get("meta", {}).get("first_stamp_ns", 0) or 0)
    t = np.asarray(records["t"], dtype=float) + first_ns * 1e-9
    expected = config.reference(t) * scale  # [m] or [V]
    if np.max(np.abs(expected[~missing] - ref[~missing])) > 1e-6 * scale:
        return records  # not the signal we think it is (e.g. a realtime clock's offset)
    out = dict(records)
    out[key] = np.where(missing, expected, ref)
    out["meta"] = {**records.get("meta", {}), "reference_restored": int(np.count_nonzero(missing))}
    return out


def _trimmed(records: dict[str, Any], steps: int) -> dict[str, Any]:
    """The first ``steps`` samples: a bag also holds the sample at ``t = duration``."""
    n = np.asarray(records["t"]).size
    if n <= steps:
        return records
    return {k: (v[:steps] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v)
            for k, v in records.items()}


def _complete_edges(x_ref: Array) -> int:
    """Samples up to the last edge whose segment is at least half the typical one."""
    edges = an.find_edges(x_ref)
    if edges.size < 2:
        return x_ref.size
    typical = float(np.median(np.diff(edges)))
    if x_ref.size - edges[-1] < 0.5 * typical:
        return int(edges[-1])
    return x_ref.size


def converged_time(t: Array, estimate: Array, truth: float | Array, *,
                   tolerance: float = 0.05) -> float | None:
    """First time [s] after which ``estimate`` stays within ``tolerance`` of ``truth``
    (relative; a value, or one per sample of a rig that changes) to the end of the
    record; None when its last sample is outside."""
    outside = np.flatnonzero(np.abs(estimate - truth) > tolerance * abs(truth))
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == estimate.size - 1:
        return None
    return float(t[outside[-1] + 1])


def detected_time(t: Array, estimate: Array, change_time: float, after: float) -> float | None:
    """Time [s] from ``change_time`` until ``estimate`` has moved half way from its value
    at the change to the new truth ``after``; None when it never does."""
    at = np.flatnonzero(t >= change_time)
    if at.size == 0:
        return None
    start = float(estimate[at[0]])
    half = start + 0.5 * (after - start)
    moved = np.flatnonzero(np.sign(after - start) * (estimate[at] - half) >= 0)
    return float(t[at[moved[0]]] - change_time) if moved.size else None


def _change_entries(t: Array, values: Array, truth: Array, changes: tuple[Any, ...],
                    names: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Per identified parameter that a change of the rig moved: ``{name: change}`` with
    the change's time, the truth before and after, ``detected_s``
    (:func:`detected_time`), the re-converged estimate ``final`` and ``converged_s``
    (from the change, :func:`converged_time` against the new truth)."""
    out: dict[str, dict[str, Any]] = {}
    for time in sorted({c.time for c in changes}):
        at = np.flatnonzero(t >= time)
        if at.size == 0:
            continue
        k = int(at[0])
        for j, name in enumerate(names):
            before, after = float(truth[max(k - 1, 0), j]), float(truth[k, j])
            if before == after:
                continue
            since = converged_time(t[k:], values[k:, j], after)
            out[name] = {"time_s": time, "truth_before": before, "truth_after": after,
                         "detected_s": detected_time(t, values[:, j], time, after),
                         "final": float(values[-1, j]),
                         "converged_s": None if since is None else since - time,
                         "keys": [c.name for c in changes if c.time == time]}
    return out


def _identify(res: RunResult, sig: _Signals) -> None:
    """The augmented UKF (:mod:`hydro_estimator.identify`) over the recorded
    measurements and commands, from the thesis' parameter values."""
    config = res.config
    params, mode = config.params, config.mode
    z = np.column_stack([sig.need("x_meas") * MM_PER_M, sig.need("p_a_meas") * MPA_PER_PA,
                         sig.need("p_b_meas") * MPA_PER_PA])
    if mode == "pump":
        u = np.column_stack([sig.need("n1_cmd"), sig.need("n2_cmd")]) / TWO_PI
    else:
        u = sig.need("u")
    u = np.where(np.isfinite(u), u, 0.0)
    start = ident.starting_params(params, mode)
    rec = ident.identify_records(z, u, start, mode, config=ident.IdentifierConfig(
        supply_pressure=config.law.supply_pressure), dt=1.0 / sig.fs)
    t = sig.t - sig.t[0]
    truth = ident.truth_history(params, mode, config.changes, t)  # (N, m)
    initial = ident.parameter_values(start, mode)
    changed = _change_entries(t, rec.values, truth, config.changes, rec.names)
    out: dict[str, Any] = {}
    for j, name in enumerate(rec.names):
        entry: dict[str, Any] = {"final": float(rec.values[-1, j]),
                                 "std": float(rec.std[-1, j]), "initial": initial[name],
                                 "unit": ident.UNITS[name]}
        if sig.truth:
            final_truth = float(truth[-1, j])
            entry["truth"] = final_truth
            entry["relative_error"] = entry["final"] / final_truth - 1.0
            entry["truth_within_3_std"] = abs(entry["final"] - final_truth) <= 3 * entry["std"]
            entry["converged_s"] = converged_time(t, rec.values[:, j], truth[:, j])
            if name in changed:
                entry["change"] = changed[name]
        out[name] = entry
    x_meas = sig.need("x_meas") * MM_PER_M
    ok = np.isfinite(x_meas)
    filt: dict[str, Any] = {
        "position_filter_error_rms_m": {
            "identifier": float(np.sqrt(np.mean((x_meas[ok] - rec.state[ok, 0]) ** 2))) / MM_PER_M,
            "plain": float(np.sqrt(np.nanmean((x_meas - sig.need("x_hat") * MM_PER_M) ** 2)))
            / MM_PER_M},
        "note": "measured minus filtered position (4.5.5.1); the plain filter is the "
                "estimator's, with the run's rig parameters"}
    if sig.truth:
        x = sig.need("x") * MM_PER_M
        filt["position_error_rms_m"] = {
            "identifier": float(np.sqrt(np.mean((rec.state[:, 0] - x) ** 2))) / MM_PER_M,
            "plain": float(np.sqrt(np.mean((sig.need("x_hat") * MM_PER_M - x) ** 2))) / MM_PER_M}
    res.metrics["identified"] = out
    res.metrics["identifier"] = {
        "method": "augmented-state UKF, parameters as log random walks with a change "
                  "detector (hydro_estimator.identify), from the thesis' values",
        "changes_detected_s": list(rec.detected),
        "filter": filt, "health": {k: v for k, v in vars(rec.health).items() if k != "events"}}
    res.data["identify"] = rec
    res.data["identify_truth"] = truth


_ANALYSE = {"step": _step, "closedloop": _closedloop, "openloop": _openloop, "hold": _hold,
            "friction": _friction, "identify": _identify}


def analyse_run(spec: RunSpec, records: dict[str, Any], *,
                diagnostics: dict[str, Any] | None = None) -> RunResult:
    """Analyse one run's records according to its spec (see the module docstring).

    Parameters
    ----------
    spec
        What the run was (from ``run.json`` or inferred).
    records
        1 kHz SI records (:func:`~hydro_analysis.records.records_from_bag` or
        :func:`~hydro_experiments.simulate.simulate`).
    diagnostics
        Last diagnostics values per node (``{"hydro/controller": {...}}``), optional.

    Returns
    -------
    RunResult
    """
    config = spec.config()
    records = _trimmed(records, config.steps)
    if not spec.inferred:
        records = _restore_reference(records, config)
    sig = _Signals(records)
    if sig.t.size < 64:
        raise ExperimentError(f"run {spec.name!r} has {sig.t.size} samples (at least 64 needed)")
    res = RunResult(spec=spec, config=config, records=records)
    res.metrics["run"] = {"name": spec.name, "analysis": spec.analysis, "mode": config.mode,
                          "bag": spec.bag, "source": "sim" if sig.truth else "rig",
                          "samples": int(sig.t.size), "duration_s": float(sig.t.size / sig.fs),
                          "inferred": list(spec.inferred)}
    res.metrics["gains"] = _gains_metrics(config)
    res.data["model"] = _model(sig, config)
    _ANALYSE[spec.analysis](res, sig)
    res.metrics["energy"], res.data["energy"] = _energy(sig, config)
    res.metrics["data_quality"] = _data_quality(sig, config, diagnostics or {})
    res.metrics = clean_json(res.metrics)
    return res


# --------------------------------------------------------------------------- summaries
def _leakage_summary(results: list[RunResult]) -> dict[str, Any]:
    holds = [r for r in results if r.spec.analysis == "hold"]
    if not holds:
        raise ExperimentError("a leakage experiment needs hold runs")
    if any(r.config.mode != "pump" for r in holds):
        raise ExperimentError("leakage identification is of the pump drive (5.1.1); the "
                              "hold runs must be pump runs")
    params = holds[0].config.params
    pts = [r.metrics["hold"] for r in holds]
    pa = np.array([p["p_a_MPa"] for p in pts]) / MPA_PER_PA
    pb = np.array([p["p_b_MPa"] for p in pts]) / MPA_PER_PA
    n1 = np.array([p["n1_rps"] for p in pts]) * TWO_PI
    n2 = np.array([p["n2_rps"] for p in pts]) * TWO_PI
    fb = an.leakage_flow_balance(pa, pb, n1, n2, params=params)
    ratio = [p["speed_ratio"] for p in pts if "c_i" in p["speed_ratio"]]
    methods: dict[str, Any] = {
        "flow_balance": {"c_i": fb.c_i, "c_e": fb.c_e, "residual_rms_mm3_per_s": fb.residual_rms,
                         "points": fb.points, "equations": "(3.31), (3.35), least squares"},
        "speed_ratio": {"c_i": float(np.mean([p["c_i"] for p in ratio])) if ratio else None,
                        "c_e": float(np.mean([p["c_e"] for p in ratio])) if ratio else None,
                        "equations": "(5.1)-(5.4), mean over the points; neglects the static "
                                     "load pressure m g / A_B",
                        "points": [{"p_sum_MPa": p["p_sum_MPa"], **p["speed_ratio"]}
                                   for p in pts]}}
    if all("truth" in p for p in pts):
        tr = an.leakage_flow_balance(np.array([p["truth"]["p_a_MPa"] for p in pts]) / MPA_PER_PA,
                                     np.array([p["truth"]["p_b_MPa"] for p in pts]) / MPA_PER_PA,
                                     n1, n2, params=params)
        methods["flow_balance_truth"] = {"c_i": tr.c_i, "c_e": tr.c_e,
                                         "note": "the same on the true (unquantised) pressures"}
    pc = params.pump_circuit
    true_ci = pc.internal_leakage_mm3_per_s_MPa
    true_ce = 0.5 * (pc.external_leakage_a_mm3_per_s_MPa + pc.external_leakage_b_mm3_per_s_MPa)
    out: dict[str, Any] = {"c_i": fb.c_i, "c_e": fb.c_e, "unit": "mm^3/(s MPa)",
                           "method": "flow_balance", "methods": methods,
                           "parameters": {"c_i": true_ci, "c_e": true_ce},
                           "points": pts}
    if holds[0].metrics["run"]["source"] == "sim":
        out["relative_error"] = {"c_i": fb.c_i / true_ci - 1 if true_ci else None,
                                 "c_e": fb.c_e / true_ce - 1 if true_ce else None}
    return out


def _pooled_friction_summary(results: list[RunResult]) -> dict[str, Any]:
    """Friction of several sweeps at dithered pressure sums, their block means pooled
    (:func:`~hydro_analysis.identification.pooled_friction`)."""
    sweeps = [r for r in results if r.spec.analysis == "friction"]
    pooled = {name: an.pooled_friction([r.data["friction"][name] for r in sweeps])
              for name in ("measured", "truth")
              if all(name in r.data["friction"] for r in sweeps)}
    head, first = pooled["measured"], sweeps[0].metrics["friction"]
    out: dict[str, Any] = {
        **_friction_metrics(head),
        "binned": {"velocity_mm_per_s": head.bin_velocity_mm_per_s,
                   "friction_N": head.bin_friction_N, "count": head.bin_count},
        "pressure_resolution_MPa": first["pressure_resolution_MPa"], "unit_b": "N s/mm",
        "parameters": first["parameters"],
        "by_signal": {k: _friction_metrics(v) for k, v in pooled.items()},
        "pooled": {"runs": [r.spec.name for r in sweeps],
                   "p_sums_MPa": [r.config.law.p_sum for r in sweeps],
                   "method": "(5.7) on the measured pressures of every sweep, 10-sample means "
                             "pooled, 40 bins; the pressure sums dither the transducers' "
                             "resolution (hydro_analysis.identification.pooled_friction)"}}
    if "truth" in pooled:
        t = pooled["truth"]
        out["measurement_bias"] = {
            "b": head.viscous_N_s_per_mm - t.viscous_N_s_per_mm,
            "b_relative": head.viscous_N_s_per_mm / t.viscous_N_s_per_mm - 1.0,
            "b_extension_relative": head.viscous_extension_N_s_per_mm
            / t.viscous_extension_N_s_per_mm - 1.0,
            "b_retraction_relative": head.viscous_retraction_N_s_per_mm
            / t.viscous_retraction_N_s_per_mm - 1.0,
            "note": "pooled measured-pressure identification minus the same on the true "
                    "pressures"}
    return out


def _compare_drive(results: list[RunResult], mode: str, *,
                   options: bool = False) -> dict[str, Any]:
    """The step and chirp metrics of one drive's compare runs (``options``: of the runs
    on the rig with ``--plant-option``, named with ``OPTIONS_TAG``)."""
    mine = [r for r in results if r.config.mode == mode
            and (OPTIONS_TAG in r.spec.name) == options]
    step = next((r for r in mine if r.spec.analysis == "step"), None)
    chirp = next((r for r in mine if r.spec.analysis == "closedloop"), None)
    if step is None or chirp is None:
        raise ExperimentError(f"compare needs a step and a closed-loop run of the {mode} drive")
    s, fr, e = step.metrics["step"], chirp.metrics["frequency_response"], chirp.metrics["energy"]
    energy = {k: e.get(k) for k in e if k != "signals"}
    energy["signals"] = e.get("signals")
    energy["task"] = f"the closed-loop chirp run {chirp.spec.name!r}"
    energy["step_input_j"] = step.metrics["energy"]["input_j"]
    return {
        "bandwidth_hz": fr["bandwidth_hz"], "bandwidth_h1_hz": fr["bandwidth_h1_hz"],
        "model_bandwidth_hz": fr["model_bandwidth_hz"],
        "design_bandwidth_hz": fr["design_bandwidth_hz"],
        **_at_5hz(chirp),
        "step": {"time_constant_s": s["time_constant_s"],
                 "design_time_constant_s": s["design_time_constant_s"],
                 "overshoot_pct": s["overshoot_pct"],
                 "steady_state_error_m": s["steady_state_error_m"],
                 "max_abs_steady_state_error_m": s["max_abs_steady_state_error_m"],
                 "rise_time_s": s["rise_time_s"], "settling_time_s": s["settling_time_s"],
                 "rising_time_constant_s": s["rising"]["time_constant_s"],
                 "falling_time_constant_s": s["falling"]["time_constant_s"]},
        "filter_error_rms_m": chirp.metrics["filter"]["position_error_m"]["rms"],
        "tracking_error_rms_m": chirp.metrics["tracking_error_m"]["rms"],
        "energy": energy,
    }


def _at_5hz(chirp: RunResult) -> dict[str, float | None]:
    """H1 magnitude [dB] and phase [deg] at 5 Hz (the thesis' design bandwidth) of a
    closed-loop chirp run; None outside its band."""
    lo, hi = chirp.metrics["frequency_response"]["band_hz"]
    inside = lo <= 5.0 <= hi
    h1 = chirp.data["h1"]
    return {"magnitude_at_5hz_db": an.magnitude_at(h1, 5.0) if inside else None,
            "phase_at_5hz_deg": an.phase_at(h1, 5.0) if inside else None}


def _plant_options_summary(results: list[RunResult]) -> dict[str, Any]:
    """Each drive that ran with ``--plant-option``: the plain model's and the optioned
    model's bandwidth, magnitude and phase at 5 Hz and step steady-state error, and the
    parameters that differ."""
    out: dict[str, Any] = {}
    keys = ("bandwidth_hz", "magnitude_at_5hz_db", "phase_at_5hz_deg")
    for mode in ("pump", "valve"):
        optioned = [r for r in results if r.config.mode == mode and OPTIONS_TAG in r.spec.name]
        if not optioned:
            continue
        entry: dict[str, Any] = {}
        for label, flag in (("plain", False), ("with_options", True)):
            d = _compare_drive(results, mode, options=flag)
            entry[label] = {**{k: d[k] for k in keys},
                            "steady_state_error_m": d["step"]["steady_state_error_m"]}
        plain = next(r for r in results if r.config.mode == mode
                     and OPTIONS_TAG not in r.spec.name).config.params
        entry["options"] = _differences(plain, optioned[0].config.params)
        out[mode] = entry
    return out


def _differences(a: RigParams, b: RigParams) -> dict[str, float]:
    """``{"section.key": value in b}`` of every parameter where ``b`` differs from ``a``."""
    out: dict[str, float] = {}
    for section in ("cylinder", "load", "oil", "pump_circuit", "valve_circuit", "sensors"):
        sa, sb = getattr(a, section), getattr(b, section)
        for key, value in vars(sb).items():
            if getattr(sa, key) != value:
                out[f"{section}.{key}"] = value
    return out


def summarise(kind: str, results: list[RunResult]) -> dict[str, Any]:
    """The experiment-level metrics of ``kind`` from its analysed runs (JSON-ready).

    ``step``: ``time_constant_s``, ``design_time_constant_s``, ``overshoot_pct``,
    ``steady_state_error_m``, ``energy``; ``closedloop``: ``bandwidth_hz`` (FFT ratio),
    ``bandwidth_h1_hz``, ``model_bandwidth_hz``, ``design_bandwidth_hz``,
    ``filter_error_rms_m``, ``energy``; ``openloop``: the run's ``open_loop``;
    ``leakage``: ``c_i``, ``c_e`` [mm^3/(s MPa)] (flow balance) with ``methods``,
    ``points``, ``parameters``; ``friction``: ``b`` [N s/mm], ``coulomb_extension_N``,
    ``coulomb_retraction_N``, ``binned``, ...; ``compare``: ``pump``, ``valve`` (each
    ``bandwidth_hz``, ``step`` {``time_constant_s``, ``overshoot_pct``,
    ``steady_state_error_m``}, ``energy`` {``input_j``, ``efficiency``, ...}),
    ``cp_valve_limit`` (2.10)-(2.12) and ``valve_to_pump_energy_ratio``; with
    ``--plant-option`` runs, ``plant_options`` per drive (``plain``, ``with_options``:
    ``bandwidth_hz``, ``magnitude_at_5hz_db``, ``phase_at_5hz_deg``,
    ``steady_state_error_m``; ``options``: the parameters that differ).
    """
    if kind == "leakage":
        return clean_json(_leakage_summary(results))
    if kind == "compare":
        pump, valve = _compare_drive(results, "pump"), _compare_drive(results, "valve")
        cp = an.constant_pressure_valve_limit()
        ratio = (valve["energy"]["input_j"] / pump["energy"]["input_j"]
                 if pump["energy"]["input_j"] else None)
        return clean_json({
            "pump": pump, "valve": valve,
            "cp_valve_limit": {"max_efficiency": cp.power, "load_flow": cp.flow,
                               "load_pressure": cp.pressure, "relief_loss": cp.relief_loss,
                               "metering_loss": cp.metering_loss,
                               "equations": "(2.8)-(2.12)"},
            "valve_to_pump_energy_ratio": ratio,
            **({"plant_options": options} if (options := _plant_options_summary(results))
               else {})})
    run = results[0]
    m = run.metrics
    if kind == "step":
        s = m["step"]
        return clean_json({k: s[k] for k in ("time_constant_s", "design_time_constant_s",
                                             "time_constant_ratio", "overshoot_pct",
                                             "steady_state_error_m", "rise_time_s",
                                             "settling_time_s")} | {"energy": m["energy"]})
    if kind == "closedloop":
        fr = m["frequency_response"]
        return clean_json({k: fr[k] for k in ("bandwidth_hz", "bandwidth_h1_hz",
                                              "model_bandwidth_hz", "design_bandwidth_hz")}
                          | {"filter_error_rms_m": m["filter"]["position_error_m"]["rms"],
                             "energy": m["energy"]})
    if kind == "openloop":
        return clean_json(dict(m["open_loop"]))
    if kind == "identify":
        return clean_json({"identified": m["identified"], "identifier": m["identifier"],
                           "energy": m["energy"]})
    if kind == "friction":
        if len(results) > 1:
            return clean_json(_pooled_friction_summary(results))
        f = m["friction"]
        return clean_json({k: f[k] for k in ("b", "b_extension", "b_retraction",
                                             "coulomb_extension_N", "coulomb_retraction_N",
                                             "peak_extension_N", "peak_retraction_N",
                                             "binned", "pressure_resolution_MPa")}
                          | {"unit_b": "N s/mm", "parameters": f["parameters"],
                             **({"measurement_bias": f["measurement_bias"]}
                                if "measurement_bias" in f else {})})
    raise ExperimentError(f"experiment = {kind!r} is not allowed")
