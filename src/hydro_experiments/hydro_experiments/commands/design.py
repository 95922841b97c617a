"""``hydro design``: the reduced models, their characteristics and the state-feedback gains."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from hydro_controller import design
from hydro_plant.errors import ParameterError
from hydro_plant.params import load_params


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("design", help="design the state feedback of a drive (pole placement)")
    p.add_argument("--mode", choices=("pump", "valve"), required=True)
    p.add_argument("--bandwidth", type=float, required=True, metavar="HZ",
                   help="design bandwidth: dominant pole at -2 pi HZ")
    p.add_argument("--poles", metavar="P1,P2,P3",
                   help="desired poles in rad/s (default -2 pi HZ, -600, -700); complex as -5+3j")
    p.add_argument("--supply-pressure", type=float, default=design.DEFAULT_SUPPLY_PRESSURE,
                   metavar="MPA", help="valve: supply pressure (default %(default)s)")
    p.add_argument("--spool-position", type=float, default=design.DEFAULT_SPOOL_POSITION,
                   metavar="V", help="valve: linearisation spool command (default %(default)s)")
    p.add_argument("--params", metavar="FILE", help="rig parameter file (YAML)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(run=run)


def parse_poles(text: str | None) -> list[complex] | None:
    """``"-31.4,-600,-700"`` -> list of complex; ``None`` stays ``None``."""
    if text is None:
        return None
    try:
        return [complex(t.strip().replace(" ", "")) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ParameterError(f"--poles {text!r} is not a comma-separated list of numbers "
                             f"(allowed: e.g. -31.4,-600,-700)") from None


def _c(z: Any) -> list[float]:
    z = complex(z)
    return [z.real, z.imag]


def _clist(values: Any) -> list[list[float]]:
    return [_c(z) for z in np.atleast_1d(values)]


def _tf_roots(tf: Any) -> tuple[list[list[float]], list[list[float]]]:
    return _clist(np.roots(tf.den)), _clist(np.roots(tf.num))


def _direction_json(d: design.DirectionDesign) -> dict[str, Any]:
    return {"A": d.A.tolist(), "B": d.B.tolist(), "K": d.K[0].tolist(),
            "closed_loop_poles": _clist(d.closed_loop_poles)}


def design_json(args: argparse.Namespace) -> dict[str, Any]:
    """The JSON object of ``hydro design`` (see the README for its keys)."""
    params = load_params(args.params)
    poles = parse_poles(args.poles)
    if args.mode == "pump":
        d = design.design_pump(params, bandwidth_hz=args.bandwidth, poles=poles)
        a = d.analysis
        p3, z3 = _tf_roots(d.velocity_tf_3rd)
        pr, _ = _tf_roots(d.velocity_tf_reduced)
        return {
            "mode": "pump", "bandwidth_hz": d.bandwidth_hz, "units": _UNITS["pump"],
            "A": d.feedback.A.tolist(), "B": d.feedback.B.tolist(),
            "open_loop": {"poles_3rd": p3, "zeros_3rd": z3, "poles_reduced": pr},
            "omega_n": a.omega_n, "zeta": a.zeta, "phi": a.phi, "gamma": a.gamma, "alpha": a.alpha,
            "c_leak": a.c_leak, "k_ol": a.k_ol, "t1": a.t1, "t2": a.t2, "c_aext": a.c_aext,
            "beta": a.beta, "psi": a.psi,
            "desired_poles": _clist(d.desired_poles), "K": d.K[0].tolist(),
            "closed_loop_poles": _clist(d.feedback.closed_loop_poles),
        }
    d = design.design_valve(params, bandwidth_hz=args.bandwidth, poles=poles,
                            supply_pressure=args.supply_pressure,
                            spool_position=args.spool_position)
    c = d.coefficients
    open_loop = {}
    for direction in ("extension", "retraction"):
        p3, z3 = _tf_roots(d.velocity_tf_3rd[direction])
        pr, _ = _tf_roots(d.velocity_tf_reduced[direction])
        open_loop[direction] = {"poles_3rd": p3, "zeros_3rd": z3, "poles_reduced": pr}
    omega_n, zeta = d.characteristics["extension"]
    return {
        "mode": "valve", "bandwidth_hz": d.bandwidth_hz, "units": _UNITS["valve"],
        "supply_pressure": c.supply_pressure, "spool_position": c.spool_position,
        "A": d.extension.A.tolist(), "B": d.extension.B.tolist(),
        "A_ext": d.extension.A.tolist(), "B_ext": d.extension.B.tolist(),
        "A_ret": d.retraction.A.tolist(), "B_ret": d.retraction.B.tolist(),
        "open_loop": {**open_loop["extension"], "retraction": open_loop["retraction"]},
        "omega_n": omega_n, "zeta": zeta,
        "omega_n_ret": d.characteristics["retraction"][0],
        "zeta_ret": d.characteristics["retraction"][1], "phi": d.phi,
        "linearised": {k: getattr(c, k) for k in (
            "pa_ext", "pb_ext", "pa_ret", "pb_ret", "ku2_ext", "kp2_ext", "ku4_ext", "kp4_ext",
            "ku3_ret", "kp3_ret", "ku1_ret", "kp1_ret")},
        "desired_poles": _clist(d.desired_poles),
        "K_ext": d.extension.K[0].tolist(), "K_ret": d.retraction.K[0].tolist(),
        "closed_loop_poles": _clist(d.extension.closed_loop_poles),
        "closed_loop_poles_ret": _clist(d.retraction.closed_loop_poles),
    }


_UNITS = {
    "pump": {"state": "[x mm, x_dot mm/s, p_L MPa]", "input": "n2 rev/s",
             "K": "[rev/(s mm), rev/(s mm/s), rev/(s MPa)]", "poles": "rad/s",
             "leakage": "mm^3/(s MPa)", "psi": "rev/(s MPa)"},
    "valve": {"state": "[x mm, x_dot mm/s, p_L MPa]", "input": "u V",
              "K": "[V/mm, V/(mm/s), V/MPa]", "poles": "rad/s", "flow_gains": "mm^3/(s V)",
              "pressure_gains": "mm^3/(s MPa)", "pressures": "MPa"},
}


def _fmt_c(pair: list[float]) -> str:
    re, im = pair
    return f"{re:.4g}" if abs(im) < 1e-9 else f"{re:.5g}{im:+.6g}j"


def _fmt_list(pairs: list[list[float]]) -> str:
    return ", ".join(_fmt_c(p) for p in pairs)


def _matrix(name: str, m: list[list[float]]) -> list[str]:
    rows = ["[" + "  ".join(f"{v:12.5g}" for v in row) + " ]" for row in m]
    pad = " " * (len(name) + 3)
    return [f"  {name} = {rows[0]}"] + [f"  {pad}{r}" for r in rows[1:]]


def design_table(j: dict[str, Any]) -> str:
    """A readable table of the design (what ``hydro design`` prints without --json)."""
    out = [f"{j['mode']} drive, design bandwidth {j['bandwidth_hz']:g} Hz "
           f"(units: state {j['units']['state']}, poles rad/s)"]
    if j["mode"] == "pump":
        out += [f"  gamma {j['gamma']:.4f}   alpha {j['alpha']:.4f}   phi {j['phi']:.4f}   "
                f"K_OL {j['k_ol']:.3f}   T1 {j['t1']:.4f} s   T2 {j['t2']:.4f} s",
                f"  C_leak {j['c_leak']:.1f} mm^3/(s MPa)   C_Aext {j['c_aext']:.1f}   "
                f"omega_n {j['omega_n']:.1f} rad/s   zeta {j['zeta']:.4f}",
                f"  offsets: beta {j['beta']:.4f}   Psi {j['psi']:.6f} rev/(s MPa)"]
        out += _matrix("A", j["A"]) + _matrix("B", j["B"])
        ol = j["open_loop"]
        out += [f"  open loop (3.48): poles {_fmt_list(ol['poles_3rd'])}; "
                f"zeros {_fmt_list(ol['zeros_3rd'])}",
                f"  reduced (3.56):   poles {_fmt_list(ol['poles_reduced'])}",
                f"  desired poles     {_fmt_list(j['desired_poles'])}",
                "  K = [" + ", ".join(f"{k:.4f}" for k in j["K"]) + f"]  {j['units']['K']}",
                f"  closed-loop poles {_fmt_list(j['closed_loop_poles'])}"]
        return "\n".join(out)
    lin = j["linearised"]
    out += [f"  linearised at p_s {j['supply_pressure']:g} MPa, u_o {j['spool_position']:g} V; "
            f"phi {j['phi']:.4f}",
            f"  steady pressures: ext p_A {lin['pa_ext']:.3f} p_B {lin['pb_ext']:.3f}; "
            f"ret p_A {lin['pa_ret']:.3f} p_B {lin['pb_ret']:.3f} MPa",
            f"  K_u2 {lin['ku2_ext']:.1f}  K_u4 {lin['ku4_ext']:.1f}  K_u3 {lin['ku3_ret']:.1f}  "
            f"K_u1 {lin['ku1_ret']:.1f} mm^3/(s V)",
            f"  K_p2 {lin['kp2_ext']:.2f}  K_p4 {lin['kp4_ext']:.2f}  K_p3 {lin['kp3_ret']:.2f}  "
            f"K_p1 {lin['kp1_ret']:.2f} mm^3/(s MPa)",
            f"  desired poles {_fmt_list(j['desired_poles'])}"]
    for tag, key in (("extension", "ext"), ("retraction", "ret")):
        ol = j["open_loop"] if tag == "extension" else j["open_loop"]["retraction"]
        wn, z = (j["omega_n"], j["zeta"]) if tag == "extension" else (j["omega_n_ret"],
                                                                       j["zeta_ret"])
        out += [f" {tag}: omega_n {wn:.1f} rad/s  zeta {z:.4f}"]
        out += _matrix(f"A_{key}", j[f"A_{key}"]) + _matrix(f"B_{key}", j[f"B_{key}"])
        cl = j["closed_loop_poles"] if key == "ext" else j["closed_loop_poles_ret"]
        out += [f"  open loop (3.104): poles {_fmt_list(ol['poles_3rd'])}; "
                f"zeros {_fmt_list(ol['zeros_3rd'])}",
                f"  reduced (3.111):   poles {_fmt_list(ol['poles_reduced'])}",
                f"  K_{key} = [" + ", ".join(f"{k:.4f}" for k in j[f"K_{key}"])
                + f"]  {j['units']['K']}",
                f"  closed-loop poles {_fmt_list(cl)}"]
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    j = design_json(args)
    print(json.dumps(j) if args.json else design_table(j))
    return 0
