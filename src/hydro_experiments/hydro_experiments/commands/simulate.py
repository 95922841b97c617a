"""``hydro simulate``: the offline closed loop, written to a .npz of 1 kHz SI records."""

from __future__ import annotations

import argparse
import sys

from hydro_analysis.runconfig import REFERENCES, run_config


def add_signal_options(p: argparse.ArgumentParser) -> None:
    """The options ``hydro simulate``, ``launch`` and ``experiment`` share."""
    p.add_argument("--mode", choices=("pump", "valve"), required=True)
    p.add_argument("--reference", choices=REFERENCES, required=True,
                   help="step (square wave), sine, chirp, openloop (drive voltage sweep), "
                        "friction (5.1.2 chirp)")
    p.add_argument("--amplitude", type=float, metavar="M",
                   help="amplitude [m] (openloop: [V]); default the thesis' test")
    p.add_argument("--offset", type=float, metavar="M",
                   help="offset [m] (openloop: [V]); default 0.05 m (openloop 0 / -0.1 V)")
    p.add_argument("--frequency", type=float, metavar="HZ", help="step/sine frequency")
    p.add_argument("--f0", type=float, metavar="HZ", help="sweep start frequency")
    p.add_argument("--f1", type=float, metavar="HZ", help="sweep end frequency")
    p.add_argument("--duration", type=float, required=True, metavar="S",
                   help="run length; sweeps span all of it")
    p.add_argument("--bandwidth", type=float, default=5.0, metavar="HZ",
                   help="controller design bandwidth (default 5)")
    p.add_argument("--p-sum", type=float, default=12.0, metavar="MPA",
                   help="pump drive: chamber pressure sum (default 12)")
    p.add_argument("--supply-pressure", type=float, default=8.3, metavar="MPA",
                   help="valve drive: supply (relief) pressure (default 8.3)")
    p.add_argument("--dead-band", type=float, default=0.0, metavar="V",
                   help="valve drive: switching dead band of the controller (default 0)")
    p.add_argument("--design", choices=("continuous", "sampled"), default="continuous",
                   help="gains for the continuous model (thesis) or for the 1 kHz sampled loop")
    p.add_argument("--params", metavar="FILE", help="rig parameter file (YAML)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="noise seed (default 0)")


def config_from_args(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """The :class:`RunConfig` of the shared options."""
    return run_config(mode=args.mode, reference=args.reference, duration=args.duration,
                      amplitude=args.amplitude, offset=args.offset, frequency=args.frequency,
                      f0=args.f0, f1=args.f1, bandwidth=args.bandwidth, p_sum=args.p_sum,
                      supply_pressure=args.supply_pressure, params=args.params, seed=args.seed,
                      dead_band=args.dead_band, design=args.design)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run the closed loop offline (no ROS) to a .npz file")
    add_signal_options(p)
    p.add_argument("--out", required=True, metavar="FILE.npz",
                   help="output file: t and one SI array per record channel (x_meas, p_a_hat, "
                        "n1_cmd, u, ...; hydro_msgs_py.channels)")
    p.add_argument("--bag", metavar="DIR",
                   help="also write the run as the graph's rosbag2 bag (for hydro analyze)")
    p.set_defaults(run=run)


def summary(records: dict) -> str:
    """Tracking and filter performance of a run, one line each (SI records in, mm out)."""
    import numpy as np

    from hydro_analysis.filtering import errors_against_truth

    lines = []
    if np.all(np.isfinite(records["x_ref"])):
        err = (records["x"] - records["x_ref"]) * 1e3
        lines.append(f"tracking error: rms {np.sqrt(np.mean(err ** 2)):.3f} mm, "
                     f"max {np.max(np.abs(err)):.3f} mm")
    pos = errors_against_truth(records["x"] * 1e3, records["x_hat"] * 1e3,
                               measured=records["x_meas"] * 1e3)
    vel = errors_against_truth(records["v"] * 1e3, records["v_hat"] * 1e3)
    lines.append(f"position: measured rms error {pos.measurement.rms:.4f} mm, "  # type: ignore[union-attr]
                 f"filtered {pos.estimate.rms:.4f} mm")
    lines.append(f"velocity estimate: rms error {vel.estimate.rms:.3f} mm/s "
                 f"(velocity rms {np.sqrt(np.mean((records['v'] * 1e3) ** 2)):.2f} mm/s)")
    meta = records["meta"]
    lines.append(f"saturated samples {meta['law_status']['saturated']}, estimator skipped "
                 f"{meta['estimator_health']['skipped_updates']} updates")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from hydro_experiments.simulate import save, simulate

    config = config_from_args(args)
    records = simulate(config)
    path = save(records, args.out)
    print(f"wrote {path} ({config.steps} samples at {1 / config.dt:g} Hz)", file=sys.stderr)
    if args.bag:
        from hydro_bag import write_records_bag

        print(f"wrote bag {write_records_bag(records, args.bag)}", file=sys.stderr)
    print(summary(records), file=sys.stderr)
    return 0
