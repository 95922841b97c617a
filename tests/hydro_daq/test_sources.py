"""One command source and no network exposure, without ROS (hydro_daq.sources,
hydro_daq.arming.network_refusal, and the cycle's source checks on the sim backend)."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from hydro_daq.arming import network_refusal
from hydro_daq.backends.sim import SimBackend
from hydro_daq.bridge import Bridge, BridgeConfig
from hydro_daq.calibration import default_calibration
from hydro_daq.channels import default_channel_map
from hydro_daq.cycle import GRAPH_CHECK_NS, BridgeCycle, Hooks
from hydro_daq.safety import Reason, State, default_safety_config
from hydro_daq.sources import Source, arming_source, node_name, source_verdict
from hydro_daq.watchdog import LockstepWatchdog
from hydro_plant.params import RigParams

MS = 1_000_000
TOPIC = "/hydro/pump/speed_command"
CONTROLLER = Source("01aa", "/controller")
SECOND = Source("02bb", "/hydro_probe_1")
UNNAMED = Source("03cc" * 6, "")
P1, P2 = "pump1_speed_command_rev_per_s", "pump2_speed_command_rev_per_s"


def test_the_source_rules_import_without_rclpy() -> None:
    code = "import sys, hydro_daq.sources, hydro_daq.arming; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------------- the rule
@pytest.mark.parametrize("namespace, name, expected", [
    ("/", "controller", "/controller"), ("/rig", "controller", "/rig/controller"),
    ("_NODE_NAMESPACE_UNKNOWN_", "_NODE_NAME_UNKNOWN_", ""), ("/", "", "")])
def test_node_names_from_the_graph(namespace: str, name: str, expected: str) -> None:
    assert node_name(namespace, name) == expected


def test_arming_takes_the_one_publisher() -> None:
    assert arming_source([CONTROLLER], 1, topic=TOPIC) == (CONTROLLER, None)


@pytest.mark.parametrize("publishers, matched, message", [
    ([], 0, "nothing publishes /hydro/pump/speed_command"),
    ([CONTROLLER, SECOND], 2, r"2 publishers .*\(/controller, /hydro_probe_1\): one command "
                              r"source only.*multiple_command_sources"),
    ([CONTROLLER], 2, r"2 publishers .*1 not yet in the ROS graph"),
    ([], 1, "not yet in the ROS graph"),
])
def test_arming_is_refused_unless_exactly_one_publisher(publishers: list[Source], matched: int,
                                                        message: str) -> None:
    source, refusal = arming_source(publishers, matched, topic=TOPIC)
    assert source is None and refusal is not None
    assert refusal.startswith("arm() refused: ")
    assert re.search(message, refusal), refusal


@pytest.mark.parametrize("publishers, matched", [([CONTROLLER], 1), ([CONTROLLER], None),
                                                 ([], 0), ([], None)])
def test_the_armed_publisher_alone_is_no_second_source(publishers: list[Source],
                                                       matched: int | None) -> None:
    assert source_verdict(CONTROLLER, publishers, matched, topic=TOPIC) is None


@pytest.mark.parametrize("publishers, matched, named", [
    ([CONTROLLER, SECOND], 2, "/hydro_probe_1 publishes"),
    ([SECOND], 1, "/hydro_probe_1 publishes"),  # the armed one replaced: another GID
    ([CONTROLLER, UNNAMED], None, "an unnamed node (gid 03cc"),
    ([CONTROLLER], 2, "2 publishers of /hydro/pump/speed_command matched"),
    ([CONTROLLER, Source("04dd", "/controller")], 2,  # a second launch's controller
     "another /controller (gid 04dd) publishes"),
])
def test_another_publisher_is_a_second_source(publishers: list[Source], matched: int | None,
                                              named: str) -> None:
    verdict = source_verdict(CONTROLLER, publishers, matched, topic=TOPIC)
    assert verdict is not None and named in verdict and "/controller" in verdict


# ---------------------------------------------------------------------- network exposure
@pytest.mark.parametrize("env", [
    {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "ROS_STATIC_PEERS": "127.0.0.1"},
])
def test_discovery_on_the_host_may_arm(env: dict[str, str]) -> None:
    assert network_refusal(env, allow_network=False) is None


@pytest.mark.parametrize("env, shown", [
    ({}, "unset (the rmw default: SUBNET)"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, "'SUBNET'"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}, "'SYSTEM_DEFAULT'"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "localhost"}, "'localhost'"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "ROS_STATIC_PEERS": " "}, "'OFF'"),
])
def test_discovery_beyond_the_host_is_refused_naming_the_variable(env: dict[str, str],
                                                                  shown: str) -> None:
    refusal = network_refusal(env, allow_network=False)
    assert refusal is not None
    assert f"ROS_AUTOMATIC_DISCOVERY_RANGE = {shown}" in refusal
    assert "allow_network: true" in refusal


def test_allow_network_lifts_the_refusal() -> None:
    assert network_refusal({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},
                           allow_network=True) is None


# ---------------------------------------------------------------------- in the cycle
class Graph:
    """What the node's graph queries would answer."""

    def __init__(self) -> None:
        self.publishers = [CONTROLLER]
        self.queries = 0
        self.outputs: list[tuple[int, list[float]]] = []
        self.trips = 0

    @property
    def matched(self) -> int:
        return len(self.publishers)

    def query(self) -> list[Source]:
        self.queries += 1
        return list(self.publishers)

    def new_trip(self) -> None:
        self.trips += 1


