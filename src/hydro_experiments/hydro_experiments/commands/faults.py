"""``hydro faults``: the fault campaign (:mod:`hydro_experiments.faults`).

Runs each scenario on the simulated graph (``daq-sim`` where the DAQ bridge is
involved) and prints one row per scenario: its name, what must happen, what was
observed, PASS or FAIL (``--json``: a JSON list of objects with ``scenario``,
``expected``, ``observed``, ``passed``, ``seconds`` and ``details``; ``details`` holds
the measurements, the checks and the timing targets). A scenario passes on its checks;
its timing targets (wall-clock rates and reaction times with a tight slack) are reported
beside them. Progress lines go to stderr. Every process runs on a private ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and is stopped by pid.

Options: ``--only NAME[,NAME]`` runs some scenarios, ``--list`` lists them (with what
each expects) without running anything, ``--workdir DIR`` keeps every scenario's logs,
parameters and bags in ``DIR/<scenario>`` (default: a temporary directory, removed when
every scenario passed and kept, its path printed, otherwise).

Exit status: 0 when every scenario passed, 1 when one failed, 2 for a bad option (an
unknown scenario name).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import textwrap
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("faults", help="run the fault campaign on the simulated graph (killed "
                                      "nodes, bad values and stamps, floods, sensor faults, "
                                      "bad parameters, recorder failures)")
    p.add_argument("--only", metavar="NAME[,NAME]",
                   help="run only these scenarios (comma separated; see --list)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--workdir", metavar="DIR",
                   help="keep each scenario's logs, parameters and bags in DIR/<scenario>")
    p.add_argument("--json", action="store_true",
                   help="print a JSON list (scenario, expected, observed, passed, seconds, "
                        "details)")
    p.set_defaults(run=run)


def _row(text: str, indent: str, width: int = 100) -> str:
    return textwrap.fill(text, width=width, initial_indent=indent,
                         subsequent_indent=" " * len(indent))


def run(args: argparse.Namespace) -> int:
    from hydro_experiments.faults import SCENARIOS, FaultsError, run_campaign
    from hydro_experiments.faults.results import report_json

    if args.list:
        for name, sc in SCENARIOS.items():
            print(_row(sc.expected, f"{name:<28}"))
        return 0
    names = [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None
    unknown = [n for n in names or () if n not in SCENARIOS]
    if unknown:
        raise FaultsError(f"--only: scenario(s) {', '.join(repr(u) for u in unknown)} do not "
                          f"exist (allowed: {', '.join(SCENARIOS)})")
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="hydro-faults-"))
    results = run_campaign(names, workdir=workdir,
                           progress=lambda line: print(f"faults: {line}", file=sys.stderr,
                                                       flush=True))
    failed = [r for r in results if not r.passed]
    if args.json:
        print(report_json(results))
    else:
        for r in results:
            print(f"{'PASS' if r.passed else 'FAIL'}  {r.scenario}  ({r.seconds:.1f} s)")
            print(_row(r.expected, "      expected: "))
            print(_row(r.observed, "      observed: "))
        total = sum(r.seconds for r in results)
        print(f"{len(results) - len(failed)}/{len(results)} scenarios passed in {total:.0f} s")
    if failed or args.workdir:
        print(f"faults: logs, parameters and bags in {workdir}", file=sys.stderr)
    else:
        shutil.rmtree(workdir, ignore_errors=True)
    return 1 if failed else 0
