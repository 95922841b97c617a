"""The ``hydro`` command line.

Each command lives in :mod:`hydro_experiments.commands` (``hydro bag``: :mod:`hydro_bag.commands`)
as a module with
``add_parser(subparsers)`` and ``run(args) -> int``. Library errors
(:class:`~hydro_plant.errors.HydroError`) become ``error: ...`` on stderr and exit
status 2; nothing else here turns exceptions into exit codes. SIGTERM (``kill``, a service
manager, a CI timeout) stops a command as Ctrl-C does — a launch stops its graph, whose
nodes run in sessions of their own and would otherwise outlive it — and exits 143.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
from collections.abc import Sequence

from hydro_plant.errors import HydroError

COMMANDS = {name: f"hydro_experiments.commands.{name}" for name in (
    "bench", "daq", "design", "experiment", "faults", "launch", "params", "simulate",
    "topic")}
COMMANDS["bag"] = "hydro_bag.commands"
COMMANDS["analyze"] = "hydro_analysis.commands"
"""The module of each command (``add_parser(subparsers)``, ``run(args) -> int``)."""


class _Parser(argparse.ArgumentParser):
    """Takes values that start with a minus and a digit (``--poles -31.4,-600,-700``)."""

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every command's sub-parser."""
    import importlib

    parser = _Parser(
        prog="hydro",
        description="hydro-servo: electro-hydraulic position servo drives (pump or valve) "
                    "on a simulated plant or a real rig, and their results.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in sorted(COMMANDS):
        module = importlib.import_module(COMMANDS[name])
        module.add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: unwinds as Ctrl-C does (every ``except KeyboardInterrupt`` that
    stops processes runs)."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hydro``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main_thread else None
    try:
        return int(args.run(args) or 0)
    except HydroError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except Terminated:
        print("terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hydro ... | head`: the reader left; not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        if in_main_thread:  # None: the previous handler was not set from Python
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


if __name__ == "__main__":  # pragma: no cover
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # kill -USR1: the stacks
    sys.exit(main())
