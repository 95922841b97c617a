"""``hydro experiment``: the thesis' tests on the node graph, recorded, analysed, reported.

``hydro experiment KIND --out DIR`` with KIND one of ``step``, ``closedloop``,
``openloop``, ``leakage``, ``friction``, ``compare``, ``identify`` (see
:mod:`hydro_experiments.experiments` for what each runs). DIR receives the bag(s)
(``bag`` for one run; ``bag_<run>`` for several), ``run.json``, ``metrics.json``, the
PNG figures, ``report.html`` and the nodes' logs (``logs/<run>/``). A previous
experiment's results in DIR are replaced.
"""

from __future__ import annotations

import argparse
import sys

from hydro_analysis.runspec import EXPERIMENTS
from hydro_experiments.commands.launch import add_foxglove_option

HELP = {
    "step": "square-wave step (Tables 5-1/5-3): 10 mm at 0.5 Hz around 50 mm, 2 Hz design",
    "closedloop": "closed-loop chirp (Tables 5-5/5-6): 4 mm, 0.1 -> 10 Hz over 100 s, 5 Hz",
    "openloop": "open-loop sweep (5.4.2 pump 10 V decaying 10 -> 0.1 Hz, 70 s; 5.4.4 valve "
                "1 V around -0.1 V, 0.1 -> 10 Hz, 100 s)",
    "leakage": "pump leakage C_i, C_e (5.1.1) from the cylinder held at rest at 8, 12, 16 MPa",
    "friction": "friction (5.1.2): chirp 5 mm 0.1 -> 4 Hz over 66 s, K_p = 1 rev/(s mm)",
    "compare": "both drives through the same step and chirp (5.5), with energy",
    "identify": "online identification (6.3): the closed loop through 10 mm steps for 100 s, "
                "C_i, C_e, b, E (pump) or b, E, K_v (valve) tracked by an augmented UKF",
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
                   help="drive (needed for step, closedloop, openloop, identify; leakage and "
                        "friction: pump; compare: both)")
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
                        "s, friction 66 s), the step record (6 s), each leakage hold (10 s), "
                        "identify (100 s); compare: its chirp (default 30 s; 100 = the thesis' "
                        "full test)")
    p.add_argument("--step-duration", type=float, metavar="S",
                   help="compare: the step runs' record length (default 6 s)")
    p.add_argument("--amplitude", type=float, metavar="M",
                   help="step / chirp amplitude [m] (openloop: [V]); default the thesis' "
                        "(identify: 0.02 for the pump drive)")
    p.add_argument("--p-sum", type=float, default=12.0, metavar="MPA",
                   help="pump drive chamber pressure sum (default 12)")
    p.add_argument("--p-sums", type=_floats, metavar="LIST",
                   help="leakage: pressure sums of the operating points (default 8,12,16 MPa); "
                        "friction: of the sweeps (default 4 sums from --p-sum that dither the "
                        "pressure transducers' resolution; --p-sums 12: the thesis' one sweep)")
    p.add_argument("--supply-pressure", type=float, default=8.3, metavar="MPA",
                   help="valve drive supply (relief) pressure (default 8.3)")
    p.add_argument("--design", choices=("continuous", "sampled"), default="continuous",
                   help="gains for the continuous model (thesis) or for the 1 kHz sampled loop")
    p.add_argument("--change", action="append", default=[], metavar="T:SECTION.KEY=VALUE",
                   help="identify, simulated rig: a rig parameter changes to VALUE at sample "
                        "time T [s] (repeatable; a worn pump: "
                        "30:pump_circuit.internal_leakage_mm3_per_s_MPa=2194); metrics.json "
                        "reports change.detected_s and change.final of each parameter it moves")
    p.add_argument("--excitation", choices=("step", "step_chirp"), default="step",
                   help="identify: the closed loop's reference, the 10 mm steps (default) or "
                        "the steps plus a 4 mm chirp 0.1 -> 5 Hz over the run")
    p.add_argument("--plant-option", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="compare: run each drive whose model it changes a second time on the "
                        "rig with this parameter (repeatable; the options of 6.3: "
                        "pump_circuit.motor_time_constant_s=0.01, "
                        "pump_circuit.motor_dead_band_rpm=5, "
                        "pump_circuit.leakage_speed_gain=0.2) and report bandwidth, phase at "
                        "5 Hz and steady-state error next to the plain model")
    add_foxglove_option(p)
    p.add_argument("--separate", dest="composed", action="store_false", default=None,
                   help="each node its own process (default: the loop's nodes in one "
                        "process, on the fast path, with every --source)")
    p.set_defaults(run=run)


def _say(line: str) -> None:
    print(f"experiment: {line}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    import time

    from hydro_analysis.analyze import analyse_directory, summary_lines
    from hydro_experiments.experiments import LaunchFailed, plan_experiment, run_experiment

    start = time.monotonic()
    plan = plan_experiment(args.kind, mode=args.mode, bandwidth=args.bandwidth,
                           duration=args.duration, params=args.params, seed=args.seed,
                           source=args.source, amplitude=args.amplitude, p_sum=args.p_sum,
                           supply_pressure=args.supply_pressure, p_sums=args.p_sums,
                           step_duration=args.step_duration, design=args.design,
                           changes=tuple(args.change),
                           plant_options=tuple(args.plant_option),
                           excitation=args.excitation)
    for note in plan.settings.get("notes", []):
        _say(note)
    if args.foxglove is not None:
        _say(f"live view on ws://127.0.0.1:{args.foxglove}" if args.foxglove else
             "live view on a free port, each run's in DIR/logs/<run>/foxglove_port")
    try:
        run_experiment(plan, args.out, source=args.source, progress=_say,
                       foxglove=args.foxglove, show_samples=True, composed=args.composed)
    except LaunchFailed as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    analysis = analyse_directory(args.out, progress=_say)
    for line in summary_lines(analysis.metrics):
        _say(line)
    _say(f"finished in {time.monotonic() - start:.0f} s; report {analysis.report}")
    return 0
