"""The report page: one self-contained HTML file (inline CSS) linking the PNG figures.

Sections: the run settings; the headline results next to the thesis' published values
(:mod:`hydro_analysis.report.published`); then per run a data-quality line
(dropped samples from the stamp reports, saturated commands, estimator events, wall
time), its metrics tables and its figures with captions naming the thesis figure they
correspond to.
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any

from hydro_analysis.evaluate import RunResult
from hydro_analysis.report.figures import FigureInfo
from hydro_analysis.report.published import published
from hydro_analysis.runspec import ExperimentPlan
from hydro_controller.references import CHIRP_FRACTION, Reference

__all__ = ["write_report", "describe_reference"]

TITLES = {"step": "Step response (5.2, 5.3)", "closedloop": "Closed-loop frequency response "
          "(5.4.3, 5.4.5)", "openloop": "Open-loop frequency response (5.4.2, 5.4.4)",
          "leakage": "Pump leakage identification (5.1.1)",
          "friction": "Cylinder friction identification (5.1.2)",
          "compare": "Comparison of the pump and the valve drive (5.5)",
          "identify": "Online identification (beyond the thesis: 6.3)"}
CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1150px;color:#222;line-height:1.4;padding:0 1em}
h1{font-size:1.6em;border-bottom:2px solid #1f5fbf;padding-bottom:.2em}
h2{font-size:1.3em;margin-top:1.8em;border-bottom:1px solid #ccc}
h3{font-size:1.1em;margin-top:1.4em}
table{border-collapse:collapse;margin:.6em 0 1em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#eef2f8}
td:first-child,th:first-child{text-align:left}
td.thesis{color:#7a4b00;background:#fff8ec}
.quality{background:#f4f6f4;border-left:4px solid #2ca02c;padding:.4em .8em;font-size:.92em}
.quality.warn{border-left-color:#d62728;background:#fbf1f1}
.note{color:#555;font-size:.92em}
figure{margin:1.2em 0}
figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#444;margin-top:.3em}
"""


def _e(text: Any) -> str:
    return html.escape(str(text))


def _num(value: Any, digits: int = 3, scale: float = 1.0) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_num(v, digits, scale) for v in value) + "]"
    if isinstance(value, str):
        return _e(value)
    v = float(value) * scale
    if v == 0:
        return "0"
    if abs(v) >= 10 ** digits or abs(v) < 10 ** -(digits - 1):
        return f"{v:.{digits}g}"
    return f"{v:.{max(0, digits - 1 - int(math.floor(math.log10(abs(v)))))}f}"


