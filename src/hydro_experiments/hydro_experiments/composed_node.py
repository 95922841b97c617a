"""Several nodes of the graph in one process, on one executor (a *composed* graph).

::

    composed_node NAME=MODULE [NAME=MODULE ...] --ros-args --params-file FILE

builds each node (``MODULE`` one of the graph's node modules, e.g. ``hydro_plant.node``)
under the name ``NAME``, whose parameters come from ``FILE`` (``NAME: ros__parameters:``,
as ``hydro launch`` writes it), and spins them all on one executor (the first node's
``executor`` parameter). The nodes are the same classes and publish the same topics with
the same QoS as when each runs in its own process; only the delivery between them
changes: Fast DDS hands a sample to a reader in the same process without the
shared-memory transport, and the executor runs the reader's callback without waking
another process. That removes the cost that bounds the separate-process graph (a hop
between processes costs 70-80 us on 2 cores; within one process, 10-20 us; ``hydro
bench`` measures both). The run ends when any node ends it (the plant at the end of
its run) or on SIGINT/SIGTERM; the exit status is the first non-zero one of the nodes.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

from hydro_experiments.launch import NODES
from hydro_msgs_py.node_support import run_nodes

__all__ = ["main", "parse_node_args"]

USAGE = "usage: composed_node NAME=MODULE [NAME=MODULE ...] --ros-args --params-file FILE"


def parse_node_args(argv: Sequence[str]) -> tuple[list[tuple[str, str]], list[str]]:
    """(``[(name, module), ...]``, the ROS arguments) from the command line.

    Raises ``ValueError`` naming the argument that is not ``NAME=MODULE`` of a known
    node module.
    """
    argv = list(argv)
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    nodes = []
    for arg in argv[:split]:
        name, sep, module = arg.partition("=")
        if not sep or not name or module not in NODES:
            raise ValueError(f"argument {arg!r} is not NAME=MODULE (allowed modules: "
                             f"{', '.join(NODES)})")
        nodes.append((name, module))
    if not nodes:
        raise ValueError("no node given")
    if len({n for n, _ in nodes}) != len(nodes):
        raise ValueError(f"node names repeat: {[n for n, _ in nodes]}")
    return nodes, argv[split:]


def _factory(name: str, module: str) -> Callable[[], Any]:
    cls = getattr(importlib.import_module(module), NODES[module][1])
    return lambda: cls(cli_args=["--ros-args", "-r", f"__node:={name}"])


def main(args: list[str] | None = None) -> int:
    """Entry point of ``composed_node`` (``ros2 run hydro_experiments composed_node``)."""
    argv = sys.argv[1:] if args is None else list(args)
    try:
        nodes, ros_args = parse_node_args(argv)
    except ValueError as err:
        print(f"composed_node: error: {err}\n{USAGE}", file=sys.stderr, flush=True)
        return 2
    return run_nodes([_factory(name, module) for name, module in nodes],
                     ["composed_node", *ros_args], name="composed_node")


if __name__ == "__main__":
    sys.exit(main())
