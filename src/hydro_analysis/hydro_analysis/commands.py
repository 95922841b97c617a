"""``hydro analyze``: the analysis and report of ``hydro experiment`` on recorded bags.

``hydro analyze PATH --out DIR``: PATH is an experiment directory (with ``run.json``:
all its runs), one bag of an experiment (its run as recorded), or any other bag —
a rig's, or one from ``hydro launch --record`` — whose run is inferred from its
records (mode from the topics; kind from the reference: drive voltage -> openloop,
constant -> hold, square wave -> step, sweep -> closedloop, or friction when the
recorded controller gains are proportional; bandwidth from the recorded gains).
``--kind``, ``--params``, ``--bandwidth`` override the inference.
"""

from __future__ import annotations

import argparse
import sys

from hydro_analysis.runspec import ANALYSES


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="analyse recorded bag(s) and write the report",
                       description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("path", metavar="BAG", help="a bag directory or an experiment directory")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="where metrics.json, report.html and the figures go")
    p.add_argument("--kind", choices=ANALYSES,
                   help="the run's kind, for a bag without run.json (default: inferred)")
    p.add_argument("--params", metavar="FILE",
                   help="rig parameter file, for a bag without run.json (default the thesis')")
    p.add_argument("--bandwidth", type=float, metavar="HZ",
                   help="design bandwidth, for a bag without run.json (default: from the "
                        "recorded controller gains)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from hydro_analysis.analyze import analyse_path, summary_lines

    def say(line: str) -> None:
        print(f"analyze: {line}", file=sys.stderr, flush=True)

    analysis = analyse_path(args.path, args.out, kind=args.kind, params=args.params,
                            bandwidth=args.bandwidth, progress=say)
    for line in summary_lines(analysis.metrics):
        say(line)
    return 0
