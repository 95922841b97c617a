"""The report's figures, drawn after the thesis' (chapter 5), as PNG files.

Colours follow the thesis' figures: reference black, measured blue, filtered (the
Kalman filter's output) red, linear model magenta; the simulation's truth, which the
thesis does not have, is green and dashed. Every axis is labelled with its unit
(mm, s, MPa, rev/s, V, N, mm/s, Hz, dB, deg, J). Figures are drawn on
:class:`matplotlib.figure.Figure` objects with the Agg canvas (no pyplot, no global
state), so reports can be made from any thread or process.

:func:`run_figures` draws the figures of one analysed run, :func:`experiment_figures`
those that span runs (leakage points, compare); each returns :class:`FigureInfo`
(file, title, caption naming the thesis figure it corresponds to).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray
from scipy import signal

from hydro_analysis.evaluate import RunResult
from hydro_analysis.runspec import OPTIONS_TAG
from hydro_msgs_py.units import MM_PER_M, MPA_PER_PA, TWO_PI
from hydro_plant.linear import pump_offset_speeds

__all__ = ["FigureInfo", "run_figures", "experiment_figures", "DPI"]

Array = NDArray[np.float64]
DPI = 110
REF, MEAS, FILT, MODEL, TRUTH = "black", "#1f5fbf", "#d62728", "#c000c0", "#2ca02c"
H1 = "#ff8c00"
DRIVE = {"pump": "pump drive", "valve": "valve drive"}


@dataclass(frozen=True)
class FigureInfo:
    """A figure file of a report."""

    file: str  #: file name, relative to the report directory
    title: str
    caption: str  #: what it shows and the thesis figure it corresponds to


def _figure(rows: int = 1, cols: int = 1, *, height: float | None = None, width: float = 10.0,
            sharex: bool = False) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height or (2.2 + 2.3 * rows)), dpi=DPI,
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=9)
    return fig, axes


def _save(fig: Figure, out: Path, name: str, title: str | None = None) -> str:
    """Head ``fig`` with ``title`` (``None``: none) and save it as ``name`` in ``out``;
    ``name``."""
    if title is not None:
        fig.suptitle(title, fontsize=11)
    fig.savefig(out / name, dpi=DPI)
    return name


def _legend(ax: Axes, **kw: Any) -> None:
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(fontsize=8, loc=kw.pop("loc", "best"), framealpha=0.85, **kw)


def _get(res: RunResult, key: str) -> Array | None:
    a = res.records.get(key)
    return None if a is None else np.asarray(a, dtype=float)


def _lowpass(x: Array, fs: float, cutoff_hz: float) -> Array:
    """Zero-phase 4th-order Butterworth low-pass (for display)."""
    sos = signal.butter(4, cutoff_hz, fs=fs, output="sos")
    return np.asarray(signal.sosfiltfilt(sos, x))


def _measured_label(res: RunResult) -> str:
    res_mpa = res.config.params.sensors.pressure_resolution_MPa
    return f"measured ({res_mpa:g} MPa resolution)" if res_mpa else "measured"


def _headroom(ax: Axes, fraction: float = 0.25) -> None:
    """Extend the y range upwards so that a legend on top does not cover the data."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + fraction * (hi - lo))


def _window(t: Array, lo: float, hi: float) -> NDArray[np.bool_]:
    return (t >= lo) & (t <= hi)


