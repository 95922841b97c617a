"""The graph's interface: topic names, QoS, joint names and message <-> value conversion.

Every topic carries a standard message (no custom .msg) in SI units (REP 103), and
every header stamp is the sample time (on the 1 kHz grid) of the sensor sample the
data derive from, so latency and alignment can be measured end to end and dropped
samples detected. The model side of each helper is in the thesis' units (mm, mm/s,
MPa gauge, rev/s, V); the conversion happens here and nowhere else.

=====================================  ===========================  ======================================
topic                                  type                         content (SI)
=====================================  ===========================  ======================================
``/clock``                             rosgraph_msgs/Clock          sim time (lockstep, every 10 ms)
``/hydro/rod/position``                sensor_msgs/JointState       ``rod``: position [m] (measured)
``/hydro/chamber_a/pressure``          sensor_msgs/FluidPressure    chamber A, absolute [Pa] (measured)
``/hydro/chamber_b/pressure``          sensor_msgs/FluidPressure    chamber B, absolute [Pa] (measured)
``/hydro/supply/pressure``             sensor_msgs/FluidPressure    valve supply, absolute [Pa] (measured)
``/hydro/pump/speed``                  sensor_msgs/JointState       ``pump_1``, ``pump_2``: velocity [rad/s]
``/hydro/valve/spool``                 sensor_msgs/JointState       ``servo_valve``: position [V] (LVDT)
``/hydro/pump/speed_command``          sensor_msgs/JointState       ``pump_1``, ``pump_2``: velocity [rad/s]
``/hydro/valve/spool_command``         sensor_msgs/JointState       ``servo_valve``: position [V]
``/hydro/reference``                   sensor_msgs/JointState       ``rod``: position [m], or ``drive``:
                                                                    position [V] (open loop)
``/hydro/estimate``                    sensor_msgs/JointState       ``rod``: position [m], velocity [m/s],
                                                                    effort = load force A_B p_L [N]
``/hydro/estimate/chamber_a/pressure`` sensor_msgs/FluidPressure    filtered chamber A, absolute [Pa]
``/hydro/estimate/chamber_b/pressure`` sensor_msgs/FluidPressure    filtered chamber B, absolute [Pa]
``/hydro/sim/state``                   sensor_msgs/JointState       simulation truth (see ``sim_state``)
``/hydro/daq/outputs``                 sensor_msgs/JointState       DAQ bridge: volts written per output,
                                                                    ``enable`` 1/0 (see ``daq_outputs``)
``/diagnostics``                       diagnostic_msgs/             node health, counters, loop timing
                                       DiagnosticArray
=====================================  ===========================  ======================================

A spool command or LVDT signal is a voltage; it travels in ``JointState.position``
with the unit V stated here, as the ±10 V signal the valve driver takes (Table 3-4).
The truth message uses the bond-graph reading of JointState for the hydraulic ports:
``effort`` is the pressure [Pa gauge] of joints ``chamber_a``, ``chamber_b``,
``supply``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import cdr, intra_process
from hydro_msgs_py.topics import (  # noqa: F401  (the interface re-exports the names)
    CLOCK,
    CLOCK_PERIOD_NS,
    DAQ_OUTPUTS,
    DIAGNOSTICS,
    DRIVE,
    ESTIMATE,
    ESTIMATE_PRESSURE_A,
    ESTIMATE_PRESSURE_B,
    FRAME_ID,
    PRESSURE_A,
    PRESSURE_B,
    PRESSURE_SUPPLY,
    PUMP_COMMAND,
    PUMP_JOINTS,
    PUMP_SPEED,
    REFERENCE,
    REFERENCE_LEAD_NS,
    ROD,
    ROD_POSITION,
    SAMPLE_PERIOD_NS,
    SIM_STATE,
    SPOOL_COMMAND,
    SPOOL_POSITION,
    STATE_JOINTS_PUMP,
    STATE_JOINTS_VALVE,
    TOPIC_TYPES,
    VALVE_JOINT,
    command_topic,
    duplicates_allowed,
    measurement_topics,
    topics_for_mode,
)
from hydro_msgs_py.units import (
    M_PER_MM,
    NS_PER_S,
    PA_PER_MPA,
    RAD_S_PER_REV_S,
    absolute_pa_to_gauge_mpa,
    gauge_mpa_to_absolute_pa,
    m_to_mm,
    mm_to_m,
    rad_s_to_rev_s,
    rev_s_to_rad_s,
)

__all__ = [
    "CLOCK", "ROD_POSITION", "PRESSURE_A", "PRESSURE_B", "PRESSURE_SUPPLY", "PUMP_SPEED",
    "SPOOL_POSITION", "PUMP_COMMAND", "SPOOL_COMMAND", "REFERENCE", "ESTIMATE",
    "ESTIMATE_PRESSURE_A", "ESTIMATE_PRESSURE_B", "SIM_STATE", "DAQ_OUTPUTS", "DIAGNOSTICS",
    "CLOCK_PERIOD_NS", "REFERENCE_LEAD_NS", "duplicates_allowed", "HISTORY_DEPTH", "DATA_QOS", "INPUT_QOS", "SUBSCRIBE_QOS", "LATEST_QOS", "CLOCK_QOS", "DIAGNOSTICS_QOS", "input_qos", "FRAME_ID", "SAMPLE_PERIOD_NS",
    "TOPIC_TYPES", "topics_for_mode", "measurement_topics", "command_topic",
    "stamp_ns", "message_stamp_ns", "joint_arrays", "stamped_joint_arrays", "dropping_malformed",
    "subscribe_serialized", "subscribe", "publisher", "to_stamp",
    "Messages", "diagnostics", "OK", "WARN", "ERROR",
]


def _keep_last(depth: int, *, reliable: bool = True,
               transient_local: bool = False) -> QoSProfile:
    """A keep-last QoS profile of ``depth`` samples, reliable or best effort, transient
    local or volatile."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                    else DurabilityPolicy.VOLATILE))


