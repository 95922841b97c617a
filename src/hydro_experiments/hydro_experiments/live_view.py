"""The live view's plain rules: which topics it serves and how their schemas read.

``foxglove_node`` (:mod:`hydro_experiments.foxglove_node`) passes the graph's serialized
messages (CDR) unchanged to Foxglove over its WebSocket protocol; Foxglove decodes
them from the schema each channel advertises: encoding ``ros2msg``, the full message
definition as a ROS 2 concatenated definition (the type's own fields, then every
dependent type after a line of 80 ``=`` and ``MSG: package/Type``), the text
rosbag2 stores in a bag's ``message_definition``. Everything here is plain Python
(rosbags' typestore), so the rules are tested without rclpy.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.topics import DIAGNOSTICS

__all__ = ["SCHEMA_ENCODING", "MESSAGE_ENCODING", "SUBPROTOCOL", "DEFAULT_HOST",
           "DEFAULT_PORT", "LiveViewError", "served", "message_definition",
           "read_port_file"]

SCHEMA_ENCODING = "ros2msg"  #: Foxglove schema encoding of a ROS 2 .msg definition
MESSAGE_ENCODING = "cdr"  #: the graph's serialization, passed through
SUBPROTOCOL = "foxglove.sdk.v1"  #: WebSocket subprotocol of foxglove-sdk's server
DEFAULT_HOST = "127.0.0.1"  #: only this machine, unless asked otherwise
DEFAULT_PORT = 8765  #: Foxglove's usual port
_PREFIX = "/hydro/"


class LiveViewError(HydroError):
    """A topic type without a definition, a port file that does not hold a port."""


def served(topic: str) -> bool:
    """Whether the live view serves ``topic``: every ``/hydro/...`` topic and
    ``/diagnostics`` (not ``/clock``, whose time every message's stamp already has)."""
    return topic.startswith(_PREFIX) or topic == DIAGNOSTICS


@cache
def message_definition(msgtype: str) -> str:
    """The ROS 2 concatenated message definition of ``msgtype`` (Jazzy's types).

    Parameters
    ----------
    msgtype
        A type name such as ``sensor_msgs/msg/JointState``.

    Returns
    -------
    str
        The type's fields, then each dependent type (``std_msgs/Header``,
        ``builtin_interfaces/Time``, ...) after a separator line and ``MSG: name``.

    Raises
    ------
    LiveViewError
        The type is not in the Jazzy typestore.
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if msgtype not in store.fielddefs:
        raise LiveViewError(f"message type {msgtype!r} has no definition in the Jazzy "
                            f"typestore (allowed: standard ROS 2 types such as "
                            f"sensor_msgs/msg/JointState)")
    text, _md5 = store.generate_msgdef(msgtype, ros_version=2)
    return text


def read_port_file(path: str | Path) -> int:
    """The port a ``foxglove_node`` wrote to its ``port_file``.

    Raises
    ------
    LiveViewError
        The file does not hold a port number 1..65535.
    """
    text = Path(path).read_text(encoding="utf-8").strip()
    try:
        port = int(text)
    except ValueError:
        raise LiveViewError(f"port file {str(path)!r} holds {text!r} (allowed: a port "
                            f"number 1..65535)") from None
    if not 1 <= port <= 65535:
        raise LiveViewError(f"port file {str(path)!r} holds {port!r} (allowed: 1..65535)")
    return port

