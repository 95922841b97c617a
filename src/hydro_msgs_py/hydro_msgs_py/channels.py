"""The record channels of a run without ROS: one table for simulations and bags alike.

A *record* is a 1 kHz SI array of one quantity of a run. :data:`CHANNELS` says, per
channel, its unit in records, the topic and message field that carries it in the graph
(and in a bag), the drives it exists for, and whether it is simulation truth. The
offline simulator (``hydro simulate``) fills exactly these channels, a bag is read back
into exactly these channels (:func:`hydro_analysis.records.records_from_bag`), and
:func:`hydro_bag.from_records.write_records_bag` writes records as the graph's
messages, so every consumer sees one layout.

Message fields are named as :func:`hydro_bag.read_arrays` names them: ``"<joint>/position"``,
``"<joint>/velocity"``, ``"<joint>/effort"`` of a ``sensor_msgs/JointState``, and
``fluid_pressure`` of a ``sensor_msgs/FluidPressure``, which is absolute by definition:
its channels carry ``offset = AMBIENT_PA`` (record = message value - offset, gauge Pa).

Truth channels exist only in simulated runs (the plant's ``/hydro/sim/state``); a rig's
records lack them. Every other channel of a drive is present in every run's records
(NaN where a sample was not recorded, e.g. ``x_ref`` of an open-loop run).

Plain Python: no rclpy, so analysis and bag tools use it on any machine.
"""

from __future__ import annotations

from dataclasses import dataclass

from hydro_msgs_py import topics as tp
from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.units import AMBIENT_PA, M_PER_MM, PA_PER_MPA, RAD_S_PER_REV_S

__all__ = ["Channel", "CHANNELS", "DRIVES", "channels_for", "channel_names", "model_scale"]

DRIVES = ("pump", "valve")
BOTH = DRIVES
PUMP = ("pump",)
VALVE = ("valve",)

# SI unit of a record -> factor from the models' thesis unit (mm, MPa, rev/s, V, N)
_SI_PER_MODEL_UNIT = {"m": M_PER_MM, "m/s": M_PER_MM, "Pa": PA_PER_MPA,
                      "rad/s": RAD_S_PER_REV_S, "V": 1.0, "N": 1.0}


@dataclass(frozen=True)
class Channel:
    """One record channel.

    Attributes
    ----------
    name : str
        Key in the records (``x_meas``, ``p_a_hat``, ...).
    unit : str
        Unit of the record (SI, REP 103): ``m``, ``m/s``, ``Pa`` (gauge), ``rad/s``,
        ``V``, ``N``.
    topic : str
        The topic that carries it (:data:`hydro_msgs_py.topics.TOPIC_TYPES`).
    field : str
        The message field (``"rod/position"``, ``"fluid_pressure"``, ...).
    drives : tuple of str
        The drives whose runs have it (``pump``, ``valve``).
    truth : bool
        Simulation truth (only simulated runs have it).
    offset : float
        Subtracted from the message value to get the record: ``AMBIENT_PA`` [Pa] for the
        absolute pressure of a FluidPressure, else 0.
    doc : str
        What it is.
    """

    name: str
    unit: str
    topic: str
    field: str
    drives: tuple[str, ...]
    truth: bool = False
    offset: float = 0.0
    doc: str = ""

    @property
    def joint(self) -> str | None:
        """The JointState joint of the field (None for a FluidPressure)."""
        return self.field.split("/")[0] if "/" in self.field else None


def _pressure(name: str, topic: str, drives: tuple[str, ...], doc: str) -> Channel:
    return Channel(name, "Pa", topic, "fluid_pressure", drives, offset=AMBIENT_PA, doc=doc)


def _truth(name: str, unit: str, field: str, drives: tuple[str, ...], doc: str) -> Channel:
    return Channel(name, unit, tp.SIM_STATE, field, drives, truth=True, doc=doc)


def _pumps(name: str, topic: str, doc: str, *, truth: bool = False) -> tuple[Channel, ...]:
    """The speed channels [rad/s] of pumps 1 and 2 (``{j}`` in ``name`` and ``doc``: the
    pump's number)."""
    return tuple(Channel(name.format(j=j), "rad/s", topic, f"pump_{j}/velocity", PUMP,
                         truth=truth, doc=doc.format(j=j)) for j in (1, 2))