# Control data: reliable (lockstep must not lose a sample), a history deep enough for a
# recorder to fall behind by 5 s without losing data, and kept for late joiners
# (transient local): a recorder whose subscription with a publisher is matched seconds
# after the run started (discovery on a busy 2-core machine took 1.4 s; 1000 samples
# were not enough) still receives the first samples.
HISTORY_DEPTH = 5000  # samples: 5 s at 1 kHz
DATA_QOS = _keep_last(HISTORY_DEPTH, transient_local=True)
# A control node's lockstep inputs: every sample, including those published before its
# subscription was matched (discovery takes up to seconds on a busy machine).
INPUT_QOS = _keep_last(1000, transient_local=True)
# A listener of any /hydro topic (tools, probes, tests): every sample from now on; matches
# every publisher, transient-local or volatile.
SUBSCRIBE_QOS = _keep_last(1000)
# Realtime control inputs: the newest sample wins; a node that falls behind skips
# samples instead of working through a growing queue (latency must stay bounded), and a
# lost sample is skipped, not repaired: a reliable reader delivers in order, so one lost
# message held every later one back until its repair (heartbeats, 50 ms and more on a
# busy machine; the bridge saw 300 ms without a command under a 10 kHz flood).
LATEST_QOS = _keep_last(1, reliable=False)
CLOCK_QOS = _keep_last(100)
DIAGNOSTICS_QOS = _keep_last(100)


def input_qos(clock: str) -> QoSProfile:
    """QoS of a control node's input subscriptions: every sample in lockstep, the
    newest one in realtime."""
    return INPUT_QOS if clock == "lockstep" else LATEST_QOS


def stamp_ns(stamp: Time) -> int:
    """A header stamp as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a header stamp."""
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def message_stamp_ns(msg: Any) -> int:
    """The header stamp [ns] of a data message, typed or serialized (``bytes``)."""
    if type(msg) is bytes:
        return cdr.stamp_ns(msg)
    return stamp_ns(msg.header.stamp)


