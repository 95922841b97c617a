"""``hydro params show``: the rig parameter set as YAML, in the schema ``--params`` accepts."""

from __future__ import annotations

import argparse

from hydro_plant.params import load_params, params_to_yaml


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("params", help="show the rig parameters (YAML)")
    psub = p.add_subparsers(dest="params_command", required=True, metavar="ACTION")
    show = psub.add_parser("show", help="print the parameters as YAML (defaults, or --params)")
    show.add_argument("--mode", choices=("pump", "valve"),
                      help="leave out the other drive's circuit section")
    show.add_argument("--params", metavar="FILE", help="show this file's set instead of defaults")
    show.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    print(params_to_yaml(load_params(args.params), mode=args.mode), end="")
    return 0
