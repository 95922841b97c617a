"""The live view: foxglove_node over the Foxglove WebSocket protocol, its schemas and
the shipped layout.

The graph tests talk to the node as a Foxglove client does (``websockets``, subprotocol
``foxglove.sdk.v1``): JSON ``advertise`` / ``subscribe`` operations, binary message
data frames (opcode 1, subscription id u32, log time u64, payload; little endian).
"""

from __future__ import annotations

import json
import re
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
from rosbags.typesys import Stores, get_typestore
from support.graph import run_node_expecting_exit

from hydro_experiments.live_view import (
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    SUBPROTOCOL,
    LiveViewError,
    message_definition,
    read_port_file,
    served,
)
from hydro_msgs_py.topics import DIAGNOSTICS, TOPIC_TYPES, topics_for_mode

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / "src" / "hydro_experiments" / "foxglove" / "hydro_layout.json"
STORE = get_typestore(Stores.ROS2_JAZZY)
SEPARATOR = "=" * 80
MESSAGE_DATA = 0x01  # binary opcode of a message data frame


# --------------------------------------------------------------------------------------
# Plain rules (no rclpy)
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("msgtype", sorted(set(TOPIC_TYPES.values())))
def test_definition_is_the_concatenated_ros2_text(msgtype: str) -> None:
    text = message_definition(msgtype)
    own, *deps = text.split(SEPARATOR + "\n")
    names = [d.splitlines()[0] for d in deps]
    field_names = [name for name, _ in STORE.fielddefs[msgtype][1]]
    assert [line.split()[1] for line in own.splitlines() if line and "=" not in line
            ] == field_names
    if msgtype != "rosgraph_msgs/msg/Clock":
        assert "MSG: std_msgs/Header" in names  # the dependent types follow, once each
    assert "MSG: builtin_interfaces/Time" in names and len(set(names)) == len(names)


def test_definition_of_an_unknown_type_is_refused() -> None:
    with pytest.raises(LiveViewError, match=r"'hydro_msgs/msg/Nope' has no definition"):
        message_definition("hydro_msgs/msg/Nope")


@pytest.mark.parametrize("topic, expected", [
    ("/hydro/rod/position", True), ("/hydro/new/topic", True), (DIAGNOSTICS, True),
    ("/clock", False), ("/rosout", False), ("/hydrox", False)])
def test_served_topics(topic: str, expected: bool) -> None:
    assert served(topic) is expected


@pytest.mark.parametrize("text", ["", "port\n", "0\n", "70000\n"])
def test_port_file_without_a_port_is_refused(tmp_path: Path, text: str) -> None:
    path = tmp_path / "port"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(LiveViewError, match="allowed: "):
        read_port_file(path)


def _layout_paths() -> list[str]:
    config = json.loads(LAYOUT.read_text(encoding="utf-8"))["configById"]
    paths = [p["value"] for panel in config.values() for p in panel.get("paths", [])]
    paths += [panel["topicPath"] for panel in config.values() if "topicPath" in panel]
    return paths + [panel["topicToRender"] for panel in config.values()
                    if "topicToRender" in panel]


@pytest.mark.parametrize("path", _layout_paths())
def test_layout_paths_name_fields_of_the_graphs_topics(path: str) -> None:
    topic, _, rest = path.partition(".")
    assert served(topic) and topic in TOPIC_TYPES
    if rest:
        field = re.match(r"[a-z_]+", rest).group(0)
        assert field in [name for name, _ in STORE.fielddefs[TOPIC_TYPES[topic]][1]]


def test_layout_has_every_panel_it_lays_out() -> None:
    doc = json.loads(LAYOUT.read_text(encoding="utf-8"))

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(
            node["second"])

    assert sorted(leaves(doc["layout"])) == sorted(doc["configById"])
    assert any(k.startswith("DiagnosticSummary!") for k in doc["configById"])
    assert any("/hydro/sim/state" in p for p in _layout_paths())