CHANNELS: tuple[Channel, ...] = (
    # measurements (the plant node or the DAQ bridge)
    Channel("x_meas", "m", tp.ROD_POSITION, "rod/position", BOTH, doc="measured rod position"),
    _pressure("p_a_meas", tp.PRESSURE_A, BOTH, "measured chamber A pressure (gauge)"),
    _pressure("p_b_meas", tp.PRESSURE_B, BOTH, "measured chamber B pressure (gauge)"),
    _pressure("p_s_meas", tp.PRESSURE_SUPPLY, VALVE, "measured supply pressure (gauge)"),
    *_pumps("n{j}_meas", tp.PUMP_SPEED, "measured speed of pump {j}"),
    Channel("spool_meas", "V", tp.SPOOL_POSITION, "servo_valve/position", VALVE,
            doc="measured spool position (LVDT)"),
    # commands (the controller node)
    *_pumps("n{j}_cmd", tp.PUMP_COMMAND, "speed command of pump {j}"),
    Channel("u", "rad/s", tp.PUMP_COMMAND, "pump_2/velocity", PUMP,
            doc="the position loop's actuator command: pump 2's speed (= n2_cmd)"),
    Channel("u", "V", tp.SPOOL_COMMAND, "servo_valve/position", VALVE,
            doc="the position loop's actuator command: the spool command"),
    # reference (the reference node): a closed loop's position or an open loop's voltage
    Channel("x_ref", "m", tp.REFERENCE, "rod/position", BOTH,
            doc="position reference (NaN in an open-loop run)"),
    Channel("u_ref", "V", tp.REFERENCE, "drive/position", BOTH,
            doc="open-loop drive voltage (NaN in a closed-loop run)"),
    # estimate (the estimator node)
    Channel("x_hat", "m", tp.ESTIMATE, "rod/position", BOTH, doc="estimated rod position"),
    Channel("v_hat", "m/s", tp.ESTIMATE, "rod/velocity", BOTH, doc="estimated rod velocity"),
    Channel("f_load_hat", "N", tp.ESTIMATE, "rod/effort", BOTH,
            doc="estimated load force A_B p_L, Eq. (3.21)"),
    _pressure("p_a_hat", tp.ESTIMATE_PRESSURE_A, BOTH, "estimated chamber A pressure (gauge)"),
    _pressure("p_b_hat", tp.ESTIMATE_PRESSURE_B, BOTH, "estimated chamber B pressure (gauge)"),
    # simulation truth (the plant node's /hydro/sim/state)
    _truth("x", "m", "rod/position", BOTH, "true rod position"),
    _truth("v", "m/s", "rod/velocity", BOTH, "true rod velocity"),
    _truth("p_a", "Pa", "chamber_a/effort", BOTH, "true chamber A pressure (gauge)"),
    _truth("p_b", "Pa", "chamber_b/effort", BOTH, "true chamber B pressure (gauge)"),
    *_pumps("n{j}", tp.SIM_STATE, "true speed of pump {j}", truth=True),
    _truth("p_s", "Pa", "supply/effort", VALVE, "true supply pressure (gauge)"),
    _truth("spool", "V", "servo_valve/position", VALVE, "true spool position"),
)


def channels_for(mode: str, *, truth: bool = True) -> tuple[Channel, ...]:
    """The channels of one drive's records (``truth=False``: a rig's, without truth).

    Raises
    ------
    HydroError
        ``mode`` is not a drive.
    """
    if mode not in DRIVES:
        raise HydroError(f"mode {mode!r} is not allowed (allowed: one of {', '.join(DRIVES)})")
    return tuple(c for c in CHANNELS if mode in c.drives and (truth or not c.truth))


def channel_names(mode: str, *, truth: bool = True) -> tuple[str, ...]:
    """The record keys of one drive's records (without ``t`` and ``meta``)."""
    return tuple(c.name for c in channels_for(mode, truth=truth))


def model_scale(channel: Channel) -> float:
    """Factor from the models' thesis unit (mm, mm/s, MPa, rev/s, V, N) to the record's SI."""
    return _SI_PER_MODEL_UNIT[channel.unit]

