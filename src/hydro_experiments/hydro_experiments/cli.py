"""The ``hydro`` command line.

Each command lives in :mod:`hydro_experiments.commands` as a module with
``add_parser(subparsers)`` and ``run(args) -> int``. Library errors
(:class:`~hydro_plant.errors.HydroError`) become ``error: ...`` on stderr and exit
status 2; nothing else here turns exceptions into exit codes.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence

from hydro_plant.errors import HydroError

COMMANDS = ("analyze", "bag", "bench", "daq", "design", "experiment", "faults", "launch",
            "params", "simulate", "topic")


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
    for name in COMMANDS:
        module = importlib.import_module(f"hydro_experiments.commands.{name}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hydro``."""
    from hydro_msgs_py.node_support import use_fastdds_profile

    use_fastdds_profile()  # for the commands that start rclpy (topic, daq) and their children
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except HydroError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hydro ... | head`: the reader left; not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
