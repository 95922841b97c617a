"""``hydro launch``: run a test on the node graph (the loop's nodes in one process on the
fast path by default; ``--separate``: each node its own process)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hydro_experiments.commands.simulate import add_signal_options, config_from_args
from hydro_experiments.launch import CLOCKS, SOURCES, launch
from hydro_experiments.live_view import DEFAULT_PORT
from hydro_experiments.progress import sample_progress


def add_foxglove_option(p: argparse.ArgumentParser) -> None:
    """``--foxglove [PORT]``: the live view with the graph (``hydro launch``, ``hydro
    experiment``)."""
    p.add_argument("--foxglove", type=int, nargs="?", const=DEFAULT_PORT, metavar="PORT",
                   help=f"also serve the graph's topics live to Foxglove on "
                        f"ws://127.0.0.1:PORT (default {DEFAULT_PORT}; 0: any free port)")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("launch", help="run a test on the node graph (plant, estimator, "
                                      "controller, reference [, recorder])")
    add_signal_options(p)
    p.add_argument("--clock", choices=CLOCKS, default="lockstep",
                   help="lockstep (deterministic, as fast as possible) or realtime (1 kHz)")
    p.add_argument("--source", choices=SOURCES, default="sim",
                   help="sim (plant_node), daq-sim (daq_node, simulated card), daq (the rig)")
    p.add_argument("--record", metavar="DIR", help="record every /hydro topic to this bag")
    p.add_argument("--workdir", metavar="DIR", help="keep params and logs here")
    p.add_argument("--executor", choices=("events", "single"), default="events",
                   help="rclpy executor of the nodes (default events)")
    add_process_options(p)
    p.add_argument("--channel-map", metavar="FILE",
                   help="--source daq/daq-sim: channel map YAML (default: the shipped "
                        "Appendix D map of the mode)")
    p.add_argument("--calibration", metavar="FILE",
                   help="--source daq/daq-sim: calibration YAML (default: the shipped one)")
    p.add_argument("--arm", action="store_true",
                   help="--source daq: arm the rig right after configuring it (default: wait "
                        "for `hydro daq arm`)")
    add_foxglove_option(p)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(run=run)


def add_process_options(p: argparse.ArgumentParser) -> None:
    """``--separate`` / ``--composed`` / ``--dds``: how the graph's nodes share processes."""
    way = p.add_mutually_exclusive_group()
    way.add_argument("--separate", dest="composed", action="store_false", default=None,
                     help="each node its own process (what ros2 launch starts)")
    way.add_argument("--composed", dest="composed", action="store_true",
                     help="the plant (or DAQ bridge), estimator, controller and reference in "
                          "one process (the recorder keeps its own); the default")
    p.add_argument("--dds", dest="fast_path", action="store_false",
                   help="composed: the nodes hand each other the samples through DDS, not by "
                        "direct calls (the fast path)")


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    daq = {}
    if args.channel_map:
        daq["channel_map_file"] = str(Path(args.channel_map).resolve())
    if args.calibration:
        daq["calibration_file"] = str(Path(args.calibration).resolve())
    with sample_progress("launch", config.duration, enabled=not args.json) as progress:
        result = launch(config, clock=args.clock, source=args.source, record=args.record,
                        workdir=args.workdir, executor=args.executor, echo=not args.json,
                        composed=args.composed, fast_path=args.fast_path, arm=args.arm,
                        daq=daq, foxglove=args.foxglove, progress=progress)
    summary = {"ok": result.ok, "exit_codes": result.exit_codes,
               "wall_time_s": round(result.wall_time_s, 3), "workdir": str(result.workdir),
               "record": str(result.record) if result.record else None,
               "plant": result.plant_stats}
    if args.json:
        print(json.dumps(summary))
    else:
        rate = result.plant_stats.get("samples", 0) / max(result.wall_time_s, 1e-9)
        print(f"{'finished' if result.ok else 'FAILED'}: {result.plant_stats.get('samples', 0)} "
              f"samples in {result.wall_time_s:.1f} s ({rate:.0f} samples/s); logs in "
              f"{result.workdir}" + (f"; bag {result.record}" if result.record else ""),
              file=sys.stderr)
    if not result.ok:
        print(f"error: {result.message}", file=sys.stderr)
        return 1
    return 0
