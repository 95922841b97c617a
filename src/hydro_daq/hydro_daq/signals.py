"""The logical signals of the bridge: one catalogue shared by calibration, channel maps and safety.

A *signal* is what the rest of hydro-servo talks about (rod position, pressure in
chamber A, the speed command of pump 2, the valve driver's enable line); a *channel*
is where it is wired on the card (``Dev1/ai15``). Each analog signal has one
engineering unit, the thesis' unit (mm, MPa, rev/s, V); values in engineering units
are keyed ``<signal>_<unit suffix>`` (``position_mm``, ``pressure_a_MPa``,
``pump2_speed_command_rev_per_s``, ``spool_command_V``), values in volts by the bare
signal name. Pump speeds are in rev/s, as inside the models and laws (the thesis'
RTWT model converted volts to "rps" too, section 5 intro).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Signal", "SIGNALS", "UNIT_SUFFIX", "AI", "AO", "DO", "engineering_key", "signal_of_key"]

AI = "ai"
AO = "ao"
DO = "do"

#: Allowed engineering units and the suffix that names them in keys.
UNIT_SUFFIX: dict[str, str] = {"mm": "mm", "MPa": "MPa", "rev/s": "rev_per_s", "V": "V"}


@dataclass(frozen=True)
class Signal:
    """One logical signal.

    Attributes
    ----------
    name : str
        Logical name (``"pressure_a"``).
    kind : str
        ``"ai"`` (analog input), ``"ao"`` (analog output) or ``"do"`` (digital output line).
    unit : str or None
        Engineering unit of an analog signal (a key of :data:`UNIT_SUFFIX`); ``None``
        for digital lines.
    description : str
        What the signal is, for documentation and diagnostics.
    """

    name: str
    kind: str
    unit: str | None
    description: str

    @property
    def key(self) -> str:
        """The engineering-unit key (``pressure_a_MPa``); the bare name for digital lines."""
        return self.name if self.unit is None else f"{self.name}_{UNIT_SUFFIX[self.unit]}"


_ALL = (
    Signal("position", AI, "mm", "rod position, Balluff BTL, 0 = fully retracted"),
    Signal("pressure_a", AI, "MPa", "cap-end chamber A pressure (gauge), Stauff SPT via WAS4"),
    Signal("pressure_b", AI, "MPa", "rod-end chamber B pressure (gauge), Stauff SPT via WAS4"),
    Signal("pressure_s", AI, "MPa", "supply (pump outlet) pressure (gauge), Stauff SPT via WAS4"),
    Signal("pump1_speed", AI, "rev/s", "servomotor 1 speed feedback (drive analog monitor)"),
    Signal("pump2_speed", AI, "rev/s", "servomotor 2 speed feedback (drive analog monitor)"),
    Signal("spool_position", AI, "V", "valve spool position, driver LVDT feedback output"),
    Signal("pump1_speed_command", AO, "rev/s", "servomotor 1 analog speed command"),
    Signal("pump2_speed_command", AO, "rev/s", "servomotor 2 analog speed command"),
    Signal("supply_speed_command", AO, "rev/s",
           "valve circuit: speed command of both servomotors (supply pumps)"),
    Signal("spool_command", AO, "V", "valve driver reference spool position command"),
    Signal("drive_enable", DO, None, "servo drives 1 and 2 enable (servo-on), via relay"),
    Signal("valve_enable", DO, None, "valve driver enable (z16), via relay"),
    Signal("heartbeat", DO, None, "toggled every cycle for an external watchdog relay"),
)

#: The catalogue, by name.
SIGNALS: dict[str, Signal] = {s.name: s for s in _ALL}


def engineering_key(name: str) -> str:
    """Engineering-unit key of a signal (``engineering_key("position") == "position_mm"``)."""
    return SIGNALS[name].key


_BY_KEY = {s.key: s.name for s in _ALL if s.unit is not None}


def signal_of_key(key: str) -> str | None:
    """The signal an engineering key belongs to, or ``None`` for an unknown key."""
    return _BY_KEY.get(key)