def joint_arrays(msg: Any) -> tuple[Sequence[str], Sequence[float], Sequence[float],
                                     Sequence[float]]:
    """(names, position, velocity, effort) of a JointState, typed or serialized."""
    return stamped_joint_arrays(msg)[1:]


def stamped_joint_arrays(msg: Any) -> tuple[int, Sequence[str], Sequence[float],
                                            Sequence[float], Sequence[float]]:
    """(stamp [ns], names, position, velocity, effort) of a JointState, typed or
    serialized."""
    if type(msg) is bytes:
        return cdr.decode_joint_state(msg)
    return stamp_ns(msg.header.stamp), msg.name, msg.position, msg.velocity, msg.effort


def publisher(node: Any, msg_type: Any, topic: str, qos: QoSProfile) -> Any:
    """A control-path publisher of ``node``: an rclpy publisher, or, while a composed
    graph builds its nodes for the fast path, a
    :class:`~hydro_msgs_py.intra_process.LocalPublisher` over one (direct calls to the
    process' subscribers, DDS off the critical path)."""
    dds = node.create_publisher(msg_type, topic, qos)
    bus = intra_process.current()
    return dds if bus is None else bus.publisher(topic, dds)


def subscribe(node: Any, msg_type: Any, topic: str, callback: Callable[[Any], None],
              qos: QoSProfile, *, raw: bool = False) -> Any:
    """A control-path input of ``node``: an rclpy subscription, or (fast path) an input
    fed by direct calls when the topic is published in the process
    (:class:`~hydro_msgs_py.intra_process.LocalSubscription`)."""
    def create() -> Any:
        return node.create_subscription(msg_type, topic, callback, qos, raw=raw)

    bus = intra_process.current()
    return create() if bus is None else bus.subscribe(topic, callback, create)


def subscribe_serialized(node: Any, msg_type: Any, topic: str, callback: Callable[[bytes], None],
                         qos: QoSProfile, counts: dict[str, int]) -> Any:
    """A control-path subscription (:func:`subscribe`) that takes the serialized message
    (``raw=True``: no message object is built) and drops bytes that are not a message of
    the type (:func:`dropping_malformed`)."""
    return subscribe(node, msg_type, topic, dropping_malformed(callback, counts), qos, raw=True)


def dropping_malformed(callback: Callable[[bytes], None], counts: dict[str, int]
                       ) -> Callable[[bytes], None]:
    """A raw subscription's callback that drops bytes which are not a message of the
    topic's type (a raw publisher can send anything), counting them in
    ``counts["malformed_messages"]``, instead of raising in the executor."""
    counts.setdefault("malformed_messages", 0)

    def call(msg: bytes) -> None:
        try:
            callback(msg)
        except cdr.CdrError:
            counts["malformed_messages"] += 1

    return call