def _table(header: list[str], rows: list[list[str]], *, thesis_column: int | None = None) -> str:
    out = ["<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        cells = []
        for i, c in enumerate(row):
            cls = ' class="thesis"' if i == thesis_column else ""
            cells.append(f"<td{cls}>{c}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _law(cfg: Any) -> str:
    """The control law of a run, in words."""
    law = cfg.law
    if law.law == "proportional":
        return f"proportional, K_p = {law.proportional_gain:g}"
    if law.law == "open_loop":
        return "open loop"
    return f"state feedback, design bandwidth {law.bandwidth_hz:g} Hz"


def describe_reference(ref: Reference) -> str:
    """One line for a reference signal (mm / V, Hz, s)."""
    u = ref.unit
    if ref.kind == "constant":
        return f"constant {ref.offset:g} {u}"
    if ref.kind == "step":
        return (f"square wave \u00b1{ref.amplitude:g} {u} at {ref.frequency:g} Hz around "
                f"{ref.offset:g} {u}")
    if ref.kind == "sine":
        return f"sine {ref.amplitude:g} {u} at {ref.frequency:g} Hz around {ref.offset:g} {u}"
    if ref.kind == "step_chirp":
        return (f"square wave \u00b1{ref.amplitude:g} {u} at {ref.frequency:g} Hz plus a sweep "
                f"{CHIRP_FRACTION * ref.amplitude:g} {u}, {ref.f0:g} \u2192 {ref.f1:g} Hz over "
                f"{ref.duration:g} s, around {ref.offset:g} {u}")
    decay = f", decaying with \u03c4 = {ref.tau:.4g} s" if math.isfinite(ref.tau) else ""
    return (f"sweep {ref.amplitude:g} {u}{decay}, {ref.f0:g} \u2192 {ref.f1:g} Hz over "
            f"{ref.duration:g} s around {ref.offset:g} {u}")


def _quality(res: RunResult, launch: dict[str, Any] | None) -> str:
    q = res.metrics["data_quality"]
    parts = []
    if q["dropped_samples"] is None:
        parts.append("no stamp reports (records not from a bag)")
    else:
        topics = q["dropped_by_topic"]
        parts.append(f"{q['dropped_samples']} dropped samples"
                     + (f" ({', '.join(f'{_e(t)}: {n}' for t, n in topics.items())})"
                        if topics else " on all topics")
                     + f", {q['duplicates']} duplicates, {q['out_of_order']} out of order")
    sat = q["saturated_samples"]
    parts.append(f"saturated commands: {'–' if sat is None else sat}"
                 + (f" (controller counted {q['controller_saturated']})"
                    if q["controller_saturated"] is not None else ""))
    if q["controller_gain_switches"]:
        parts.append(f"gain switches {q['controller_gain_switches']}")
    if q["estimator_skipped_updates"] is not None:
        parts.append(f"estimator skipped updates {q['estimator_skipped_updates']}")
    if launch:
        wall = launch.get("wall_time_s")
        if wall:
            parts.append(f"run wall time {wall:.1f} s "
                         f"({q['samples'] / wall:.0f} samples/s, {launch.get('clock', '')} clock)")
    warn = bool(q["dropped_samples"]) or bool(sat)
    worst = q["max_dropped_per_topic"] or 0
    verdict = ""
    if worst > 0.05 * q["samples"]:
        verdict = (f" <b>{100 * worst / q['samples']:.0f} % of a topic's samples are missing "
                   f"(filled by interpolation): the results of this run are unreliable.</b>")
    elif worst:
        verdict = (" Missing samples are interpolated for the spectra and energies, left out "
                   "of the filter statistics and step edges; a missing reference sample is "
                   "restored from the known test signal.")
    return (f'<p class="quality{" warn" if warn else ""}"><b>Data quality</b> '
            f'({res.metrics["run"]["samples"]} samples, source {res.metrics["run"]["source"]}): '
            + "; ".join(parts) + "." + verdict + "</p>")


def _gains_table(res: RunResult) -> str:
    g = res.metrics.get("gains") or {}
    if not g:
        return ""
    mode = res.config.mode
    bw = res.config.law.bandwidth_hz
    sec = "step" if res.spec.analysis == "step" else "closedloop"
    pub = published(sec, mode)
    rows = []
    for key in ("pump", "extension", "retraction"):
        if key not in g:
            continue
        thesis = pub.get("gains" if key == "pump" else f"gains_{key}")
        if isinstance(thesis, dict):
            thesis = thesis.get(bw)
        if res.config.law.law == "proportional":
            thesis = None
        rows.append([_e(key), _num(g[key], 4), _num(thesis, 4) if thesis else "–"])
    return ("<p>Gains K on [x \u2212 x_ref, \u1e8b, p_L] (rev/(s mm), rev/(s mm/s), rev/(s MPa) "
            "or V/mm, V/(mm/s), V/MPa); slowest closed-loop pole "
            f"{_num(g.get('dominant_pole_hz'))} Hz. The thesis' signs are as printed (its "
            "tables disagree on the sign of the pressure gain):</p>"
            + _table(["gain set", "ours", "thesis"], rows, thesis_column=2))


def _energy_table(res: RunResult) -> str:
    e = res.metrics["energy"]
    if res.config.mode == "pump":
        keys = [("input_j", "net pump energy (motoring negative) [J]"),
                ("positive_input_j", "pumping-only energy [J]"),
                ("motoring_j", "motoring energy [J]"), ("leakage_loss_j", "leakage loss [J]"),
                ("load_j", "net energy to the load [J]"), ("useful_j", "useful (f_L v > 0) [J]"),
                ("efficiency", "useful / net input"),
                ("mean_input_power_w", "mean input power [W]"),
                ("balance_residual_j", "energy balance residual [J]")]
    else:
        keys = [("input_j", "supply input [J]"), ("relief_loss_j", "relief valve loss [J]"),
                ("metering_loss_j", "metering (throttling) loss [J]"),
                ("load_j", "net energy to the load [J]"), ("useful_j", "useful (f_L v > 0) [J]"),
                ("efficiency", "useful / input"),
                ("relief_fraction", "relief loss / input"),
                ("metering_fraction", "metering loss / input"),
                ("cp_max_efficiency", "CP circuit maximum (2.10)"),
                ("mean_input_power_w", "mean input power [W]"),
                ("balance_residual_j", "energy balance residual [J]")]
    rows = [[_e(label), _num(e.get(k), 4)] for k, label in keys]
    return f"<p>Energy ({_e(e['signals'])} signals):</p>" + _table(["quantity", "value"], rows)


def _step_tables(res: RunResult) -> str:
    s = res.metrics["step"]
    sigs = [k for k in ("measured", "filtered", "model", "truth") if k in s["by_signal"]]
    pub = published("step", res.config.mode)
    bw = s["design_bandwidth_hz"]
    thesis_t = (pub.get("time_constant_s") or {}).get(bw)
    thesis_e = (pub.get("steady_state_error_mm") or {}).get(bw)
    thesis_o = (pub.get("overshoot_pct") or {}).get(bw)
    rows_def = [("time constant (63.2 %) [ms]", "time_constant_s", 1e3,
                 thesis_t and thesis_t * 1e3),
                ("  rising edges [ms]", ("rising", "time_constant_s"), 1e3, None),
                ("  falling edges [ms]", ("falling", "time_constant_s"), 1e3, None),
                ("rise time 10-90 % [ms]", "rise_time_s", 1e3, None),
                ("settling time 2 % [ms]", "settling_time_s", 1e3, None),
                ("overshoot (mean) [%]", "overshoot_pct", 1.0, thesis_o),
                ("overshoot (max) [%]", "max_overshoot_pct", 1.0, None),
                ("steady-state error (mean) [mm]", "steady_state_error_m", 1e3, None),
                ("|steady-state error| (max) [mm]", "max_abs_steady_state_error_m", 1e3,
                 thesis_e)]
    rows = []
    for label, key, scale, thesis in rows_def:
        row = [_e(label).replace("  ", "&nbsp;&nbsp;")]
        for sig in sigs:
            d = s["by_signal"][sig]
            v = d[key[0]][key[1]] if isinstance(key, tuple) else d[key]
            row.append(_num(v, 3, scale))
        row.append(_num(thesis) if thesis is not None else "–")
        rows.append(row)
    head = (f"<p>Design: dominant pole \u22122\u03c0\u00b7{bw:g} rad/s, T = 1/(2\u03c0f) = "
            f"{s['design_time_constant_s'] * 1e3:.1f} ms (5.9); measured T63/T = "
            f"{_num(s['time_constant_ratio'])}. Columns: {', '.join(sigs)} position "
            f"({_e(s['signal'])} for 'measured')."
            + (f" {s['edges_skipped_for_dropped_samples']} edge(s) left out: more than 1 % of "
               f"their measured samples were dropped." if s.get("edges_skipped_for_dropped_samples")
               else "")
            + f" Thesis: {_e(pub.get('note', ''))}</p>")
    return head + _table(["metric", *sigs, "thesis"], rows, thesis_column=len(sigs) + 1)


def _closedloop_tables(res: RunResult) -> str:
    fr, f = res.metrics["frequency_response"], res.metrics["filter"]
    pub = published("closedloop", res.config.mode)
    rows = [["\u22123 dB bandwidth, FFT ratio (Appendix C) [Hz]", _num(fr["bandwidth_hz"]),
             _num(pub.get("bandwidth_hz"))],
            ["\u22123 dB bandwidth, H1 [Hz]", _num(fr["bandwidth_h1_hz"]), "–"],
            ["\u22123 dB bandwidth, model (4.24)/(4.45) [Hz]", _num(fr["model_bandwidth_hz"]),
             "–"],
            ["design bandwidth [Hz]", _num(fr["design_bandwidth_hz"]), "5"],
            ["magnitude at the design bandwidth, H1 [dB]",
             _num(fr.get("magnitude_at_design_db")), "\u22123"],
            ["phase at the design bandwidth, H1 / model [deg]",
             f"{_num(fr.get('phase_at_design_deg'))} / {_num(fr.get('model_phase_at_design_deg'))}",
             "–"],
            ["coherence, min / mean", f"{_num(fr['coherence_min'])} / {_num(fr['coherence_mean'])}",
             "–"]]
    out = _table(["frequency response", "ours", "thesis"], rows, thesis_column=2)
    fl, fh = f["window_frequency_hz"]["low"], f["window_frequency_hz"]["high"]
    rows = [["measured \u2212 filtered, whole test: rms / max [mm]",
             f"{_num(f['position_error_m']['rms'], 3, 1e3)} / "
             f"{_num(f['position_error_m']['max_abs'], 3, 1e3)}", "–"]]
    for key, fq in (("low", fl), ("high", fh)):
        st = f.get(f"position_error_{key}_m")
        if st:
            rows.append([f"measured \u2212 filtered near {fq:g} Hz: rms / max [mm]",
                         f"{_num(st['rms'], 3, 1e3)} / {_num(st['max_abs'], 3, 1e3)}",
                         f"about {_num(pub.get(f'filter_error_{key}_mm'))}"])
        tr = f.get(f"truth_error_{key}_m")
        if tr:
            rows.append([f"filtered \u2212 truth near {fq:g} Hz: rms / max [mm]",
                         f"{_num(tr['rms'], 3, 1e3)} / {_num(tr['max_abs'], 3, 1e3)}", "–"])
    truth = f.get("truth")
    if truth:
        rows += [["position rms error against truth: measured / filtered [mm]",
                  f"{_num(truth['position_measured_m']['rms'], 3, 1e3)} / "
                  f"{_num(truth['position_filtered_m']['rms'], 3, 1e3)}", "–"],
                 ["velocity estimate rms error [mm/s]",
                  _num(truth["velocity_m_per_s"]["rms"], 3, 1e3), "–"],
                 ["p_A rms error: measured / filtered [MPa]",
                  f"{_num(truth['p_a_measured_MPa']['rms'])} / "
                  f"{_num(truth['p_a_filtered_MPa']['rms'])}", "–"],
                 ["p_B rms error: measured / filtered [MPa]",
                  f"{_num(truth['p_b_measured_MPa']['rms'])} / "
                  f"{_num(truth['p_b_filtered_MPa']['rms'])}", "–"]]
    p = res.metrics["pressures_MPa"]
    rows.append(["mean chamber pressures p_A / p_B [MPa]",
                 f"{_num(p['p_a_mean'])} / {_num(p['p_b_mean'])}",
                 f"{_num(pub.get('p_a_MPa'))} / {_num(pub.get('p_b_MPa'))}"
                 if "p_a_MPa" in pub else "–"])
    rows.append(["tracking error rms [mm]", _num(res.metrics["tracking_error_m"]["rms"], 3, 1e3),
                 "–"])
    out += _table(["filter and tracking (4.5.5.1, Figures 5-19/5-29)", "ours", "thesis"], rows,
                  thesis_column=2)
    note = pub.get("note", "")
    return out + (f'<p class="note">Thesis: {_e(note)}</p>' if note else "")


def _openloop_tables(res: RunResult) -> str:
    o = res.metrics["open_loop"]
    pub = published("openloop", res.config.mode)
    rows = [["low-frequency slope [dB/decade]", _num(o["low_frequency_slope_db_per_decade"]),
             _num(pub.get("slope_db_per_decade"))],
            ["model natural frequency [Hz]", _num(list(o["model_natural_frequency_hz"].values())),
             _num(pub.get("natural_frequency_hz"))],
            ["closest model (rms magnitude error)", _e(o["closest_model"]) + " ("
             + ", ".join(f"{_e(k)} {_num(v)} dB" for k, v in o["model_error_db_rms"].items()) + ")",
             "retraction at low frequency" if res.config.mode == "valve" else "–"],
            ["position drift over the test [mm]", _num(o["position_drift_m"], 3, 1e3), "–"]]
    out = _table(["open loop", "ours", "thesis"], rows, thesis_column=2)
    models = [k for k in next(iter(o["magnitude_db_at"].values()), {}) if k != "fft"]
    rows = [[f"{f} Hz", _num(v["fft"]), *[_num(v[k]) for k in models]]
            for f, v in o["magnitude_db_at"].items()]
    out += _table(["magnitude [dB re mm/V]", "measured (FFT)", *models], rows)
    return out + f'<p class="note">Thesis: {_e(pub.get("note", ""))}</p>'


def _friction_tables(res: RunResult) -> str:
    f = res.metrics["friction"]
    pub = published("friction", "pump")
    sigs = list(f["by_signal"])
    labels = [("b [N s/mm]", "b", pub.get("b")),
              ("b, extension bins [N s/mm]", "b_extension", None),
              ("b, retraction bins [N s/mm]", "b_retraction", None),
              ("Coulomb level, extension [N]", "coulomb_extension_N", None),
              ("Coulomb level, retraction [N]", "coulomb_retraction_N", None),
              ("low-speed peak, extension [N]", "peak_extension_N", None),
              ("low-speed peak, retraction [N]", "peak_retraction_N", None)]
    rows = [[_e(lab), *[_num(f["by_signal"][s][k]) for s in sigs],
             _num(th) if th is not None else "–"] for lab, k, th in labels]
    out = (f"<p>Columns: the identification on the measured pressures (the thesis' method), on "
           f"the filtered pressures and, in simulation, on the true pressures; all with the "
           f"estimated velocity. Rig parameters: b = {f['parameters']['b']:g} N s/mm, Coulomb "
           f"{f['parameters']['coulomb_N']:g} N, static {f['parameters']['static_N']:g} N.</p>"
           + _table(["friction (5.7)", *sigs, "thesis"], rows, thesis_column=len(sigs) + 1))
    q = f["force_quantum_N"]
    text = (f"Pressure transducer resolution {f['pressure_resolution_MPa']:g} MPa: the load force "
            f"p_A A_A \u2212 p_B A_B moves in steps of {q['chamber_a']:.0f} N (chamber A) and "
            f"{q['chamber_b']:.0f} N (chamber B).")
    bias = f.get("measurement_bias")
    if bias:
        text += (f" Measured against true pressures: \u0394b = {_num(bias['b'])} N s/mm "
                 f"({_num(100 * bias['b_relative'])} %), \u0394F_c = "
                 f"{_num(bias['coulomb_extension_N'])} / {_num(bias['coulomb_retraction_N'])} N "
                 f"(extension / retraction) — the cost of the transducers' resolution and noise.")
        if f["pressure_resolution_MPa"] > 0.05:
            text += (" A parameter file with sensors.pressure_resolution_MPa: 0.02 (the card's "
                     "resolution) shows the identification without the rounding.")
    text += (f" Largest body force m\u1e8d: {_num(f['inertial_max_N'])} N (thesis: about "
             f"{_num(pub.get('inertial_max_N'))} N).")
    return out + f'<p class="note">{text}</p>'


def _leakage_section(summary: dict[str, Any]) -> str:
    pub = published("leakage", "pump")
    m = summary["methods"]
    rows = [["flow balance (3.31), (3.35), least squares", _num(m["flow_balance"]["c_i"], 4),
             _num(m["flow_balance"]["c_e"], 4)],
            ["speed ratio (5.1)-(5.4), mean of the points", _num(m["speed_ratio"]["c_i"], 4),
             _num(m["speed_ratio"]["c_e"], 4)]]
    if "flow_balance_truth" in m:
        rows.append(["flow balance on the true pressures (simulation)",
                     _num(m["flow_balance_truth"]["c_i"], 4),
                     _num(m["flow_balance_truth"]["c_e"], 4)])
    rows.append(["rig parameters" + (" (the simulator's truth)" if "relative_error" in summary
                                     else " (assumed)"),
                 _num(summary["parameters"]["c_i"], 4), _num(summary["parameters"]["c_e"], 4)])
    rows.append(['<span class="thesis">thesis (5.5)-(5.6)</span>', _num(pub["c_i"]),
                 _num(pub["c_e"])])
    out = _table(["method", "C_i [mm\u00b3/(s MPa)]", "C_e [mm\u00b3/(s MPa)]"], rows)
    if "relative_error" in summary:
        r = summary["relative_error"]
        out += (f"<p>Headline (flow balance) against the simulator's coefficients: C_i "
                f"{_num(100 * r['c_i'])} %, C_e {_num(100 * r['c_e'])} %. The speed-ratio "
                f"method of the thesis neglects the static load pressure m g / A_B, which "
                f"biases it on a vertical rig. The gap to the true-pressure row is the "
                f"transducers' resolution: each settled mean is rounded by up to a few "
                f"hundredths of a MPa at 0.4 MPa resolution, differently at each pressure "
                f"sum — several sums average it out, the card's 0.02 MPa removes it.</p>")
    rows = []
    for p in summary["points"]:
        sr = p["speed_ratio"]
        rows.append([_num(p["p_sum_setpoint_MPa"]), _num(p["p_a_MPa"], 4), _num(p["p_b_MPa"], 4),
                     _num(p["p_sum_MPa"], 4), _num(p["n1_rps"], 4), _num(p["n2_rps"], 4),
                     _num(p["beta"], 4), _num(sr.get("c_i"), 4), _num(sr.get("c_e"), 4),
                     _num(p["position_drift_m"], 3, 1e3)])
    rows.append([_e("thesis (one point)"), _num(pub["p_a_MPa"]), _num(pub["p_b_MPa"]),
                 _num(pub["p_a_MPa"] + pub["p_b_MPa"]), _num(pub["n1o_rps"]),
                 _num(pub["n2o_rps"]), _num(pub["n1o_rps"] / pub["n2o_rps"]), "–", "–",
                 "2 in 33 s"])
    out += _table(["p_sum set [MPa]", "p_A [MPa]", "p_B [MPa]", "sum [MPa]", "n1 [rev/s]",
                   "n2 [rev/s]", "\u03b2", "C_i (5.3)-(5.4)", "C_e (5.4)", "drift [mm]"], rows)
    return out + (f'<p class="note">Speeds: {_e(summary["points"][0]["speed_source"])} pump '
                  f'speeds averaged over the settled second half of each hold run. Thesis: '
                  f'{_e(pub["note"])}.</p>')


def _compare_section(summary: dict[str, Any]) -> str:
    p, v = summary["pump"], summary["valve"]
    pp, pv = published("closedloop", "pump"), published("closedloop", "valve")
    sp, sv = published("step", "pump"), published("step", "valve")
    rows = [["\u22123 dB bandwidth (FFT) [Hz]", _num(p["bandwidth_hz"]), _num(v["bandwidth_hz"]),
             f"{_num(pp.get('bandwidth_hz'))} / {_num(pv.get('bandwidth_hz'))}"],
            ["\u22123 dB bandwidth (H1) [Hz]", _num(p["bandwidth_h1_hz"]),
             _num(v["bandwidth_h1_hz"]), "–"],
            ["step time constant (63.2 %) [ms]", _num(p["step"]["time_constant_s"], 3, 1e3),
             _num(v["step"]["time_constant_s"], 3, 1e3),
             f"{_num(sp['time_constant_s'].get(2.0), 3, 1e3)} (design) / "
             f"{_num(sv['time_constant_s'].get(2.0), 3, 1e3)}"],
            ["  design T = 1/(2\u03c0f) [ms]", _num(p["step"]["design_time_constant_s"], 3, 1e3),
             _num(v["step"]["design_time_constant_s"], 3, 1e3), "79.5"],
            ["step overshoot [%]", _num(p["step"]["overshoot_pct"]),
             _num(v["step"]["overshoot_pct"]), "–"],
            ["steady-state error (mean) [mm]", _num(p["step"]["steady_state_error_m"], 3, 1e3),
             _num(v["step"]["steady_state_error_m"], 3, 1e3),
             f"{_num(sp['steady_state_error_mm'].get(2.0))} / –"],
            ["filter error rms (chirp) [mm]", _num(p["filter_error_rms_m"], 3, 1e3),
             _num(v["filter_error_rms_m"], 3, 1e3), "–"],
            ["input energy (chirp) [J]", _num(p["energy"]["input_j"], 4),
             _num(v["energy"]["input_j"], 4), "–"],
            ["useful energy (chirp) [J]", _num(p["energy"]["useful_j"], 4),
             _num(v["energy"]["useful_j"], 4), "–"],
            ["efficiency useful/input", _num(p["energy"]["efficiency"], 3),
             _num(v["energy"]["efficiency"], 3),
             f"CP valve maximum {_num(summary['cp_valve_limit']['max_efficiency'])} (2.10)"],
            ["mean input power [W]", _num(p["energy"]["mean_input_power_w"], 4),
             _num(v["energy"]["mean_input_power_w"], 4), "–"]]
    out = _table(["metric", "pump drive", "valve drive", "thesis (pump / valve)"],
                 [[r[0].replace("  ", "&nbsp;&nbsp;"), *r[1:]] for r in rows], thesis_column=3)
    cp = summary["cp_valve_limit"]
    ratio = summary.get("valve_to_pump_energy_ratio")
    out += (f"<p>Energy: the pump drive's net pump energy (motoring counted negative; pumping "
            f"only: {_num(p['energy']['positive_input_j'], 4)} J) against the valve drive's supply "
            f"input, of which the relief valve takes "
            f"{_num(100 * (v['energy']['relief_fraction'] or 0))} % and the metering orifices "
            f"{_num(100 * (v['energy']['metering_fraction'] or 0))} %"
            + (f"; the valve drive needs {ratio:.1f} times the energy" if ratio else "")
            + f". A constant-pressure valve circuit can deliver at most "
            f"{_num(100 * cp['max_efficiency'])} % of the supplied power (2.10) (relief "
            f"{_num(100 * cp['relief_loss'])} %, metering {_num(100 * cp['metering_loss'])} %, "
            f"(2.11)-(2.12)) — at its single best operating point.</p>")
    return out + _plant_options_section(summary.get("plant_options") or {})


def _plant_options_section(options: dict[str, Any]) -> str:
    """Compare with ``--plant-option``: plain model and optioned model, per drive."""
    out = ""
    for mode, entry in options.items():
        plain, opt = entry["plain"], entry["with_options"]
        rows = [["\u22123 dB bandwidth (FFT ratio) [Hz]", _num(plain["bandwidth_hz"]),
                 _num(opt["bandwidth_hz"])],
                ["magnitude at 5 Hz (H1) [dB]", _num(plain["magnitude_at_5hz_db"]),
                 _num(opt["magnitude_at_5hz_db"])],
                ["phase at 5 Hz (H1) [deg]", _num(plain["phase_at_5hz_deg"]),
                 _num(opt["phase_at_5hz_deg"])],
                ["step steady-state error [mm]", _num(plain["steady_state_error_m"], 3, 1e3),
                 _num(opt["steady_state_error_m"], 3, 1e3)]]
        names = ", ".join(f"{k} = {v:g}" for k, v in entry["options"].items())
        out += (f"<h3>Plant options, {_e(mode)} drive: {_e(names)}</h3>"
                + _table(["metric", "plain model", "with the options"], rows))
    return out


def _run_section(res: RunResult, figures: list[FigureInfo], launch: dict[str, Any] | None) -> str:
    spec, cfg = res.spec, res.config
    out = [f"<h2>Run {_e(spec.name)}: {_e(cfg.mode)} drive, {_e(spec.analysis)}</h2>",
           f"<p>Reference: {_e(describe_reference(cfg.reference))}; law {_e(_law(cfg))}"
           + f"; bag <code>{_e(spec.bag)}</code>"
           + (f"; inferred from the bag: {_e(', '.join(spec.inferred))}" if spec.inferred else "")
           + ".</p>", _quality(res, launch), _gains_table(res)]
    tables = {"step": _step_tables, "closedloop": _closedloop_tables,
              "openloop": _openloop_tables, "friction": _friction_tables}
    if spec.analysis in tables:
        out.append(tables[spec.analysis](res))
    if spec.analysis == "hold":
        h = res.metrics["hold"]
        out.append(f"<p>Settled (second half): p_A {_num(h['p_a_MPa'], 4)} MPa, p_B "
                   f"{_num(h['p_b_MPa'], 4)} MPa, n1 {_num(h['n1_rps'], 4)} rev/s, n2 "
                   f"{_num(h['n2_rps'], 4)} rev/s, mean velocity "
                   f"{_num(h['velocity_mean_m_per_s'], 3, 1e3)} mm/s.</p>")
    out.append(_energy_table(res))
    out += [_figure(f) for f in figures]
    return "\n".join(out)


def _figure(f: FigureInfo) -> str:
    return (f'<figure><img src="{_e(f.file)}" alt="{_e(f.title)}">'
            f"<figcaption><b>{_e(f.title)}.</b> {_e(f.caption)}</figcaption></figure>")


def _settings(plan: ExperimentPlan, results: list[RunResult]) -> str:
    rows = [[_e(k), _e(v if not isinstance(v, (list, tuple)) else ", ".join(map(str, v)))]
            for k, v in plan.settings.items() if k != "notes"]
    out = _table(["setting", "value"], rows)
    rows = []
    for r in results:
        c = r.config
        rows.append([_e(r.spec.name), _e(c.mode), _e(describe_reference(c.reference)),
                     _e(f"{c.duration:g} s"), _e(_law(c)),
                     _e(f"{c.law.p_sum:g} MPa" if c.mode == "pump" else
                        f"{c.law.supply_pressure:g} MPa"), _e(c.seed)])
    out += _table(["run", "drive", "reference", "duration", "control law",
                   "p_sum / supply", "seed"], rows)
    notes = plan.settings.get("notes") or []
    return out + "".join(f'<p class="note">{_e(n)}</p>' for n in notes)


def _headline(kind: str, summary: dict[str, Any], results: list[RunResult]) -> str:
    if kind == "compare":
        return _compare_section(summary)
    if kind == "leakage":
        return _leakage_section(summary)
    mode = results[0].config.mode
    if kind == "step":
        pub = published("step", mode)
        bw = results[0].config.law.bandwidth_hz
        t_pub = (pub.get("time_constant_s") or {}).get(bw)
        rows = [["time constant (63.2 %) [ms]", _num(summary["time_constant_s"], 3, 1e3),
                 _num(t_pub, 3, 1e3) if t_pub else "–"],
                ["design T = 1/(2\u03c0f) [ms]", _num(summary["design_time_constant_s"], 3, 1e3),
                 "–"],
                ["overshoot [%]", _num(summary["overshoot_pct"]),
                 _num((pub.get("overshoot_pct") or {}).get(bw))],
                ["steady-state error [mm]", _num(summary["steady_state_error_m"], 3, 1e3),
                 _num((pub.get("steady_state_error_mm") or {}).get(bw))],
                ["input energy [J]", _num(summary["energy"]["input_j"], 4), "–"]]
        return _table(["result", "ours", "thesis"], rows, thesis_column=2)
    if kind == "closedloop":
        pub = published("closedloop", mode)
        rows = [["\u22123 dB bandwidth (FFT ratio) [Hz]", _num(summary["bandwidth_hz"]),
                 f"{_num(pub.get('bandwidth_hz'))} (\u22123 dB at 5 Hz)"],
                ["\u22123 dB bandwidth (H1) [Hz]", _num(summary["bandwidth_h1_hz"]), "–"],
                ["\u22123 dB bandwidth (model) [Hz]", _num(summary["model_bandwidth_hz"]), "–"],
                ["filter error rms [mm]", _num(summary["filter_error_rms_m"], 3, 1e3), "–"],
                ["input energy [J]", _num(summary["energy"]["input_j"], 4), "–"]]
        return _table(["result", "ours", "thesis"], rows, thesis_column=2)
    if kind == "friction":
        pub = published("friction", "pump")
        rows = [["viscous coefficient b [N s/mm]", _num(summary["b"]), _num(pub.get("b"))],
                ["b extension / retraction [N s/mm]",
                 f"{_num(summary['b_extension'])} / {_num(summary['b_retraction'])}", "–"],
                ["Coulomb level extension / retraction [N]",
                 f"{_num(summary['coulomb_extension_N'])} / "
                 f"{_num(summary['coulomb_retraction_N'])}", "–"]]
        pooled = summary.get("pooled")
        note = (f'<p class="note">Pooled over the sweeps at pressure sums '
                f'{_e(", ".join(f"{p:g}" for p in pooled["p_sums_MPa"]))} MPa: '
                f'{_e(pooled["method"])}.</p>' if pooled else "")
        return _table(["result", "ours", "thesis"], rows, thesis_column=2) + note
    if kind == "identify":
        rows = [[_e(f"{k} [{v['unit']}]"), _num(v["final"], 4), _num(v["std"], 3),
                 _num(v.get("truth"), 4), _num(v.get("converged_s"), 3), _num(v["initial"], 4)]
                for k, v in summary["identified"].items()]
        f = summary["identifier"]["filter"]["position_filter_error_rms_m"]
        changes = "".join(
            f'<p class="note">{_e(k)}: the rig changed at {_num(c["time_s"], 3)} s from '
            f'{_num(c["truth_before"], 4)} to {_num(c["truth_after"], 4)} '
            f'({_e(", ".join(c["keys"]))}); the estimate moved half way in '
            f'{_num(c["detected_s"], 3)} s and re-converged to {_num(c["final"], 4)}.</p>'
            for k, v in summary["identified"].items() if (c := v.get("change")))
        return (_table(["parameter", "final", "std", "truth", "converged [s]", "start"], rows)
                + changes
                + f'<p class="note">{_e(summary["identifier"]["method"])}. Position filter '
                  f'error rms: identifier {_num(f["identifier"], 3, 1e3)} mm, plain filter '
                  f'{_num(f["plain"], 3, 1e3)} mm.</p>')
    if kind == "openloop":
        pub = published("openloop", mode)
        rows = [["low-frequency slope [dB/decade]",
                 _num(summary["low_frequency_slope_db_per_decade"]),
                 _num(pub.get("slope_db_per_decade"))],
                ["model natural frequency [Hz]",
                 _num(list(summary["model_natural_frequency_hz"].values())),
                 _num(pub.get("natural_frequency_hz"))]]
        return _table(["result", "ours", "thesis"], rows, thesis_column=2)
    return ""


def write_report(path: str | Path, *, plan: ExperimentPlan, results: list[RunResult],
                 summary: dict[str, Any], run_figures: dict[str, list[FigureInfo]],
                 experiment_figures: list[FigureInfo]) -> Path:
    """Write the report page to ``path`` (figures are linked by relative file name)."""
    kind = plan.kind
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>hydro-servo: {_e(TITLES[kind])}</title>", f"<style>{CSS}</style>",
             "</head><body>", f"<h1>hydro-servo: {_e(TITLES[kind])}</h1>",
             "<h2>Settings</h2>", _settings(plan, results), "<h2>Results</h2>",
             _headline(kind, summary, results)]
    parts += [_figure(f) for f in experiment_figures]
    for res in results:
        parts.append(_run_section(res, run_figures.get(res.spec.name, []),
                                  plan.launch.get(res.spec.name)))
    parts += ['<p class="note">Metrics in <code>metrics.json</code> (SI units unless the key '
              'says otherwise); runs and settings in <code>run.json</code>.</p>',
              "</body></html>"]
    path = Path(path)
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path
