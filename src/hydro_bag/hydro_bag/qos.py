"""QoS profiles as rosbag2 stores them (rosbags' ``Qos``), and as a subscription needs them."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from hydro_bag.format import _MAX_TIME_NS
from hydro_msgs_py.units import NS_PER_S
from hydro_plant.errors import ParameterError

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile



# --------------------------------------------------------------------------------------
# QoS profiles as rosbag2 stores them
# --------------------------------------------------------------------------------------

def _policy(enum: Any, value: int | str, what: str) -> Any:
    try:
        if isinstance(value, str):
            return enum.__members__[value.upper()]
        return enum(int(value))
    except (KeyError, ValueError):
        allowed = ", ".join(f"{m.name.lower()}={m.value}" for m in enum)
        raise ParameterError(f"QoS {what} {value!r} is not one of: {allowed}") from None


def _qos_time(ns: int, what: str) -> QosTime:
    ns = int(ns)
    if not 0 <= ns < _MAX_TIME_NS:
        raise ParameterError(f"QoS {what} {ns!r} ns is outside [0, 2**63) ns")
    return QosTime(ns // NS_PER_S, ns % NS_PER_S)


def qos_profile(
    *,
    history: int | str = "keep_last",
    depth: int = 10,
    reliability: int | str = "reliable",
    durability: int | str = "volatile",
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: int | str = "system_default",
    liveliness_lease_duration_ns: int = 0,
    avoid_ros_namespace_conventions: bool = False,
) -> Qos:
    """One offered QoS profile, as ``offered_qos_profiles`` in rosbag2 metadata holds it.

    Policies are given as the rmw enum values (the integer values of rclpy's
    ``HistoryPolicy``, ``ReliabilityPolicy``, ``DurabilityPolicy``, ``LivelinessPolicy``,
    which are the same as rosbags') or their names (``"best_effort"``), durations in
    integer nanoseconds (``rclpy.duration.Duration.nanoseconds``; ``2**63 - 1`` is
    rmw's "infinite", stored as ``sec: 9223372036, nsec: 854775807`` like rosbag2 does).

    Returns
    -------
    rosbags.interfaces.Qos
        Pass a list of these to :meth:`BagWriter.add_topic`.

    Raises
    ------
    ParameterError
        An unknown policy, a negative depth or duration.
    """
    if int(depth) < 0:
        raise ParameterError(f"QoS depth {depth!r} must be >= 0")
    return Qos(
        _policy(QosHistory, history, "history"),
        int(depth),
        _policy(QosReliability, reliability, "reliability"),
        _policy(QosDurability, durability, "durability"),
        _qos_time(deadline_ns, "deadline"),
        _qos_time(lifespan_ns, "lifespan"),
        _policy(QosLiveliness, liveliness, "liveliness"),
        _qos_time(liveliness_lease_duration_ns, "liveliness_lease_duration"),
        bool(avoid_ros_namespace_conventions),
    )


def qos_fields(qos: Qos) -> dict[str, int | bool]:
    """The inverse of :func:`qos_profile`: policies as rmw integers, durations in ns.

    A player builds ``rclpy.qos.QoSProfile(history=d["history"], depth=d["depth"], ...,
    deadline=Duration(nanoseconds=d["deadline_ns"]), ...)`` from it.
    """
    def ns(t: QosTime) -> int:
        return t.sec * NS_PER_S + t.nsec

    return {
        "history": qos.history.value,
        "depth": qos.depth,
        "reliability": qos.reliability.value,
        "durability": qos.durability.value,
        "deadline_ns": ns(qos.deadline),
        "lifespan_ns": ns(qos.lifespan),
        "liveliness": qos.liveliness.value,
        "liveliness_lease_duration_ns": ns(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


def qos_text(qos: Qos) -> str:
    """``reliable/volatile/keep_last(10)``: a QoS profile in one short line."""
    depth = f"({qos.depth})" if qos.history == QosHistory.KEEP_LAST else ""
    return (f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}/"
            f"{qos.history.name.lower()}{depth}")


# --------------------------------------------------------------------------------------
# As a subscription needs them (rclpy, imported only by the nodes and `hydro topic`)
# --------------------------------------------------------------------------------------

def message_class(msgtype: str) -> Any:
    """The rosidl Python class of a ROS 2 type name such as ``sensor_msgs/msg/JointState``.

    Raises
    ------
    ParameterError
        The name is not ``package/msg/Type`` or the package is not installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ParameterError(f"message type {msgtype!r} is not of the form package/msg/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise ParameterError(f"message type {msgtype!r} is not installed (no Python module "
                             f"{parts[0]}.msg with {parts[2]})") from None


def offered_qos(node: Node, topic: str, msgtype: str | None = None) -> list[Qos]:
    """The offered QoS of the publishers of ``topic`` the graph knows, as bags store them.

    Parameters
    ----------
    node : Node
    topic : str
    msgtype : str, optional
        Only publishers of this type.
    """
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        if msgtype is not None and info.topic_type != msgtype:
            continue
        p = info.qos_profile
        out.append(qos_profile(
            history=int(p.history), depth=p.depth, reliability=int(p.reliability),
            durability=int(p.durability), deadline_ns=p.deadline.nanoseconds,
            lifespan_ns=p.lifespan.nanoseconds, liveliness=int(p.liveliness),
            liveliness_lease_duration_ns=p.liveliness_lease_duration.nanoseconds,
            avoid_ros_namespace_conventions=p.avoid_ros_namespace_conventions))
    return out


def matching_qos(node: Node, topic: str, *, depth: int) -> QoSProfile:
    """A subscription QoS that matches every publisher of ``topic`` the graph knows.

    Best effort if any publisher is best effort (a reliable subscription would not match
    it), else reliable; transient-local if every publisher is (late-joiner data), else
    volatile; keep_last ``depth``.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    infos = node.get_publishers_info_by_topic(topic)
    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def interface_qos(topic: str) -> QoSProfile:
    """The QoS of ``topic``'s publishers in the graph (:mod:`hydro_msgs_py.interface`)."""
    from hydro_msgs_py import interface as hi

    if topic == hi.CLOCK:
        return hi.CLOCK_QOS
    if topic == hi.DIAGNOSTICS:
        return hi.DIAGNOSTICS_QOS
    return hi.DATA_QOS