def _mask(t: Array, w: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
    """The samples a window ``w`` selects; ``None``: all of them."""
    return np.ones(t.size, dtype=bool) if w is None else w


def _drive(res: RunResult) -> str:
    return DRIVE[res.config.mode]


def _sim(res: RunResult) -> bool:
    return res.metrics["run"]["source"] == "sim"


def _position_traces(ax: Axes, res: RunResult, w: NDArray[np.bool_] | None = None, *,
                     truth: bool = False) -> None:
    t = res.records["t"]
    w = _mask(t, w)
    lines = [("x_ref", "reference", REF, "-", 1.1), ("x_meas", "measured", MEAS, "-", 0.6),
             ("x_hat", "filtered", FILT, "-", 1.0)]
    for key, label, color, style, lw in lines:
        y = _get(res, key)
        if y is not None:
            ax.plot(t[w], y[w] * MM_PER_M, color=color, ls=style, lw=lw, label=label)
    model = res.data.get("model")
    if model is not None:
        ax.plot(t[w], model["x"][w] * MM_PER_M, color=MODEL, ls="--", lw=1.2, label="linear model")
    if truth and _sim(res):
        ax.plot(t[w], res.records["x"][w] * MM_PER_M, color=TRUTH, ls=":", lw=1.2, label="truth")
    ax.set_ylabel("position [mm]")


# --------------------------------------------------------------------------- captions
@functools.cache
def _captions() -> dict[str, Any]:
    text = resources.files(__package__).joinpath("captions.yaml").read_text(encoding="utf-8")
    return dict(yaml.safe_load(text))


def _captioned(fig: Figure, out: Path, key: str, heading: str | None = None, *,
               prefix: str = "", mode: str | None = None) -> FigureInfo:
    """Save a figure as ``<prefix><key>.png`` headed by ``heading``; its title and caption
    from ``captions.yaml``, the caption closed by the thesis figure it corresponds to (of
    the run's drive ``mode`` where the two drives' differ)."""
    text = _captions()[key]
    caption, thesis = text.get(f"{mode}_caption", text["caption"]), text.get("thesis")
    if isinstance(thesis, dict):
        thesis = thesis[mode]
    if thesis:
        caption = f"{caption} Cf. thesis Figure {thesis}."
    return FigureInfo(_save(fig, out, f"{prefix}{key}.png", heading), text["title"], caption)


def _run_figure(res: RunResult, fig: Figure, out: Path, prefix: str, key: str,
                heading: str | None = None) -> FigureInfo:
    """:func:`_captioned` for a figure of the run ``res``."""
    return _captioned(fig, out, key, heading, prefix=prefix, mode=res.config.mode)


# --------------------------------------------------------------------------- step
def _step_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    m = res.metrics["step"]
    edges = m["edges"]
    fig, axes = _figure(2, 1, height=7.2)
    ax = axes[0, 0]
    _position_traces(ax, res)
    ax.set_xlabel("time [s]")
    bw = m["design_bandwidth_hz"]
    ax.set_title(f"Step response of the {_drive(res)}, dominant pole -2\u03c0\u00b7{bw:g} rad/s",
                 fontsize=11)
    _headroom(ax)
    _legend(ax, ncol=4, loc="upper center")
    ax = axes[1, 0]
    rising = [e for e in edges if e["direction"] == "rising"] or edges
    edge = rising[0]
    t0 = edge["time_s"]
    span = min(max(6 * m["design_time_constant_s"], 0.3), 0.9 * (edges[1]["time_s"] - edges[0]
                                                                 ["time_s"]) if len(edges) > 1
               else 1.0)
    w = _window(t, t0 - 0.05, t0 + span)
    _position_traces(ax, res, w, truth=True)
    # 63.2 % level and the time constants (5.9)
    before = [e for e in edges if e["time_s"] < t0]
    x_start = (before[-1]["reference_m"] if before else float(res.records["x_hat"][0])) * MM_PER_M
    x_end = edge["reference_m"] * MM_PER_M
    level = x_start + 0.632 * (x_end - x_start)
    ax.axhline(level, color="grey", ls=":", lw=0.9)
    ax.axvline(t0 + m["design_time_constant_s"], color="grey", ls="--", lw=0.9,
               label=f"t = T = {m['design_time_constant_s'] * 1e3:.1f} ms (5.9)")
    if edge["time_constant_s"] is not None:
        ax.axvline(t0 + edge["time_constant_s"], color=MEAS, ls=":", lw=1.1,
                   label=f"63.2 % at {edge['time_constant_s'] * 1e3:.1f} ms (measured)")
    ax.set_xlabel("time [s]")
    ax.set_title("Detail: a rising edge (extension) with the 63.2 % level", fontsize=10)
    _legend(ax, loc="lower right")
    return _run_figure(res, fig, out, prefix, "step_response")


# --------------------------------------------------------------------------- sweeps
def _detail_rows(res: RunResult) -> list[tuple[str, NDArray[np.bool_] | None]]:
    t = res.records["t"]
    rows: list[tuple[str, NDArray[np.bool_] | None]] = [("whole test", None)]
    win = res.data.get("windows")
    if win:
        for key in ("low", "high"):
            lo, hi = win[key]
            f = win[f"f_{key}_hz"][0]
            w = _window(t, lo, hi)
            if np.count_nonzero(w) > 10:
                rows.append((f"detail around {f:g} Hz", w))
    return rows


def _detail_figure(rows: list[tuple[str, NDArray[np.bool_] | None]],
                   draw: Callable[[Axes, NDArray[np.bool_] | None], None], *, height: float,
                   ncol: int, legend_rows: int = 1) -> Figure:
    """One axis per row of :func:`_detail_rows` (whole test, detail views), drawn by
    ``draw(ax, window)``; the first ``legend_rows`` axes get headroom and a legend of
    ``ncol`` columns on top. ``height`` of the figure [in]."""
    fig, axes = _figure(len(rows), 1, height=height)
    for i, (label, w) in enumerate(rows):
        ax = axes[i, 0]
        draw(ax, w)
        ax.set_xlabel("time [s]")
        ax.set_title(label, fontsize=10)
        if i < legend_rows:
            _headroom(ax, 0.3)
            _legend(ax, ncol=ncol, loc="upper center")
    return fig


def _sweep_position_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    rows = _detail_rows(res)
    fig = _detail_figure(rows, lambda ax, w: _position_traces(ax, res, w, truth=w is not None),
                         height=2.9 * len(rows) + 0.6, legend_rows=2, ncol=5)
    return _run_figure(res, fig, out, prefix, "position",
                       f"Position response of the {_drive(res)} to the chirp")


def _filter_error_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    err = (res.records["x_meas"] - res.records["x_hat"]) * MM_PER_M
    truth_err = (res.records["x_hat"] - res.records["x"]) * MM_PER_M if _sim(res) else None
    rows = _detail_rows(res)

    def draw(ax: Axes, w: NDArray[np.bool_] | None) -> None:
        w = _mask(t, w)
        ax.plot(t[w], err[w], color=MEAS, lw=0.5, label="measured \u2212 filtered")
        if truth_err is not None:
            ax.plot(t[w], truth_err[w], color=TRUTH, lw=0.9,
                    label="filtered \u2212 truth (simulation)")
        ax.set_ylabel("error [mm]")

    fig = _detail_figure(rows, draw, height=max(4.2, 2.6 * len(rows) + 0.6), ncol=2)
    rms = res.metrics["filter"]["position_error_m"]["rms"] * MM_PER_M
    return _run_figure(res, fig, out, prefix, "filter_error",
                       f"Filter error of the {_drive(res)} (rms {rms:.3f} mm)")


def _pressure_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    fig, axes = _figure(2, 1, height=6.4, sharex=True)
    for ax, ch, label in ((axes[0, 0], "p_b", "chamber B (rod side)"),
                          (axes[1, 0], "p_a", "chamber A (cap side)")):
        for key, lab, color, style, lw in ((f"{ch}_meas", _measured_label(res), MEAS, "-", 0.5),
                                           (f"{ch}_hat", "filtered", FILT, "-", 1.1),
                                           (ch, "truth", TRUTH, "--", 1.1)):
            y = _get(res, key)
            if y is not None:
                ax.plot(t, y * MPA_PER_PA, color=color, ls=style, lw=lw, label=lab,
                        alpha=0.45 if key.endswith("_meas") else 1.0)
        ax.set_ylabel("pressure [MPa]")
        ax.set_title(label, fontsize=10)
        _headroom(ax, 0.3)
        _legend(ax, ncol=3, loc="upper center")
    axes[1, 0].set_xlabel("time [s]")
    return _run_figure(res, fig, out, prefix, "pressures",
                       f"Chamber pressures of the {_drive(res)}")


def _load_pressure_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    gamma = res.config.params.cylinder.gamma
    traces = []
    for pre, lab, color, style, lw in (("_meas", _measured_label(res), MEAS, "-", 0.5),
                                       ("_hat", "filtered", FILT, "-", 1.1),
                                       ("", "truth", TRUTH, "--", 1.1)):
        pa, pb = _get(res, f"p_a{pre}"), _get(res, f"p_b{pre}")
        if pa is not None and pb is not None:
            traces.append(((gamma * pa - pb) * MPA_PER_PA, lab, color, style, lw))
    model = res.data.get("model")
    if model is not None:
        traces.append((model["p_load"] * MPA_PER_PA, "linear model", MODEL, "--", 1.2))
    rows = _detail_rows(res) if res.data.get("windows") else [("whole test", None)]

    def draw(ax: Axes, w: NDArray[np.bool_] | None) -> None:
        w = _mask(t, w)
        for y, lab, color, style, lw in traces:
            ax.plot(t[w], y[w], color=color, ls=style, lw=lw, label=lab,
                    alpha=0.45 if lab.startswith("measured") else 1.0)
        ax.set_ylabel("load pressure [MPa]")

    fig = _detail_figure(rows, draw, height=max(4.2, 2.8 * len(rows) + 0.6), ncol=4)
    return _run_figure(res, fig, out, prefix, "load_pressure",
                       f"Load pressure \u03b3 p_A \u2212 p_B of the {_drive(res)}")


def _command_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    if res.config.mode == "pump":
        fig, axes = _figure(2, 1, height=6.0, sharex=True)
        for ax, j in ((axes[0, 0], 2), (axes[1, 0], 1)):
            cmd, meas = _get(res, f"n{j}_cmd"), _get(res, f"n{j}_meas")
            if meas is not None:
                ax.plot(t, meas / TWO_PI, color=MEAS, lw=0.6, label="measured")
            if cmd is not None:
                ax.plot(t, cmd / TWO_PI, color=FILT, lw=1.0, label="command")
            ax.set_ylabel(f"pump {j} speed [rev/s]")
            _headroom(ax, 0.2)
            _legend(ax, ncol=2, loc="upper center")
        axes[1, 0].set_xlabel("time [s]")
        title = ("Servomotor speeds (pump 2: the position loop; pump 1 = (\u03b3\u22121) n2 + "
                 "offset)")
        caption = ("Speed command (red) and measured speed (blue) of pump 2 and pump 1. Cf. "
                   "thesis Figure 5-21.")
    else:
        fig, axes = _figure(1, 1, height=4.0)
        ax = axes[0, 0]
        u = _get(res, "u")
        if u is not None:
            ax.plot(t, u, color=MEAS, lw=0.7, label="spool command")
        spool = _get(res, "spool" if _sim(res) else "spool_meas")
        if spool is not None:
            ax.plot(t, spool, color=FILT, lw=0.8, ls="--",
                    label="spool position" + (" (truth)" if _sim(res) else " (LVDT)"))
        ax.set_ylabel("spool [V]")
        ax.set_xlabel("time [s]")
        _headroom(ax, 0.2)
        _legend(ax, ncol=2, loc="upper center")
        title = "Valve spool command"
        caption = ("Spool command sent to the valve driver and the spool position. Cf. "
                   "thesis Figure 5-13.")
    return FigureInfo(_save(fig, out, f"{prefix}command.png", title), "Drive command", caption)


def _bode_axes(fig_rows: int) -> tuple[Figure, Any]:
    fig = Figure(figsize=(10.0, 2.6 * fig_rows + 0.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ratios = [2.2, 1.8, 1.0][:fig_rows]
    axes = fig.subplots(fig_rows, 1, sharex=True, squeeze=False,
                        gridspec_kw={"height_ratios": ratios})
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
        ax.tick_params(labelsize=9)
    return fig, axes


def _phase_limits(ax: Axes, lo: float, hi: float, *responses: Any) -> None:
    """Phase axis limits from the points inside the plotted band (10 deg margins)."""
    values = np.concatenate([r.phase_deg[(r.frequency_hz >= lo) & (r.frequency_hz <= hi)]
                             for r in responses])
    if values.size:
        ax.set_ylim(10 * math.floor(values.min() / 10) - 10, 10 * math.ceil(values.max() / 10) + 10)


def _closedloop_bode(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    fft, h1, model = res.data["fft"], res.data["h1"], res.data["model_fr"]
    fr = res.metrics["frequency_response"]
    fig, axes = _bode_axes(3)
    mag, ph, coh = axes[0, 0], axes[1, 0], axes[2, 0]
    mag.semilogx(fft.frequency_hz, fft.magnitude_db, ".", color=MEAS, ms=2.5,
                 label="measured, FFT ratio (Appendix C)")
    mag.semilogx(h1.frequency_hz, h1.magnitude_db, "-", color=H1, lw=1.4,
                 label="measured, H1 estimate")
    mag.semilogx(model.frequency_hz, model.magnitude_db, "-", color=FILT, lw=1.6,
                 label="model (4.24)/(4.45)")
    mag.axhline(-3, color="grey", ls="--", lw=0.9, label="\u22123 dB")
    mag.axvline(fr["design_bandwidth_hz"], color="grey", ls=":", lw=1.0,
                label=f"design {fr['design_bandwidth_hz']:g} Hz")
    if fr["bandwidth_hz"] is not None:
        mag.axvline(fr["bandwidth_hz"], color=MEAS, ls="--", lw=1.0,
                    label=f"measured \u22123 dB: {fr['bandwidth_hz']:.2f} Hz")
    lo, hi = fr["band_hz"]
    mag.set_xlim(lo, hi)
    mag.set_ylim(min(-12.0, float(np.nanmin(fft.magnitude_db)) - 1), 4.0)
    mag.set_ylabel("magnitude [dB]")
    _legend(mag, loc="lower left", ncol=2)
    ph.semilogx(fft.frequency_hz, fft.phase_deg, ".", color=MEAS, ms=2.5)
    ph.semilogx(h1.frequency_hz, h1.phase_deg, "-", color=H1, lw=1.4)
    ph.semilogx(model.frequency_hz, model.phase_deg, "-", color=FILT, lw=1.6)
    ph.set_ylabel("phase [deg]")
    _phase_limits(ph, lo, hi, fft, h1, model)
    if h1.coherence is not None:
        coh.semilogx(h1.frequency_hz, h1.coherence, "-", color=H1, lw=1.2)
    coh.set_ylim(0, 1.05)
    coh.set_ylabel("coherence [-]")
    coh.set_xlabel("frequency [Hz]")
    return _run_figure(res, fig, out, prefix, "bode",
                       f"Closed-loop frequency response X/X_ref of the {_drive(res)}, "
                       f"dominant pole -2\u03c0\u00b7{fr['design_bandwidth_hz']:g} rad/s")


def _openloop_signal(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    fig, axes = _figure(2, 1, height=6.2, sharex=True)
    axes[0, 0].plot(t, res.data["drive"], color=MEAS, lw=0.6)
    axes[0, 0].set_ylabel("drive voltage [V]")
    what = "servomotor 2 speed command" if res.config.mode == "pump" else "spool command"
    axes[0, 0].set_title(f"test signal ({what})", fontsize=10)
    axes[1, 0].plot(t, res.records["x_meas"] * MM_PER_M, color=MEAS, lw=0.6, label="measured")
    if _sim(res):
        axes[1, 0].plot(t, res.records["x"] * MM_PER_M, color=TRUTH, lw=0.8, ls="--", label="truth")
    axes[1, 0].set_ylabel("position [mm]")
    axes[1, 0].set_xlabel("time [s]")
    axes[1, 0].set_title("cylinder position", fontsize=10)
    _legend(axes[1, 0], ncol=2)
    return _run_figure(res, fig, out, prefix, "openloop_signal",
                       f"Open-loop test of the {_drive(res)}")


def _openloop_bode(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    fft, h1, models = res.data["fft"], res.data["h1"], res.data["models_fr"]
    ol = res.metrics["open_loop"]
    fig, axes = _bode_axes(2)
    mag, ph = axes[0, 0], axes[1, 0]
    mag.semilogx(fft.frequency_hz, fft.magnitude_db, ".", color=MEAS, ms=2.5,
                 label="measured, FFT ratio of dx/dt divided by j\u03c9")
    coherent = (h1.coherence >= 0.9) if h1.coherence is not None else np.ones(h1.frequency_hz.size,
                                                                              dtype=bool)
    h1_mag = np.where(coherent, h1.magnitude_db, np.nan)
    h1_phase = np.where(coherent, h1.phase_deg, np.nan)
    mag.semilogx(h1.frequency_hz, h1_mag, "-", color=H1, lw=1.3,
                 label="measured, H1 estimate (coherence \u2265 0.9)")
    colors = {"model": FILT, "extension": FILT, "retraction": "#7b3fbf"}
    eq = "(3.56)/s" if res.config.mode == "pump" else "(3.111)/s"
    for name, m in models.items():
        label = f"model {eq}" + ("" if name == "model" else f", {name}")
        mag.semilogx(m.frequency_hz, m.magnitude_db, "-", color=colors[name], lw=1.5,
                     label=label)
        ph.semilogx(m.frequency_hz, m.phase_deg, "-", color=colors[name], lw=1.5)
    mag.set_ylabel("magnitude [dB re 1 mm/V]")
    _legend(mag, loc="lower left")
    ph.semilogx(fft.frequency_hz, fft.phase_deg, ".", color=MEAS, ms=2.5)
    ph.semilogx(h1.frequency_hz, h1_phase, "-", color=H1, lw=1.3)
    ph.set_ylabel("phase [deg]")
    ph.set_xlabel("frequency [Hz]")
    mag.set_xlim(ol["band_hz"][0] / 2, 1000.0)
    slope = ol["low_frequency_slope_db_per_decade"]
    return _run_figure(res, fig, out, prefix, "openloop_bode",
                       f"Open-loop frequency response X/U of the {_drive(res)}"
                       + (f" (low-frequency slope {slope:.1f} dB/dec)"
                          if slope is not None else ""))


# --------------------------------------------------------------------------- energy
def _energy_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    t = res.records["t"]
    e = res.data["energy"]
    m = res.metrics["energy"]
    fig, axes = _figure(1, 2, height=4.4, width=11.0)
    ax, bar = axes[0, 0], axes[0, 1]
    if res.config.mode == "pump":
        series = [(e.power_1_W, "pump 1", MEAS), (e.power_2_W, "pump 2", FILT),
                  (e.total_power_W, "total", REF), (e.load_power_W, "load f_L v", TRUTH)]
        names = ["net input", "pumping only", "motoring", "leakage", "load (net)", "useful"]
        values = [m["input_j"], m["positive_input_j"], m["motoring_j"], m["leakage_loss_j"],
                  m["load_j"], m["useful_j"]]
    else:
        series = [(e.input_power_W, "supply input", REF), (e.relief_power_W, "relief", FILT),
                  (e.metering_power_W, "metering", H1), (e.load_power_W, "load f_L v", TRUTH)]
        names = ["input", "relief loss", "metering loss", "load (net)", "useful"]
        values = [m["input_j"], m["relief_loss_j"], m["metering_loss_j"], m["load_j"],
                  m["useful_j"]]
    step = max(1, t.size // 5000)
    for y, label, color in series:
        ax.plot(t[::step], np.asarray(y)[::step], color=color, lw=0.7, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("power [W]")
    ax.set_title("hydraulic power", fontsize=10)
    _legend(ax, ncol=2)
    colors = [REF if v >= 0 else "#999999" for v in values]
    bar.barh(names, [v or 0.0 for v in values], color=colors)
    for i, v in enumerate(values):
        bar.annotate(f"{(v or 0.0):.4g} J", (v or 0.0, i), fontsize=8, va="center",
                     ha="left" if (v or 0.0) >= 0 else "right",
                     xytext=(3 if (v or 0.0) >= 0 else -3, 0), textcoords="offset points")
    bar.invert_yaxis()
    bar.set_xlabel("energy [J]")
    eff = m.get("efficiency")
    bar.set_title("energy over the run" + (f" (useful/input {100 * eff:.2f} %)"
                                           if eff is not None else ""), fontsize=10)
    bar.margins(x=0.25)
    name = _save(fig, out, f"{prefix}energy.png",
                 f"Energy of the {_drive(res)} ({m['signals']} signals)")
    what = ("net pump energy (motoring counted negative), pumping-only energy, leakage loss"
            if res.config.mode == "pump" else
            "supply input and the relief and metering losses (2.11)-(2.12)")
    return FigureInfo(name, "Energy", f"Hydraulic power over time and the {what}, with the "
                                      f"mechanical energy to the load (section 2.1).")


# --------------------------------------------------------------------------- friction
def _friction_figures(res: RunResult, out: Path, prefix: str) -> list[FigureInfo]:
    fa = res.data["friction"]
    head = fa["measured"]
    m = res.metrics["friction"]
    t = res.records["t"]
    infos = []
    fig, axes = _figure(1, 1, height=4.2)
    ax = axes[0, 0]
    ax.plot(t, res.records["x_ref"] * MM_PER_M, color=MEAS, lw=0.8, label="reference")
    ax.plot(t, res.records["x_hat"] * MM_PER_M, color=FILT, lw=0.8, label="response (filtered)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    _headroom(ax, 0.2)
    _legend(ax, ncol=2, loc="upper center")
    kp = res.config.law.proportional_gain
    infos.append(_captioned(fig, out, "friction_signal",
                            f"Friction test signal and response (proportional controller "
                            f"K_p = {kp:g})", prefix=prefix))
    fig, axes = _figure(1, 1, height=5.2)
    ax = axes[0, 0]
    ax.plot(head.velocity_mm_per_s, head.friction_N, ".", color=MEAS, ms=1.5, alpha=0.5,
            label="(5.7), 10-sample means")
    ok = np.isfinite(head.bin_friction_N)
    ax.plot(head.bin_velocity_mm_per_s[ok], head.bin_friction_N[ok], "-", color=FILT, lw=1.6,
            label="mean of 40 velocity bins")
    ax.set_xlabel("velocity [mm/s]")
    ax.set_ylabel("friction force [N]")
    _legend(ax, loc="upper left")
    infos.append(_captioned(fig, out, "friction_scatter",
                            "Friction force against cylinder velocity (measured pressures)",
                            prefix=prefix))
    fig, axes = _figure(1, 1, height=5.2)
    ax = axes[0, 0]
    v = head.bin_velocity_mm_per_s
    ax.plot(v[ok], head.bin_friction_N[ok], "o-", color=MEAS, ms=4, lw=1.0,
            label=f"measured pressures: b = {head.viscous_N_s_per_mm:.3f} N s/mm")
    truth = fa.get("truth")
    if truth is not None:
        okt = np.isfinite(truth.bin_friction_N)
        ax.plot(truth.bin_velocity_mm_per_s[okt], truth.bin_friction_N[okt], "s-", color=TRUTH,
                ms=3, lw=0.9, label=f"true pressures: b = {truth.viscous_N_s_per_mm:.3f} N s/mm")
    vv = np.linspace(v[0], v[-1], 400)
    vv = vv[np.abs(vv) > 1e-9]
    ax.plot(vv, head.fitted_friction(vv), "--", color=FILT, lw=1.3,
            label=f"fit above {head.threshold_mm_per_s:g} mm/s: b v + F_c")
    b_par = m["parameters"]["b"]
    ax.plot(vv, b_par * vv, ":", color=REF, lw=1.0,
            label=f"rig parameter b = {b_par:g} N s/mm" + (" (simulated)" if _sim(res) else ""))
    for s in (-1, 1):
        ax.axvspan(s * head.threshold_mm_per_s, s * (abs(v[0]) + abs(v[-1])), color="grey",
                   alpha=0.06)
    ax.set_xlim(v[0] * 1.05, v[-1] * 1.05)
    ax.set_xlabel("velocity [mm/s]")
    ax.set_ylabel("mean friction force [N]")
    _legend(ax, loc="upper left")
    res_mpa = m["pressure_resolution_MPa"]
    infos.append(_captioned(fig, out, "friction_binned",
                            f"Mean friction force vs velocity (pressure resolution "
                            f"{res_mpa:g} MPa = {m['force_quantum_N']['chamber_a']:.0f} N "
                            f"on A_A)", prefix=prefix))
    fig, axes = _figure(1, 1, height=4.0)
    ax = axes[0, 0]
    tb = np.arange(head.inertial_N.size) * (10.0 / 1000.0)
    ax.plot(tb, head.inertial_N, color=MEAS, lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("body force m \u1e8d [N]")
    infos.append(_captioned(fig, out, "friction_inertia",
                            f"Body force due to acceleration (max "
                            f"{m['inertial_max_N']:.1f} N)", prefix=prefix))
    return infos


# --------------------------------------------------------------------------- identify
def _identify_figure(res: RunResult, out: Path, prefix: str) -> FigureInfo:
    rec = res.data["identify"]
    m = res.metrics["identified"]
    t = rec.t
    fig, axes = _figure(len(rec.names), 1, height=2.2 * len(rec.names) + 0.8, sharex=True)
    for j, (ax, name) in enumerate(zip(axes[:, 0], rec.names, strict=True)):
        value, std = rec.values[:, j], rec.std[:, j]
        ax.fill_between(t, value - 2 * std, value + 2 * std, color=FILT, alpha=0.2, lw=0,
                        label="\u00b12\u03c3")
        ax.plot(t, value, color=FILT, lw=1.2, label="estimate")
        if "truth" in m[name]:  # a step where the rig changed (--change)
            ax.plot(t, res.data["identify_truth"][:, j], color=TRUTH, lw=1.2, ls="--",
                    label="truth")
        ax.axhline(m[name]["initial"], color=REF, lw=0.8, ls=":", label="start")
        ax.set_ylabel(f"{name} [{m[name]['unit']}]", fontsize=8)
        _legend(ax, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    return _captioned(fig, out, "identified",
                      f"Online identification ({DRIVE[res.config.mode]}): estimates with "
                      f"\u00b12\u03c3 bands", prefix=prefix)


# --------------------------------------------------------------------------- per run
_SWEEP = (_sweep_position_figure, _filter_error_figure, _pressure_figure,
          _load_pressure_figure, _command_figure, _closedloop_bode, _energy_figure)
_STEP = (_step_figure, _pressure_figure, _load_pressure_figure, _command_figure,
         _energy_figure)
_OPEN = (_openloop_signal, _openloop_bode, _pressure_figure, _energy_figure)


def run_figures(res: RunResult, out: str | Path, *, prefix: str = "") -> list[FigureInfo]:
    """Draw the figures of one run into ``out`` (files ``<prefix><figure>.png``)."""
    out = Path(out)
    kind = res.spec.analysis
    makers: tuple[Callable[[RunResult, Path, str], FigureInfo], ...]
    if kind == "step":
        makers = _STEP
    elif kind == "closedloop":
        makers = _SWEEP
    elif kind == "openloop":
        makers = _OPEN
    elif kind == "friction":
        return _friction_figures(res, out, prefix) + [_pressure_figure(res, out, prefix)]
    elif kind == "identify":
        makers = (_identify_figure, _pressure_figure, _command_figure)
    else:
        return []  # hold runs are drawn together (experiment_figures)
    return [make(res, out, prefix) for make in makers]


# --------------------------------------------------------------------------- experiment
def _leakage_figures(results: list[RunResult], summary: dict[str, Any],
                     out: Path) -> list[FigureInfo]:
    holds = [r for r in results if r.spec.analysis == "hold"]
    infos = []
    fig, axes = _figure(len(holds), 1, height=2.3 * len(holds) + 0.8, sharex=True)
    for ax, r in zip(axes[:, 0], holds, strict=True):
        t = r.records["t"]
        h = r.metrics["hold"]
        for ch, color, mean in (("p_b", FILT, h["p_b_MPa"]), ("p_a", MEAS, h["p_a_MPa"])):
            ax.plot(t, r.records[f"{ch}_meas"] * MPA_PER_PA, color=color, lw=0.5,
                    label=f"{'A' if ch == 'p_a' else 'B'} measured (mean {mean:.2f} MPa)")
            lo, hi = h["window_s"]
            ax.plot([t[0] + lo, t[0] + hi], [mean, mean], color=REF, ls="--", lw=1.0)
            if _sim(r):
                ax.plot(t, r.records[ch] * MPA_PER_PA, color=TRUTH, lw=1.0,
                        label="truth" if ch == "p_a" else None)
        ax.set_ylabel("pressure [MPa]")
        ax.set_title(f"pressure sum set point {h['p_sum_setpoint_MPa']:g} MPa: n1 = "
                     f"{h['n1_rps']:.3f} rev/s, n2 = {h['n2_rps']:.3f} rev/s", fontsize=9)
        _legend(ax, ncol=2, loc="center right")
    axes[-1, 0].set_xlabel("time [s]")
    infos.append(_captioned(fig, out, "leakage_pressures",
                            "Steady-state chamber pressures with the cylinder held at rest "
                            "(dashed: the means used)"))
    fig, axes = _figure(1, 1, height=4.4)
    ax = axes[0, 0]
    for r in holds:
        t, x = r.records["t"], r.records["x_meas"]
        ok = np.isfinite(x)
        filled = np.interp(t, t[ok], x[ok])
        smooth = np.where(ok, _lowpass(filled, 1.0 / float(t[1] - t[0]), 5.0), np.nan)
        ref = r.records["x_ref"]
        ax.plot(t, (smooth - ref) * 1e6, lw=1.0,
                label=f"{r.metrics['hold']['p_sum_setpoint_MPa']:g} MPa")
    ax.axhline(0, color=REF, lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position \u2212 reference [\u00b5m]")
    _headroom(ax, 0.25)
    _legend(ax, ncol=len(holds), title="pressure sum", title_fontsize=8, loc="upper center")
    infos.append(_captioned(fig, out, "leakage_position",
                            "Cylinder held at rest: measured position (5 Hz zero-phase "
                            "low-pass) minus the reference"))
    fig, axes = _figure(1, 1, height=4.6)
    ax = axes[0, 0]
    params = holds[0].config.params
    ident = params.with_values({"pump_circuit": {
        "internal_leakage_mm3_per_s_MPa": max(summary["c_i"], 0.0),
        "external_leakage_a_mm3_per_s_MPa": max(summary["c_e"], 0.0),
        "external_leakage_b_mm3_per_s_MPa": max(summary["c_e"], 0.0)}})
    p_static = params.static_load_pressure_MPa
    sums = np.array([p["p_sum_MPa"] for p in summary["points"]])
    grid = np.linspace(0.0, max(sums.max() * 1.15, 1.0), 50)
    n = np.array([pump_offset_speeds(ident, s, p_static=p_static) for s in grid])
    ax.plot(sums, [p["n1_rps"] for p in summary["points"]], "o", color=MEAS, ms=7,
            label="n1 held at rest")
    ax.plot(sums, [p["n2_rps"] for p in summary["points"]], "s", color=FILT, ms=7,
            label="n2 held at rest")
    ax.plot(grid, n[:, 0], "-", color=MEAS, lw=1.0, label="(3.36) with the identified C_i, C_e")
    ax.plot(grid, n[:, 1], "-", color=FILT, lw=1.0, label="(3.32) with the identified C_i, C_e")
    ax.axhline(0, color="grey", lw=0.6)
    ax.set_xlabel("chamber pressure sum [MPa]")
    ax.set_ylabel("pump speed [rev/s]")
    _legend(ax, loc="center left")
    infos.append(_captioned(fig, out, "leakage_speeds",
                            f"Offset speeds against pressure sum: C_i = "
                            f"{summary['c_i']:.0f}, C_e = {summary['c_e']:.0f} "
                            f"mm\u00b3/(s MPa)"))
    return infos


def _compare_figures(results: list[RunResult], summary: dict[str, Any],
                     out: Path) -> list[FigureInfo]:
    infos = []
    runs = {(r.config.mode, r.spec.analysis): r for r in results
            if OPTIONS_TAG not in r.spec.name}  # the plain model's runs
    colors = {"pump": MEAS, "valve": FILT}
    fig, axes = _figure(1, 2, height=4.6, width=11.5)
    for mode in ("pump", "valve"):
        r = runs[(mode, "step")]
        t = r.records["t"]
        edges = r.metrics["step"]["edges"]
        rising = [e for e in edges if e["direction"] == "rising"] or edges
        t0 = rising[0]["time_s"]
        w = _window(t, t0 - 0.05, t0 + 0.6)
        if mode == "pump":
            axes[0, 0].plot(t, r.records["x_ref"] * MM_PER_M, color=REF, lw=1.0, label="reference")
            axes[0, 1].plot(t[w] - t0, r.records["x_ref"][w] * MM_PER_M, color=REF, lw=1.0,
                            label="reference")
            if r.data.get("model") is not None:
                axes[0, 1].plot(t[w] - t0, r.data["model"]["x"][w] * MM_PER_M, color=MODEL, ls="--",
                                lw=1.2, label="linear model")
        axes[0, 0].plot(t, r.data["smoothed"] * MM_PER_M, color=colors[mode], lw=0.8,
                        label=f"{mode} drive (measured)")
        axes[0, 1].plot(t[w] - t0, r.data["smoothed"][w] * MM_PER_M, color=colors[mode], lw=1.1,
                        label=f"{mode}: T63 = {summary[mode]['step']['time_constant_s'] * 1e3:.0f}"
                              f" ms")
    axes[0, 0].set_xlabel("time [s]")
    axes[0, 1].set_xlabel("time after the edge [s]")
    _headroom(axes[0, 0], 0.2)
    _legend(axes[0, 0], loc="upper center", ncol=3)
    axes[0, 1].set_ylabel("position [mm]")
    _legend(axes[0, 1], loc="lower right")
    axes[0, 0].set_ylabel("position [mm]")
    infos.append(_captioned(fig, out, "compare_step",
                            "The same step on both drives (measured position, zero-phase "
                            "smoothed)"))
    fig, axes = _bode_axes(2)
    for mode in ("pump", "valve"):
        r = runs[(mode, "closedloop")]
        fft, model = r.data["fft"], r.data["model_fr"]
        bw = summary[mode]["bandwidth_hz"]
        axes[0, 0].semilogx(fft.frequency_hz, fft.magnitude_db, ".", color=colors[mode], ms=2,
                            label=f"{mode} drive" + (f" (\u22123 dB at {bw:.2f} Hz)" if bw
                                                     else ""))
        axes[1, 0].semilogx(fft.frequency_hz, fft.phase_deg, ".", color=colors[mode], ms=2)
    model = runs[("pump", "closedloop")].data["model_fr"]
    axes[0, 0].semilogx(model.frequency_hz, model.magnitude_db, "-", color=REF, lw=1.3,
                        label="model (4.24) = (4.45)")
    axes[1, 0].semilogx(model.frequency_hz, model.phase_deg, "-", color=REF, lw=1.3)
    axes[0, 0].axhline(-3, color="grey", ls="--", lw=0.9)
    lo, hi = runs[("pump", "closedloop")].metrics["frequency_response"]["band_hz"]
    axes[0, 0].set_xlim(lo, hi)
    _phase_limits(axes[1, 0], lo, hi, model, *(runs[(m, "closedloop")].data["fft"]
                                               for m in ("pump", "valve")))
    axes[0, 0].set_ylim(-12, 4)
    axes[0, 0].set_ylabel("magnitude [dB]")
    axes[1, 0].set_ylabel("phase [deg]")
    axes[1, 0].set_xlabel("frequency [Hz]")
    _legend(axes[0, 0], loc="lower left")
    infos.append(_captioned(fig, out, "compare_bode",
                            "Closed-loop frequency response of both drives (FFT ratio, "
                            "Appendix C)"))
    fig, axes = _figure(1, 2, height=4.8, width=11.5)
    ax, eff = axes[0, 0], axes[0, 1]
    p, v = summary["pump"]["energy"], summary["valve"]["energy"]
    labels = ["pump: net input", "pump: leakage", "pump: useful", "valve: input",
              "valve: relief loss", "valve: metering loss", "valve: useful"]
    values = [p["input_j"], p["leakage_loss_j"], p["useful_j"], v["input_j"], v["relief_loss_j"],
              v["metering_loss_j"], v["useful_j"]]
    bar_colors = [MEAS] * 3 + [FILT] * 4
    ax.barh(labels, [max(x or 0.0, 1e-3) for x in values], color=bar_colors)
    for i, x in enumerate(values):
        ax.annotate(f"{(x or 0.0):.4g} J", (max(x or 0.0, 1e-3), i), fontsize=8, va="center",
                    xytext=(3, 0), textcoords="offset points")
    ax.set_xscale("log")
    ax.invert_yaxis()
    ax.margins(x=0.3)
    ax.set_xlabel("energy over the chirp [J] (log scale)")
    cp = summary["cp_valve_limit"]
    names = ["pump drive", "valve drive", "CP valve circuit\nmaximum (2.10)"]
    fractions = [(p["efficiency"] or 0.0) * 100, (v["efficiency"] or 0.0) * 100,
                 cp["max_efficiency"] * 100]
    eff.bar(names, fractions, color=[MEAS, FILT, "#999999"])
    for i, x in enumerate(fractions):
        eff.annotate(f"{x:.2f} %", (i, x), ha="center", fontsize=9, xytext=(0, 3),
                     textcoords="offset points")
    eff.set_ylabel("useful / input energy [%]")
    eff.set_ylim(0, max(fractions) * 1.2)
    ratio = summary.get("valve_to_pump_energy_ratio")
    infos.append(_captioned(fig, out, "compare_energy",
                            "Energy of the same closed-loop task"
                            + (f": the valve drive takes {ratio:.0f} times the pump "
                            f"drive's input" if ratio else "")))
    return infos


def experiment_figures(kind: str, results: list[RunResult], summary: dict[str, Any],
                       out: str | Path) -> list[FigureInfo]:
    """Figures spanning the runs of an experiment (leakage, compare); ``[]`` otherwise."""
    out = Path(out)
    if kind == "leakage":
        return _leakage_figures(results, summary, out)
    if kind == "compare":
        return _compare_figures(results, summary, out)
    return []