def _armed(*, lockstep: bool = False) -> tuple[BridgeCycle, Graph]:
    rig = RigParams()
    cmap = default_channel_map("pump")
    cal = default_calibration(rig)
    bridge = Bridge(BridgeConfig(cmap, cal, default_safety_config(cmap, cal, rig)),
                    SimBackend(cmap, cal, rig, noise=False))
    bridge.open()
    g = Graph()
    hooks = Hooks(publish_outputs=lambda ns, v: g.outputs.append((ns, v)), new_trip=g.new_trip,
                  matched_publishers=lambda: g.matched, command_publishers=g.query,
                  pause=lambda _s: None)
    cycle = BridgeCycle(bridge, lockstep=lockstep,
                        watchdog=LockstepWatchdog(20 * MS, 2000 * MS), hooks=hooks,
                        command_topic=TOPIC)
    cycle.start()  # lockstep: sample 0 read and checked
    if not lockstep:
        cycle.realtime_sample(0, 0)
    source, refusal = arming_source(g.query(), g.matched, topic=TOPIC)
    assert refusal is None
    cycle.arm(0, source)
    return cycle, g


def test_a_second_publishers_command_never_reaches_an_output() -> None:
    cycle, g = _armed()
    cycle.offer(cycle.receive(0, {P1: -1.0, P2: 1.0}))
    cycle.realtime_sample(MS, MS)
    assert g.outputs[-1][1][2] == 1.0  # the controller's command: enabled
    g.publishers.append(SECOND)  # matched: its command may come next
    cycle.offer(cycle.receive(MS, {P1: 5.0, P2: -5.0}))
    cycle.realtime_sample(2 * MS, 2 * MS)
    assert cycle.bridge.supervisor.trip_reason == Reason.MULTIPLE_COMMAND_SOURCES
    assert all(v == [0.0, 0.0, 0.0] for ns, v in g.outputs if ns >= 2 * MS)
    assert "/hydro_probe_1" in cycle.record.trip_info["message"]
    assert cycle.record.counts["commands_applied"] == 1


def test_the_matched_count_is_cheap_the_graph_is_asked_at_the_trip_only() -> None:
    cycle, g = _armed()
    asked = g.queries
    for k in range(1, 50):
        cycle.realtime_sample(k * MS, k * MS)
    assert g.queries == asked


def test_the_graph_check_trips_on_a_publisher_that_replaced_the_armed_one() -> None:
    cycle, g = _armed()
    g.publishers = [SECOND]  # same count, another GID
    cycle.realtime_sample(MS, MS)
    assert cycle.bridge.supervisor.state == State.ARMED  # the count cannot see it
    cycle.graph_check(0)
    assert cycle.bridge.supervisor.trip_reason == Reason.MULTIPLE_COMMAND_SOURCES
    assert "/hydro_probe_1 publishes" in cycle.record.trip_info["message"]
    assert cycle.record.command_sources == "/hydro_probe_1"


def test_the_graph_check_runs_at_10_hz_and_marks_the_armed_source() -> None:
    cycle, g = _armed()
    cycle.graph_check(0)
    assert cycle.record.command_sources == "/controller (armed)"
    g.publishers.append(SECOND)
    cycle.graph_check(GRAPH_CHECK_NS - 1)  # too soon: not asked
    assert cycle.bridge.supervisor.state == State.ARMED
    cycle.graph_check(GRAPH_CHECK_NS)
    assert cycle.bridge.supervisor.trip_reason == Reason.MULTIPLE_COMMAND_SOURCES
    assert cycle.record.command_sources == "/controller (armed), /hydro_probe_1"


def test_a_node_named_after_the_trip_is_added_to_the_trip_message() -> None:
    cycle, g = _armed()
    g.publishers.append(UNNAMED)
    cycle.realtime_sample(MS, MS)
    assert "an unnamed node" in cycle.record.trip_info["message"]
    trips = g.trips
    g.publishers[-1] = Source(UNNAMED.gid, "/hydro_probe_1")  # the graph names it now
    cycle.graph_check(0)
    assert "/hydro_probe_1 publishes" in cycle.record.trip_info["message"]
    assert "/hydro_probe_1" in cycle.bridge.supervisor.trip_message
    assert g.trips == trips + 1  # the diagnostics published soon


def test_lockstep_a_second_publisher_trips_at_the_sample_that_would_apply() -> None:
    cycle, g = _armed(lockstep=True)
    g.publishers.append(SECOND)
    command = cycle.receive(0, {P1: 5.0, P2: -5.0})
    cycle.lockstep_command(command, 0, running=True, arrived_ns=0)
    cycle.lockstep_apply(0)
    assert cycle.bridge.supervisor.trip_reason == Reason.MULTIPLE_COMMAND_SOURCES
    assert g.outputs[-1] == (0, [0.0, 0.0, 0.0])


# ---------------------------------------------------------------------- the fast path
def test_fast_path_a_second_publisher_counted_in_the_graph_trips_naming_it() -> None:
    """Composed on the fast path the command input has no DDS subscription: the matched
    count stays 1 (the in-process controller) and the graph's count tells."""
    cycle, g = _armed()
    cycle.sources_counted(1)  # the armed controller alone
    assert cycle.bridge.supervisor.state == State.ARMED
    g.publishers.append(SECOND)  # a controller_node in another process
    cycle.sources_counted(2)
    assert cycle.bridge.supervisor.trip_reason == Reason.MULTIPLE_COMMAND_SOURCES
    assert "/hydro_probe_1" in cycle.record.trip_info["message"]
    assert g.outputs[-1][1] == [0.0, 0.0, 0.0]


def test_fast_path_the_publishers_counted_while_disarmed_trip_nothing() -> None:
    cycle, g = _armed()
    cycle.disarm(MS)
    g.publishers.append(SECOND)
    cycle.sources_counted(2)
    assert cycle.bridge.supervisor.state == State.DISARMED
