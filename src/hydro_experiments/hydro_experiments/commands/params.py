"""``hydro params show``: the rig parameter set as YAML, in the schema ``--params`` accepts."""

from __future__ import annotations

import argparse

from hydro_plant.params import load_params, params_to_yaml


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("params", help="the rig parameters (YAML) and the nodes' parameters")
    psub = p.add_subparsers(dest="params_command", required=True, metavar="ACTION")
    show = psub.add_parser("show", help="print the parameters as YAML (defaults, or --params)")
    show.add_argument("--mode", choices=("pump", "valve"),
                      help="leave out the other drive's circuit section")
    show.add_argument("--params", metavar="FILE", help="show this file's set instead of defaults")
    show.set_defaults(run=run)
    nodes = psub.add_parser("nodes", help="every node's ROS parameters: default, unit, range")
    nodes.add_argument("--markdown", action="store_true", help="as the README's tables")
    nodes.set_defaults(run=run_nodes)


def run(args: argparse.Namespace) -> int:
    print(params_to_yaml(load_params(args.params), mode=args.mode), end="")
    return 0


def run_nodes(args: argparse.Namespace) -> int:
    from hydro_experiments.node_docs import NODES, node_specs, parameter_markdown

    if args.markdown:
        print(parameter_markdown())
        return 0
    for exe, (package, _) in NODES.items():
        print(f"{exe} ({package}):")
        for s in node_specs(exe):
            unit = f" [{s.unit}]" if s.unit else ""
            print(f"  {s.name} = {s.default!r}{unit}: {s.description} (allowed: {s.allowed()})")
    return 0
