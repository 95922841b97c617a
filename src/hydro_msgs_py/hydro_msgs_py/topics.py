"""The graph's names without ROS: topics, their message types, joints, the sample grid.

Everything here is plain Python, so records, analysis and bag tools use the graph's
names on a machine without rclpy; :mod:`hydro_msgs_py.interface` adds QoS and messages.
"""

from __future__ import annotations

from hydro_msgs_py.units import SAMPLE_PERIOD_NS

__all__ = [
    "CLOCK", "ROD_POSITION", "PRESSURE_A", "PRESSURE_B", "PRESSURE_SUPPLY", "PUMP_SPEED",
    "SPOOL_POSITION", "PUMP_COMMAND", "SPOOL_COMMAND", "REFERENCE", "ESTIMATE",
    "ESTIMATE_PRESSURE_A", "ESTIMATE_PRESSURE_B", "SIM_STATE", "DAQ_OUTPUTS", "DIAGNOSTICS",
    "IDENTIFIED", "ROD", "DRIVE", "PUMP_JOINTS", "VALVE_JOINT", "STATE_JOINTS_PUMP",
    "STATE_JOINTS_VALVE",
    "FRAME_ID", "SAMPLE_PERIOD_NS", "CLOCK_PERIOD_NS", "REFERENCE_LEAD_NS",
    "duplicates_allowed", "TOPIC_TYPES", "measurement_topics", "command_topic",
    "topics_for_mode",
]

CLOCK = "/clock"
ROD_POSITION = "/hydro/rod/position"
PRESSURE_A = "/hydro/chamber_a/pressure"
PRESSURE_B = "/hydro/chamber_b/pressure"
PRESSURE_SUPPLY = "/hydro/supply/pressure"
PUMP_SPEED = "/hydro/pump/speed"
SPOOL_POSITION = "/hydro/valve/spool"
PUMP_COMMAND = "/hydro/pump/speed_command"
SPOOL_COMMAND = "/hydro/valve/spool_command"
REFERENCE = "/hydro/reference"
ESTIMATE = "/hydro/estimate"
ESTIMATE_PRESSURE_A = "/hydro/estimate/chamber_a/pressure"
ESTIMATE_PRESSURE_B = "/hydro/estimate/chamber_b/pressure"
SIM_STATE = "/hydro/sim/state"
IDENTIFIED = "/hydro/identified"  # estimator_node with identify: true (hydro_estimator.identify)
DAQ_OUTPUTS = "/hydro/daq/outputs"
DIAGNOSTICS = "/diagnostics"

ROD = "rod"
DRIVE = "drive"
PUMP_JOINTS = ("pump_1", "pump_2")
VALVE_JOINT = "servo_valve"
STATE_JOINTS_PUMP = ("rod", "chamber_a", "chamber_b", "pump_1", "pump_2")
STATE_JOINTS_VALVE = ("rod", "chamber_a", "chamber_b", "supply", "servo_valve")
FRAME_ID = "cylinder"
CLOCK_PERIOD_NS = 10_000_000  # lockstep /clock every 10 ms of sim time
REFERENCE_LEAD_NS = 200_000_000  # lockstep: references published this far ahead


def duplicates_allowed(topic: str, resends: int) -> int:
    """Lockstep: how many repeated stamps a recording of ``topic`` may hold after the
    plant resent ``resends`` samples. A resent sample is passed on once more by every
    node; the reference node sends its whole lead window again on a resent /clock tick."""
    window = REFERENCE_LEAD_NS // SAMPLE_PERIOD_NS + 1 if topic == REFERENCE else 1
    return resends * window


TOPIC_TYPES = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    ROD_POSITION: "sensor_msgs/msg/JointState",
    PRESSURE_A: "sensor_msgs/msg/FluidPressure",
    PRESSURE_B: "sensor_msgs/msg/FluidPressure",
    PRESSURE_SUPPLY: "sensor_msgs/msg/FluidPressure",
    PUMP_SPEED: "sensor_msgs/msg/JointState",
    SPOOL_POSITION: "sensor_msgs/msg/JointState",
    PUMP_COMMAND: "sensor_msgs/msg/JointState",
    SPOOL_COMMAND: "sensor_msgs/msg/JointState",
    REFERENCE: "sensor_msgs/msg/JointState",
    ESTIMATE: "sensor_msgs/msg/JointState",
    ESTIMATE_PRESSURE_A: "sensor_msgs/msg/FluidPressure",
    ESTIMATE_PRESSURE_B: "sensor_msgs/msg/FluidPressure",
    SIM_STATE: "sensor_msgs/msg/JointState",
    IDENTIFIED: "sensor_msgs/msg/JointState",
    DAQ_OUTPUTS: "sensor_msgs/msg/JointState",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}


def measurement_topics(mode: str) -> tuple[str, ...]:
    """Topics the plant (or the DAQ bridge) publishes for one drive, except /clock."""
    if mode == "pump":
        return ROD_POSITION, PRESSURE_A, PRESSURE_B, PUMP_SPEED
    return ROD_POSITION, PRESSURE_A, PRESSURE_B, PRESSURE_SUPPLY, SPOOL_POSITION


def command_topic(mode: str) -> str:
    """The actuator command topic of a drive."""
    return PUMP_COMMAND if mode == "pump" else SPOOL_COMMAND


def topics_for_mode(mode: str, *, truth: bool = True) -> tuple[str, ...]:
    """Every /hydro topic a run of one drive has (what the recorder records)."""
    topics = [*measurement_topics(mode), command_topic(mode), REFERENCE, ESTIMATE,
              ESTIMATE_PRESSURE_A, ESTIMATE_PRESSURE_B, DIAGNOSTICS]
    if truth:
        topics.append(SIM_STATE)
    return tuple(topics)