def _nodes(tmp_path: Path, **kw: Any):
    from hydro_analysis.runconfig import run_config
    from hydro_experiments.launch import graph_nodes

    config = run_config(mode="pump", reference="step", duration=1.0)
    return graph_nodes(config, record=tmp_path / "bag", rig_file=tmp_path / "rig.yaml",
                       stats_file=tmp_path / "stats.json", **kw)


def test_the_live_view_is_a_node_the_plant_waits_for(tmp_path: Path) -> None:
    plain = {n.name: n for n in _nodes(tmp_path)}
    viewed = {n.name: n for n in _nodes(tmp_path, foxglove=0,
                                        foxglove_port_file=tmp_path / "port")}
    assert set(viewed) - set(plain) == {"foxglove"} and viewed["foxglove"].role == "viewer"
    assert viewed["foxglove"].parameters["port"] == 0
    assert viewed["foxglove"].parameters["port_file"] == str(tmp_path / "port")
    assert viewed["foxglove"].executable == "foxglove_node"
    assert (viewed["plant"].parameters["expected_subscribers"]
            == plain["plant"].parameters["expected_subscribers"] + 1)


def test_composed_graph_keeps_the_live_view_in_its_own_process(tmp_path: Path) -> None:
    from hydro_experiments.launch import COMPOSED, Graph

    graph = Graph(_nodes(tmp_path, foxglove=8765, composed=True), tmp_path / "p.yaml",
                  tmp_path, composed=True)
    procs = graph.processes()
    assert set(procs) == {COMPOSED, "recorder", "foxglove"}
    assert "hydro_experiments.foxglove_node" in procs["foxglove"]
    assert not any("foxglove" in arg for arg in procs[COMPOSED])


@pytest.mark.parametrize("argv, port", [
    ([], None), (["--foxglove"], 8765), (["--foxglove", "0"], 0),
    (["--foxglove", "9000"], 9000)])
@pytest.mark.parametrize("command", [
    ["launch", "--mode", "pump", "--reference", "step", "--duration", "1"],
    ["experiment", "step", "--mode", "pump", "--out", "x"]], ids=["launch", "experiment"])
def test_foxglove_option(command: list[str], argv: list[str], port: int | None) -> None:
    from hydro_experiments.cli import build_parser

    assert build_parser().parse_args([*command, *argv]).foxglove == port


# --------------------------------------------------------------------------------------
# The node in a graph
# --------------------------------------------------------------------------------------