class Messages:
    """Builds and reads the graph's messages; one instance per node (it keeps encoders).

    Builders take the model's units and return the serialized message (``bytes``, CDR:
    :mod:`hydro_msgs_py.cdr`), which every publisher of the type takes and every
    subscriber receives as the typed message; ``clock`` returns a typed ``Clock``.
    Readers take a typed or a serialized message (``raw=True`` subscriptions) and
    return the model's units. ``area_b_mm2`` converts between load pressure and load
    force.
    """

    def __init__(self, *, area_a_mm2: float = 1.0, area_b_mm2: float = 1.0,
                 pressure_variance_mpa2: float = 0.0) -> None:
        self.area_a = float(area_a_mm2)
        self.area_b = float(area_b_mm2)
        self._pressure_variance = pressure_variance_mpa2 * PA_PER_MPA ** 2
        self._clock = Clock()
        self._pressures: dict[str, cdr.FluidPressureEncoder] = {}
        self._joints: dict[Any, cdr.JointStateEncoder] = {}

    # ---------------------------------------------------------------- builders
    def clock(self, ns: int) -> Clock:
        c = self._clock.clock
        c.sec, c.nanosec = divmod(ns, NS_PER_S)
        return self._clock

    def _encoder(self, key: Any, names: Sequence[str], n_position: int = 0,
                 n_velocity: int = 0, n_effort: int = 0) -> cdr.JointStateEncoder:
        """The JointState encoder of ``key``: a builder's name when its names and array
        lengths are fixed (looked up once a message), else the whole layout."""
        enc = self._joints.get(key)
        if enc is None:
            enc = self._joints[key] = cdr.JointStateEncoder(
                names, FRAME_ID, n_position=n_position, n_velocity=n_velocity,
                n_effort=n_effort)
        return enc

    def rod_position(self, ns: int, x_mm: float) -> bytes:
        """Measured rod position [mm] -> JointState ``rod`` position [m]."""
        return self._encoder("rod", (ROD,), 1).encode(ns, (mm_to_m(float(x_mm)),))

    def pressure(self, ns: int, p_mpa: float, *, key: str = "") -> bytes:
        """Gauge pressure [MPa] -> FluidPressure, absolute [Pa] (variance in Pa^2).

        ``key`` names the chamber (``header.frame_id``); one encoder per key.
        """
        enc = self._pressures.get(key)
        if enc is None:
            enc = self._pressures[key] = cdr.FluidPressureEncoder(
                key or FRAME_ID, float(self._pressure_variance))
        return enc.encode(ns, gauge_mpa_to_absolute_pa(float(p_mpa)))

    def pump_speeds(self, ns: int, n1: float, n2: float) -> bytes:
        """Pump speeds [rev/s] -> JointState ``pump_1``, ``pump_2`` velocity [rad/s]."""
        return self._encoder("pumps", PUMP_JOINTS, 0, 2).encode(
            ns, (), (rev_s_to_rad_s(float(n1)), rev_s_to_rad_s(float(n2))))

    def spool(self, ns: int, volts: float) -> bytes:
        """Spool command or position [V] -> JointState ``servo_valve`` position [V]."""
        return self._encoder("spool", (VALVE_JOINT,), 1).encode(ns, (float(volts),))

    def reference(self, ns: int, value: float, unit: str) -> bytes:
        """Reference: x_ref [mm] -> ``rod`` position [m]; open loop [V] -> ``drive`` [V]."""
        if unit == "V":
            return self._encoder("drive", (DRIVE,), 1).encode(ns, (float(value),))
        return self._encoder("reference", (ROD,), 1).encode(ns, (mm_to_m(float(value)),))

    def estimate(self, ns: int, x_mm: float, v_mm_s: float, p_load_mpa: float) -> bytes:
        """Estimate -> ``rod`` position [m], velocity [m/s], load force A_B p_L [N]."""
        return self._encoder("estimate", (ROD,), 1, 1, 1).encode(
            ns, (mm_to_m(float(x_mm)),), (mm_to_m(float(v_mm_s)),),
            (float(p_load_mpa) * self.area_b,))

    def sim_state(self, ns: int, mode: str, state: Sequence[float]) -> bytes:
        """Simulation truth from a model state row (``hydro_plant.model`` layout).

        Joints: ``rod`` (position [m], velocity [m/s], effort = hydraulic force
        A_A p_A - A_B p_B [N], (3.20)), ``chamber_a``, ``chamber_b`` (effort = pressure
        [Pa gauge]); pump drive ``pump_1``, ``pump_2`` (velocity [rad/s]); valve drive
        ``supply`` (effort [Pa gauge]) and ``servo_valve`` (position [V], velocity [V/s]).
        """
        nan = math.nan
        x, v, pa, pb, ps, a0, a1 = np.asarray(state[:7], dtype=float).tolist()
        force = self.area_a * pa - self.area_b * pb
        if mode == "pump":
            return self._encoder("truth_pump", STATE_JOINTS_PUMP, 5, 5, 5).encode(
                ns, (x * M_PER_MM, nan, nan, nan, nan),
                (v * M_PER_MM, nan, nan, a0 * RAD_S_PER_REV_S, a1 * RAD_S_PER_REV_S),
                (force, pa * PA_PER_MPA, pb * PA_PER_MPA, nan, nan))
        return self._encoder("truth_valve", STATE_JOINTS_VALVE, 5, 5, 5).encode(
            ns, (x * M_PER_MM, nan, nan, nan, a0), (v * M_PER_MM, nan, nan, nan, a1),
            (force, pa * PA_PER_MPA, pb * PA_PER_MPA, ps * PA_PER_MPA, nan))

    def daq_outputs(self, ns: int, names: Sequence[str], volts: Sequence[float]) -> bytes:
        """What the DAQ bridge wrote to the card: one joint per output signal, position =
        the volts [V] (the enable lines as a joint ``enable``, 1.0 = enabled)."""
        enc = self._encoder(("daq_outputs", tuple(names), len(volts)), names, len(volts))
        return enc.encode(ns, [float(v) for v in volts])

    # ---------------------------------------------------------------- readers
    # (each takes a typed message or its serialized bytes and returns the header stamp
    # [ns] first, then the values: the message decoded once)
    @staticmethod
    def stamped_rod_position(msg: JointState | bytes) -> tuple[int, float]:
        """(stamp, [mm]); NaN if the message does not carry the rod's position."""
        ns, _names, position, _v, _e = stamped_joint_arrays(msg)
        return ns, (m_to_mm(position[0]) if len(position) >= 1 else math.nan)

    @staticmethod
    def stamped_pressure(msg: FluidPressure | bytes) -> tuple[int, float]:
        """(stamp, gauge [MPa]) from an absolute FluidPressure."""
        if type(msg) is bytes:
            ns, pa, _variance = cdr.decode_fluid_pressure(msg)
            return ns, absolute_pa_to_gauge_mpa(pa)
        return stamp_ns(msg.header.stamp), absolute_pa_to_gauge_mpa(msg.fluid_pressure)

    @staticmethod
    def stamped_pump_speeds(msg: JointState | bytes) -> tuple[int, float, float]:
        """(stamp, [rev/s] of pump_1, pump_2); NaN where missing."""
        ns, _names, _p, v, _e = stamped_joint_arrays(msg)
        if len(v) < 2:
            return ns, math.nan, math.nan
        return ns, rad_s_to_rev_s(v[0]), rad_s_to_rev_s(v[1])

    @staticmethod
    def stamped_spool(msg: JointState | bytes) -> tuple[int, float]:
        """(stamp, [V]); NaN if missing."""
        ns, _names, position, _v, _e = stamped_joint_arrays(msg)
        return ns, (position[0] if len(position) >= 1 else math.nan)

    @staticmethod
    def stamped_reference(msg: JointState | bytes) -> tuple[int, float, str]:
        """(stamp, value, unit): x_ref [mm] for ``rod``, drive voltage [V] for ``drive``."""
        ns, names, position, _v, _e = stamped_joint_arrays(msg)
        if len(position) < 1 or len(names) < 1:
            return ns, math.nan, "mm"
        if names[0] == DRIVE:
            return ns, position[0], "V"
        return ns, m_to_mm(position[0]), "mm"

    def stamped_estimate(self, msg: JointState | bytes) -> tuple[int, float, float, float]:
        """(stamp, x [mm], v [mm/s], p_load [MPa]); NaN where missing."""
        ns, _names, position, velocity, effort = stamped_joint_arrays(msg)
        if len(position) < 1 or len(velocity) < 1 or len(effort) < 1:
            return ns, math.nan, math.nan, math.nan
        return ns, m_to_mm(position[0]), m_to_mm(velocity[0]), effort[0] / self.area_b


def diagnostics(ns: int, name: str, level: bytes, message: str,
                values: dict[str, object], *, hardware_id: str = "") -> DiagnosticArray:
    """One node's status as a DiagnosticArray (``diagnostic_updater`` is not on PyPI).

    ``level``: ``OK``, ``WARN``, ``ERROR`` (DiagnosticStatus constants, bytes).
    """
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=hardware_id,
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
    array = DiagnosticArray()
    array.header.stamp = to_stamp(ns)
    array.status = [status]
    return array


OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
