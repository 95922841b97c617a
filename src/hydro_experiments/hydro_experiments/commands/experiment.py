"""``hydro experiment``: the thesis' tests on the node graph, recorded, analysed, reported.

``hydro experiment KIND --out DIR`` with KIND one of ``step``, ``closedloop``,
``openloop``, ``leakage``, ``friction``, ``compare`` (see
:mod:`hydro_experiments.experiments` for what each runs). DIR receives the bag(s)
(``bag`` for one run; ``bag_<run>`` for several), ``run.json``, ``metrics.json``, the
PNG figures, ``report.html`` and the nodes' logs (``logs/<run>/``). A previous
experiment's results in DIR are replaced.
"""

from __future__ import annotations

import argparse
import sys

from hydro_experiments.runspec import EXPERIMENTS

HELP = {
    "step": "square-wave step (Tables 5-1/5-3): 10 mm at 0.5 Hz around 50 mm, 2 Hz design",
    "closedloop": "closed-loop chirp (Tables 5-5/5-6): 4 mm, 0.1 -> 10 Hz over 100 s, 5 Hz",
    "openloop": "open-loop sweep (5.4.2 pump 10 V decaying 10 -> 0.1 Hz, 70 s; 5.4.4 valve "
                "1 V around -0.1 V, 0.1 -> 10 Hz, 100 s)",
    "leakage": "pump leakage C_i, C_e (5.1.1) from the cylinder held at rest at 8, 12, 16 MPa",
    "friction": "friction (5.1.2): chirp 5 mm 0.1 -> 4 Hz over 66 s, K_p = 1 rev/(s mm)",
    "compare": "both drives through the same step and chirp (5.5), with energy",
}


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") \
            from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiment", help="run a thesis test on the node graph and report it",
        description="Run one of the thesis' tests (chapter 5) on the node graph, record it, "
                    "analyse it and write DIR/metrics.json, DIR/report.html and PNG figures. "
                    "Bags: DIR/bag (one run) or DIR/bag_<run> (leakage: bag_p8MPa...; "
                    "compare: bag_pump_step, bag_pump_closedloop, bag_valve_step, "
                    "bag_valve_closedloop). " + " ".join(f"{k}: {v}." for k, v in HELP.items()))
    p.add_argument("kind", choices=EXPERIMENTS, help="the experiment")
    p.add_argument("--mode", choices=("pump", "valve"),
                   help="drive (needed for step, closedloop, openloop; leakage and friction: "
                        "pump; compare: both)")
    p.add_argument("--bandwidth", type=float, metavar="HZ",
                   help="design bandwidth (default the thesis': step and leakage 2 Hz, "
                        "closedloop 5 Hz; compare: the chirp's, its step keeps 2 Hz)")
    p.add_argument("--source", choices=("sim", "daq-sim", "daq"), default="sim",
                   help="sim: plant node, lockstep clock (default); daq-sim / daq: DAQ node "
                        "(simulated card / the rig), realtime clock")
    p.add_argument("--params", metavar="FILE", help="rig parameter file (YAML)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="noise seed (default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--duration", type=float, metavar="S",
                   help="record length: shortens the sweeps (closedloop 100 s, openloop 70/100 "
                        "s, friction 66 s), the step record (6 s), each leakage hold (10 s); "
                        "compare: its chirp (default 30 s; 100 = the thesis' full test)")
    p.add_argument("--step-duration", type=float, metavar="S",
                   help="compare: the step runs' record length (default 6 s)")
    p.add_argument("--amplitude", type=float, metavar="M",
                   help="step / chirp amplitude [m] (openloop: [V]); default the thesis'")
    p.add_argument("--p-sum", type=float, default=12.0, metavar="MPA",
                   help="pump drive chamber pressure sum (default 12)")
    p.add_argument("--p-sums", type=_floats, metavar="LIST",
                   help="leakage: pressure sums of the operating points (default 8,12,16 MPa)")
    p.add_argument("--supply-pressure", type=float, default=8.3, metavar="MPA",
                   help="valve drive supply (relief) pressure (default 8.3)")
    p.add_argument("--design", choices=("continuous", "sampled"), default="continuous",
                   help="gains for the continuous model (thesis) or for the 1 kHz sampled loop")
    p.set_defaults(run=run)


def _say(line: str) -> None:
    print(f"experiment: {line}", file=sys.stderr, flush=True)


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
    if kind == "friction":
        return [f"b = {num(metrics['b'], '.4g')} N s/mm, Coulomb "
                f"{num(metrics['coulomb_extension_N'], '.4g')} / "
                f"{num(metrics['coulomb_retraction_N'], '.4g')} N"]
    return []


def run(args: argparse.Namespace) -> int:
    import time

    from hydro_experiments.experiments import (
        LaunchFailed,
        analyse_directory,
        plan_experiment,
        run_experiment,
    )

    start = time.monotonic()
    plan = plan_experiment(args.kind, mode=args.mode, bandwidth=args.bandwidth,
                           duration=args.duration, params=args.params, seed=args.seed,
                           source=args.source, amplitude=args.amplitude, p_sum=args.p_sum,
                           supply_pressure=args.supply_pressure, p_sums=args.p_sums,
                           step_duration=args.step_duration, design=args.design)
    for note in plan.settings.get("notes", []):
        _say(note)
    try:
        run_experiment(plan, args.out, source=args.source, progress=_say)
    except LaunchFailed as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    analysis = analyse_directory(args.out, progress=_say)
    for line in summary_lines(analysis.metrics):
        _say(line)
    _say(f"finished in {time.monotonic() - start:.0f} s; report {analysis.report}")
    return 0