class Client:
    """A Foxglove client in a thread: connects once the port file holds the port,
    subscribes to every channel advertised, keeps every message until the server goes."""

    def __init__(self, port_file: Path, *, deadline_s: float = 300.0) -> None:
        self.port_file = port_file
        self.deadline = time.monotonic() + deadline_s
        self.channels: dict[int, dict[str, Any]] = {}
        self.messages: list[tuple[str, bytes]] = []
        self.listening: list[str] = []  # the node's listening addresses, while it ran
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._watch()
        except BaseException as err:  # noqa: BLE001 - reported by join()
            self.error = err

    def _watch(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        while not self.port_file.exists() or not self.port_file.read_text().strip():
            if time.monotonic() > self.deadline:
                raise TimeoutError("no port file")
            time.sleep(0.02)
        port = read_port_file(self.port_file)
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
            self.listening = _listening_addresses()
            by_sub: dict[int, str] = {}
            while time.monotonic() < self.deadline:
                try:
                    frame = ws.recv(timeout=1.0)
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    return
                if isinstance(frame, bytes):
                    assert frame[0] == MESSAGE_DATA
                    sub, _log_time = struct.unpack_from("<IQ", frame, 1)
                    self.messages.append((by_sub[sub], frame[13:]))
                    continue
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        self.channels[ch["id"]] = ch
                        by_sub[ch["id"]] = ch["topic"]
                        subs.append({"id": ch["id"], "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def join(self) -> None:
        self._thread.join(timeout=max(0.0, self.deadline - time.monotonic()) + 5)
        if self.error is not None:
            raise self.error


def _listening_addresses() -> list[str]:
    """The TCP addresses the foxglove_node child of this process listens on."""
    for child in psutil.Process().children(recursive=True):
        if "hydro_experiments.foxglove_node" in " ".join(child.cmdline()):
            return [f"{c.laddr.ip}:{c.laddr.port}" for c in child.net_connections("tcp")
                    if c.status == psutil.CONN_LISTEN]
    return []


def _bag(path: Path) -> dict[str, list[bytes]]:
    from hydro_bag.reader import BagReader

    out: dict[str, list[bytes]] = {}
    with BagReader(path) as reader:
        for m in reader.messages():
            out.setdefault(m.connection.topic, []).append(bytes(m.data))
    return out


def _launch(tmp_path: Path, name: str, *, duration: float = 1.0, **kw: Any):
    from hydro_analysis.runconfig import run_config
    from hydro_experiments.launch import launch

    config = run_config(mode="pump", reference="step", duration=duration, seed=3)
    result = launch(config, record=tmp_path / f"{name}_bag", workdir=tmp_path / name, **kw)
    assert result.ok, result.message
    return result, _bag(tmp_path / f"{name}_bag")


@pytest.fixture(scope="module")
def watched(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One lockstep run with the live view on any free port, a client connected."""
    from hydro_experiments.domains import lease_domain, local_env
    from hydro_experiments.launch import FOXGLOVE_PORT_FILE

    tmp = tmp_path_factory.mktemp("watched")
    client = Client(tmp / "run" / FOXGLOVE_PORT_FILE)
    with lease_domain() as lease:
        # 3 s of samples (about 1 s of lockstep with the recorder): the plant waits for the
        # live view's rod-position subscription only; its best-effort, volatile subscription
        # of the controller's command may match later (discovery took 1-2 s on a loaded
        # 2-core machine), and a 1 s run once ended before it did
        result, bag = _launch(tmp, "run", duration=3.0, foxglove=0,
                              env=local_env(lease.domain))
    client.join()
    return {"client": client, "result": result, "bag": bag}


@pytest.mark.graph
def test_channels_list_the_graphs_topics_with_their_schemas(watched) -> None:
    channels = {ch["topic"]: ch for ch in watched["client"].channels.values()}
    assert set(topics_for_mode("pump")) <= set(channels)
    for topic, ch in channels.items():
        assert ch["schemaName"] == TOPIC_TYPES[topic], topic
        assert ch["schemaEncoding"] == SCHEMA_ENCODING and ch["encoding"] == MESSAGE_ENCODING
        assert ch["schema"] == message_definition(TOPIC_TYPES[topic])


@pytest.mark.graph
def test_messages_are_the_graphs_bytes_and_decode_as_the_standard_types(watched) -> None:
    received: dict[str, list[bytes]] = {}
    for topic, payload in watched["client"].messages:
        received.setdefault(topic, []).append(payload)
    assert {"/hydro/rod/position", "/hydro/estimate", "/hydro/pump/speed_command"} <= set(
        received)
    for topic, payloads in received.items():
        # passed through unchanged: each message equals the one the recorder has of its
        # stamp (on a loaded machine the recorder may lack some: the publishers give their
        # last samples FLUSH_TIMEOUT_S to be acknowledged, then exit)
        recorded = _by_stamp(watched["bag"][topic])
        both = [p for p in payloads if p[4:12] in recorded]
        assert len(both) >= len(payloads) / 2, (topic, len(both), len(payloads))
        assert all(p in recorded[p[4:12]] for p in both), topic
        msg = STORE.deserialize_cdr(payloads[-1], TOPIC_TYPES[topic])
        assert msg.__msgtype__ == TOPIC_TYPES[topic]
    rod = STORE.deserialize_cdr(received["/hydro/rod/position"][-1],
                                "sensor_msgs/msg/JointState")
    assert list(rod.name) == ["rod"] and len(rod.position) == 1


@pytest.mark.graph
def test_listens_only_on_localhost_by_default(watched) -> None:
    listening = watched["client"].listening
    assert listening and all(a.startswith("127.0.0.1:") for a in listening), listening


@pytest.mark.graph
def test_lockstep_results_are_the_same_with_the_live_view_and_no_client(
        tmp_path: Path, ros_domain) -> None:
    with_view, a = _launch(tmp_path, "with", foxglove=0)
    without, b = _launch(tmp_path, "without")
    assert "foxglove" in with_view.exit_codes and "foxglove" not in without.exit_codes
    assert with_view.plant_stats["samples"] == without.plant_stats["samples"] == 1000
    assert set(a) == set(b)
    for topic in set(a) - {DIAGNOSTICS}:  # diagnostics: wall-clock times and counters
        by_stamp_a, by_stamp_b = _by_stamp(a[topic]), _by_stamp(b[topic])
        common = set(by_stamp_a) & set(by_stamp_b)
        # how many of the last samples the recorder takes before it is stopped depends on
        # timing in any two runs; every sample both recorded is the same, bit for bit
        assert len(common) >= 0.9 * max(len(by_stamp_a), len(by_stamp_b)), (
            topic, len(by_stamp_a), len(by_stamp_b))
        assert all(by_stamp_a[k] == by_stamp_b[k] for k in common), topic


def _by_stamp(messages: list[bytes]) -> dict[bytes, set[bytes]]:
    """Messages by header stamp (the 8 bytes after the CDR encapsulation header)."""
    out: dict[bytes, set[bytes]] = {}
    for m in messages:
        out.setdefault(m[4:12], set()).add(m)
    return out


@pytest.mark.graph
def test_port_in_use_is_refused_with_the_address(ros_domain) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = run_node_expecting_exit("hydro_experiments.foxglove_node", "-p",
                                       f"port:={port}")
    assert done.returncode == 2
    assert f"cannot listen on 127.0.0.1:{port}" in done.stdout + done.stderr


@pytest.mark.graph
def test_bad_port_parameter_is_refused(ros_domain) -> None:
    done = run_node_expecting_exit("hydro_experiments.foxglove_node", "-p", "port:=70000")
    assert done.returncode == 2
    assert "parameter 'port' = 70000 is not allowed" in done.stdout + done.stderr


LATE_PUBLISHER = """
import sys, rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("late")
pub = node.create_publisher(JointState, "/hydro/test/late", 10)
msg = JointState(name=["late"], position=[1.5])
seen = {"published": 0, "matched": 0}

def send():
    pub.publish(msg)
    seen["published"] += 1
    seen["matched"] = pub.get_subscription_count()

node.create_timer(0.05, send)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print(f"late publisher: published {seen['published']}, matched subscriptions {seen['matched']}")
"""


@pytest.mark.graph
def test_a_topic_that_appears_later_is_advertised_and_served(tmp_path: Path, ros_domain
                                                             ) -> None:
    import sys

    from support.graph import node_command, processes

    port_file = tmp_path / "port"
    client = Client(port_file, deadline_s=120.0)
    view = node_command("hydro_experiments.foxglove_node", "-p", "port:=0", "-p",
                        f"port_file:={port_file}")
    with processes(view) as (node_proc,):
        deadline = time.monotonic() + 60  # the node is up: the client is connected
        while not client.listening and client.error is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "/hydro/test/late" not in {ch["topic"] for ch in client.channels.values()}
        with processes([sys.executable, "-c", LATE_PUBLISHER]) as (late_proc,):
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not any(
                    t == "/hydro/test/late" for t, _ in client.messages):
                time.sleep(0.05)
    client.join()
    # what each side saw (the node logs the messages it received per topic at its end)
    outputs = "\n".join(p.stdout.read().decode(errors="replace") for p in (late_proc, node_proc))
    late = [ch for ch in client.channels.values() if ch["topic"] == "/hydro/test/late"]
    assert len(late) == 1 and late[0]["schemaName"] == "sensor_msgs/msg/JointState", outputs
    payloads = [p for t, p in client.messages if t == "/hydro/test/late"]
    assert payloads, f"advertised, but no message reached the client:\n{outputs}"
    payload = payloads[0]
    msg = STORE.deserialize_cdr(payload, "sensor_msgs/msg/JointState")
    assert list(msg.name) == ["late"] and list(msg.position) == [1.5]
