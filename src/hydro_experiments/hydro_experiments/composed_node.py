"""Several nodes of the graph in one process, on one executor (a *composed* graph).

::

    composed_node [--delivery direct|dds] NAME=MODULE [NAME=MODULE ...] \
        --ros-args --params-file FILE

builds each node (``MODULE`` one of the graph's node modules, e.g. ``hydro_plant.node``)
under the name ``NAME``, whose parameters come from ``FILE`` (``NAME: ros__parameters:``,
as ``hydro launch`` writes it), and spins them all on one executor (the first node's
``executor`` parameter). The nodes are the same classes and publish the same topics with
the same QoS as when each runs in its own process; only the delivery between them
changes:

* ``--delivery direct`` (the default with a sample source, the plant or the DAQ bridge:
  the *fast path*): a sample goes from the source through the estimator and the
  controller to the applied command by direct, in-order calls on the same serialized
  messages (:mod:`hydro_msgs_py.intra_process`, the ros2_control pattern); the source's
  loop runs in the executor's thread and sends the next sample itself, not from within
  the command's delivery (:mod:`hydro_daq.direct` for the bridge); every topic is still
  published to DDS for other processes (recorder, observers, a node run separately),
  once the sample's command is in. An input whose topic no node of the process
  publishes stays a DDS subscription.
* ``--delivery dds``: through DDS within the process: Fast DDS hands a sample to a
  reader in the same process without the shared-memory transport, and the executor runs
  the reader's callback without waking another process (10-20 us a hop, against 70-80
  us between processes on 2 cores).

On the fast path of a process that holds the whole loop (a source, the estimator and
the controller), the DDS publications are for observers only, and Fast DDS sends them
from its own thread (``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``, unless the
environment sets a mode): a write to a matched reader in another process (a recorder)
cost the loop thread about 14 us synchronously, the loop's CPU per sample 317 against
174-193 us in a recorded lockstep valve run. Where a node of the loop is in another
process, its samples cross DDS on the critical path and the mode stays rmw's default.

``hydro bench`` measures the three ways. The run ends when any node ends it (the plant
at the end of its run) or on SIGINT/SIGTERM; the exit status is the first non-zero one
of the nodes.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from hydro_experiments.launch import NODES

__all__ = ["main", "parse_node_args", "parse_delivery", "choose_delivery", "publication_mode",
           "DELIVERIES"]

USAGE = ("usage: composed_node [--delivery direct|dds] NAME=MODULE [NAME=MODULE ...] "
         "--ros-args --params-file FILE")
DELIVERIES = ("direct", "dds")  #: between the nodes of the process
LOOP_SOURCES = ("hydro_plant.node", "hydro_daq.node")  #: sources whose loop drives the fast path
LOOP_NODES = ("hydro_estimator.node", "hydro_controller.node")  #: ... and the rest of the loop
PUBLICATION_MODE = "RMW_FASTRTPS_PUBLICATION_MODE"


def parse_delivery(argv: Sequence[str]) -> tuple[str | None, list[str]]:
    """(the delivery, None when not given; the rest of ``argv``): a leading
    ``--delivery direct|dds``.

    Raises ``ValueError`` for a delivery that is not one of :data:`DELIVERIES`.
    """
    argv = list(argv)
    if not argv or not argv[0].startswith("--delivery"):
        return None, argv
    name, sep, value = argv[0].partition("=")
    if name != "--delivery":
        raise ValueError(f"argument {argv[0]!r} is not --delivery")
    rest = argv[1:]
    if not sep:
        value, rest = (rest[0], rest[1:]) if rest else ("", rest)
    if value not in DELIVERIES:
        raise ValueError(f"--delivery {value!r} is not allowed (allowed: {', '.join(DELIVERIES)})")
    return value, rest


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


def choose_delivery(given: str | None, modules: Sequence[str]) -> str:
    """The delivery of a process of ``modules``: ``direct`` when a sample source among
    them (:data:`LOOP_SOURCES`: the plant, the DAQ bridge) drives the fast path, else
    ``dds``; ``given`` if it is possible.

    Raises ``ValueError`` for ``direct`` (given or by default) with two sample sources
    (the fast path has one loop, the source's).
    """
    sources = [m for m in modules if m in LOOP_SOURCES]
    if given != "dds" and len(sources) > 1:
        raise ValueError(f"--delivery direct is not possible with {len(sources)} sample sources "
                         f"({', '.join(sources)}; allowed: one, whose loop drives the others)")
    if given is not None:
        return given
    return "direct" if sources else "dds"


def publication_mode(delivery: str, modules: Sequence[str]) -> str | None:
    """The Fast DDS publication mode of a process of ``modules``: ``ASYNCHRONOUS`` on the
    fast path with the whole loop in the process (its DDS publications are off the
    critical path), else ``None`` (rmw's default)."""
    whole_loop = (any(m in LOOP_SOURCES for m in modules)
                  and all(m in modules for m in LOOP_NODES))
    return "ASYNCHRONOUS" if delivery == "direct" and whole_loop else None


def _factory(name: str, module: str) -> Callable[[], Any]:
    cls = getattr(importlib.import_module(module), NODES[module][1])
    return lambda: cls(cli_args=["--ros-args", "-r", f"__node:={name}"])


def main(args: list[str] | None = None) -> int:
    """Entry point of ``composed_node`` (``ros2 run hydro_experiments composed_node``)."""
    from hydro_msgs_py.node_support import run_nodes  # rclpy: only here (the rules above are plain)

    argv = sys.argv[1:] if args is None else list(args)
    try:
        given, argv = parse_delivery(argv)
        nodes, ros_args = parse_node_args(argv)
        modules = [module for _name, module in nodes]
        delivery = choose_delivery(given, modules)
    except ValueError as err:
        print(f"composed_node: error: {err}\n{USAGE}", file=sys.stderr, flush=True)
        return 2
    mode = publication_mode(delivery, modules)
    if mode is not None:  # read when rclpy's context is made (run_nodes)
        os.environ.setdefault(PUBLICATION_MODE, mode)
    return run_nodes([_factory(name, module) for name, module in nodes],
                     ["composed_node", *ros_args], name="composed_node",
                     fast_path=delivery == "direct")


if __name__ == "__main__":
    sys.exit(main())
