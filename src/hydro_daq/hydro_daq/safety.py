"""The safety supervisor: a pure state machine between the commands and the card.

No threads, no clock of its own: every call gets the time ``now`` (integer
nanoseconds, the sample clock's ``Sample.time_ns``), so every decision is reproducible
and testable without ROS or hardware.

States::

    UNCONFIGURED --configure()--> DISARMED --arm()--> ARMED --disarm()--> DISARMED
                                     ^                  |
                                     +----reset()---- TRIPPED <--any trip--+

Only ``ARMED`` lets commands through; in every other state the outputs are the safe
values (pumps 0 rev/s, spool centred at 0 V) and the enable is off. ``arm()`` is
allowed only from ``DISARMED`` and only when the last measurements passed the checks;
from ``TRIPPED`` only ``reset()`` leads back (to ``DISARMED``), so a trip always needs
an explicit acknowledgement and a new ``arm()``.

Checks of every :meth:`Supervisor.step` while armed, each a trip with a
:class:`Reason` and a message:

* sensor wire break: an input voltage below its ``wire_break_V`` threshold (a 4-20 mA
  loop below 4 mA reads below 0 V after the WAS4), or a missing / non-finite reading;
  and the position signal lost: the position jumping by more than
  ``max_position_step_mm`` between two steps, which no rod does (a broken wire of the
  0-10 V position transducer reads the open input's voltage, 0 V = 0 mm in the
  simulation, which the threshold cannot see). The signal stays lost — a failed check,
  so arming is refused — until the reading jumps back;
* a sensor stuck: an input repeating exactly the same voltage for ``stuck_repeats``
  samples in a row, more than its noise allows (:mod:`hydro_daq.stuck`; trip
  ``sensor_stuck``, arming refused until it reads a new value);
* over-pressure: a chamber pressure above ``max_pressure_MPa`` (the relief setting);
* stroke soft limits: position outside ``stroke_limits_mm`` while the output drives
  further out (the direction is ``sum(extension_weight * output)``);
* the command: a new command with a non-finite value, a stamp older than
  ``max_command_age_ns``, ahead of ``now`` by more than ``max_command_lead_ns``, or
  earlier than the previous one, a value outside its ``valid`` range, or missing /
  unknown keys never reaches an output: that cycle writes the safe values, and more
  than ``bad_command_limit`` bad commands in a row trip;
* the command watchdog: no accepted command for ``command_timeout_ns`` (the output is
  safe exactly at ``t_last + command_timeout_ns``).

Accepted commands are held (zero-order) until the next one, clipped to their
``limit`` and rate limited to ``max_rate_per_s`` from the previous output. Values are
in engineering units keyed ``<signal>_<unit>`` (``pump2_speed_command_rev_per_s``),
as :meth:`hydro_daq.calibration.RigCalibration.to_volts` takes them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from hydro_daq.calibration import RigCalibration, lsb_volts
from hydro_daq.channels import ChannelMap
from hydro_daq.errors import SafetyError
from hydro_daq.signals import engineering_key
from hydro_daq.stuck import STUCK_FALSE_ALARM, StuckDetector, repeat_limit
from hydro_plant.params import RigParams

__all__ = [
    "State",
    "Reason",
    "Event",
    "Command",
    "OutputLimit",
    "SafetyConfig",
    "Decision",
    "Supervisor",
    "default_safety_config",
]


class State(str, Enum):
    """States of the supervisor."""

    UNCONFIGURED = "unconfigured"
    DISARMED = "disarmed"
    ARMED = "armed"
    TRIPPED = "tripped"


class Reason(str, Enum):
    """Why a trip (or a refused command) happened; the value is the diagnostic code."""

    COMMAND_TIMEOUT = "command_timeout"
    COMMAND_NOT_FINITE = "command_not_finite"
    COMMAND_STALE = "command_stale"
    COMMAND_OUT_OF_RANGE = "command_out_of_range"
    COMMAND_MALFORMED = "command_malformed"
    OVER_PRESSURE = "over_pressure"
    STROKE_LIMIT = "stroke_limit"
    WIRE_BREAK = "wire_break"
    SENSOR_STUCK = "sensor_stuck"
    SENSOR_INVALID = "sensor_invalid"
    CLOCK = "clock"
    DAQ_FAULT = "daq_fault"
    MULTIPLE_COMMAND_SOURCES = "multiple_command_sources"  # hydro_daq.sources
    EXTERNAL = "external"


@dataclass(frozen=True)
class Event:
    """Something the supervisor did or saw (for diagnostics and the bag).

    Attributes
    ----------
    time_ns : int
        ``now`` of the call [ns].
    kind : str
        ``configured``, ``armed``, ``disarmed``, ``reset``, ``trip``, ``bad_command``,
        ``fault`` (a check failed while not armed) or ``fault_cleared``.
    reason : Reason or None
    message : str
    """

    time_ns: int
    kind: str
    reason: Reason | None = None
    message: str = ""


@dataclass(frozen=True)
class Command:
    """A drive command as received (not validated: the supervisor judges it).

    Attributes
    ----------
    stamp_ns : int
        Time the command is for (the stamp of the sample it was computed from) [ns].
    values : Mapping[str, float]
        One value per output, keyed ``<signal>_<unit>`` [unit].
    """

    stamp_ns: Any
    values: Mapping[str, Any]


@dataclass(frozen=True)
class OutputLimit:
    """Limits of one output, in its engineering unit.

    Attributes
    ----------
    key : str
        Engineering key (``pump2_speed_command_rev_per_s``).
    valid : (float, float)
        A command outside is bad (never reaches the output).
    limit : (float, float)
        Magnitude limit: accepted commands are clipped to it (inside ``valid``).
    max_rate_per_s : float
        Largest change of the output per second [unit/s] (``inf``: none).
    safe : float
        The safe value (inside ``limit``).
    extension_weight : float
        Weight of this output in the commanded direction of motion (+ = extension),
        for the stroke soft limits.
    """

    key: str
    valid: tuple[float, float]
    limit: tuple[float, float]
    max_rate_per_s: float = math.inf
    safe: float = 0.0
    extension_weight: float = 0.0

    def __post_init__(self) -> None:
        k = self.key
        for name in ("valid", "limit"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise SafetyError(f"outputs.{k}.{name} = [{lo!r}, {hi!r}] is not allowed "
                                  f"(allowed: finite lo < hi)")
            object.__setattr__(self, name, (lo, hi))
        if not (self.valid[0] <= self.limit[0] and self.limit[1] <= self.valid[1]):
            raise SafetyError(f"outputs.{k}.limit = {list(self.limit)!r} is out of range "
                              f"(allowed: inside valid = {list(self.valid)!r})")
        if not (self.max_rate_per_s > 0):
            raise SafetyError(f"outputs.{k}.max_rate_per_s = {self.max_rate_per_s!r} is out of "
                              f"range (allowed: > 0, inf for none)")
        if not (math.isfinite(self.safe) and self.limit[0] <= self.safe <= self.limit[1]):
            raise SafetyError(f"outputs.{k}.safe = {self.safe!r} is out of range "
                              f"(allowed: inside limit = {list(self.limit)!r})")
        if not math.isfinite(self.extension_weight):
            raise SafetyError(f"outputs.{k}.extension_weight = {self.extension_weight!r} is "
                              f"not finite")


_MIN_NOW_NS = -(2 ** 63)


def _ns(value: Any, where: str, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise SafetyError(f"{where} = {value!r} is not an integer number of nanoseconds")
    number = int(value)
    if number < minimum:
        raise SafetyError(f"{where} = {number!r} ns is out of range (allowed: >= {minimum})")
    return number


@dataclass(frozen=True)
class SafetyConfig:
    """Configuration of the supervisor (validated when built).

    Attributes
    ----------
    outputs : tuple of OutputLimit
        Every output the supervisor writes, in the node's write order.
    max_pressure_MPa : float
        Trip above this chamber pressure [MPa] (the relief setting).
    stroke_limits_mm : (float, float)
        Soft limits of the position [mm].
    wire_break_V : Mapping[str, float]
        Input signal name -> trip when its voltage is below this [V].
    command_timeout_ns : int
        Trip when no command was accepted for this long [ns] (default 20 ms).
    max_command_age_ns : int
        A command whose stamp is older than ``now`` by more is stale [ns].
    max_command_lead_ns : int
        A command stamped later than ``now`` by more is refused [ns].
    bad_command_limit : int
        Bad commands in a row tolerated (each gives safe outputs) before a trip; 0 =
        trip at the first.
    max_position_step_mm : float
        A larger change of the position between two steps is a lost signal
        (``wire_break``) [mm]; ``inf``: no such check.
    pressure_keys : tuple of str
        Engineering keys of the pressures checked against ``max_pressure_MPa``.
    position_key : str
        Engineering key of the position.
    stuck_repeats : Mapping[str, int]
        Input signal name -> equal readings in a row that mean the sensor is stuck
        (``sensor_stuck``); inputs not named are not checked.
    stuck_span_V : Mapping[str, (float, float)]
        Input signal name -> readings at or outside ``(lo, hi)`` [V] are not judged
        stuck (a transducer at the end of its span); default: every reading judged.
    """

    outputs: tuple[OutputLimit, ...]
    max_pressure_MPa: float
    stroke_limits_mm: tuple[float, float]
    wire_break_V: Mapping[str, float] = field(default_factory=dict)
    command_timeout_ns: int = 20_000_000
    max_command_age_ns: int = 20_000_000
    max_command_lead_ns: int = 1_000_000
    bad_command_limit: int = 0
    pressure_keys: tuple[str, ...] = ("pressure_a_MPa", "pressure_b_MPa")
    position_key: str = "position_mm"
    max_position_step_mm: float = math.inf
    stuck_repeats: Mapping[str, int] = field(default_factory=dict)
    stuck_span_V: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.outputs:
            raise SafetyError("outputs is empty (allowed: at least one output)")
        keys = [o.key for o in self.outputs]
        if len(set(keys)) != len(keys):
            raise SafetyError(f"outputs {keys!r} name a key twice")
        p = float(self.max_pressure_MPa)
        if not (math.isfinite(p) and p > 0):
            raise SafetyError(f"max_pressure_MPa = {p!r} is out of range (allowed: > 0)")
        object.__setattr__(self, "max_pressure_MPa", p)
        lo, hi = (float(v) for v in self.stroke_limits_mm)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise SafetyError(f"stroke_limits_mm = [{lo!r}, {hi!r}] is not allowed "
                              f"(allowed: finite lo < hi)")
        object.__setattr__(self, "stroke_limits_mm", (lo, hi))
        for name, v in self.wire_break_V.items():
            if not math.isfinite(float(v)):
                raise SafetyError(f"wire_break_V.{name} = {v!r} is not finite")
        object.__setattr__(self, "wire_break_V", dict(self.wire_break_V))
        object.__setattr__(self, "command_timeout_ns",
                           _ns(self.command_timeout_ns, "command_timeout_ns", minimum=1))
        object.__setattr__(self, "max_command_age_ns",
                           _ns(self.max_command_age_ns, "max_command_age_ns"))
        object.__setattr__(self, "max_command_lead_ns",
                           _ns(self.max_command_lead_ns, "max_command_lead_ns"))
        object.__setattr__(self, "bad_command_limit",
                           _ns(self.bad_command_limit, "bad_command_limit"))
        step = float(self.max_position_step_mm)
        if not step > 0:
            raise SafetyError(f"max_position_step_mm = {step!r} is out of range (allowed: > 0, "
                              f"inf for no check)")
        object.__setattr__(self, "max_position_step_mm", step)
        for name, n in self.stuck_repeats.items():
            if isinstance(n, bool) or not isinstance(n, int) or n < 2:
                raise SafetyError(f"stuck_repeats.{name} = {n!r} is out of range (allowed: an "
                                  f"integer >= 2)")
        object.__setattr__(self, "stuck_repeats", dict(self.stuck_repeats))
        object.__setattr__(self, "stuck_span_V", {k: (float(lo), float(hi))
                                                  for k, (lo, hi) in self.stuck_span_V.items()})

    @property
    def safe_outputs(self) -> dict[str, float]:
        """The safe value of every output, by key."""
        return {o.key: o.safe for o in self.outputs}


@dataclass(frozen=True)
class Decision:
    """What one :meth:`Supervisor.step` decided.

    Attributes
    ----------
    outputs : dict[str, float]
        Value of every output to write now, by engineering key [unit].
    enable : bool
        Drive / valve-driver enable lines on or off.
    state : State
        State after the step.
    events : tuple of Event
        What happened in this step.
    commanded : bool
        ``True`` when the outputs follow an accepted command; ``False`` = safe values.
    """

    outputs: dict[str, float]
    enable: bool
    state: State
    events: tuple[Event, ...]
    commanded: bool


class _Limits:
    """What every step looks up in a :class:`SafetyConfig`, worked out once."""

    __slots__ = ("config", "safe", "keys", "key_set", "measured", "valid", "rates", "weights")

    def __init__(self, cfg: SafetyConfig) -> None:
        self.config = cfg
        self.safe = cfg.safe_outputs  # never changed: copied where it goes out
        self.keys = tuple(o.key for o in cfg.outputs)
        self.key_set = frozenset(self.keys)
        #: the measurements checked: (key, whether it is a pressure)
        self.measured = tuple((k, k in cfg.pressure_keys)
                              for k in (*cfg.pressure_keys, cfg.position_key))
        self.valid = tuple((o.key, o.valid[0], o.valid[1]) for o in cfg.outputs)
        #: (key, limit lo, limit hi, rate limit or None, safe value)
        self.rates = tuple((o.key, o.limit[0], o.limit[1],
                            o.max_rate_per_s if math.isfinite(o.max_rate_per_s) else None, o.safe)
                           for o in cfg.outputs)
        self.weights = tuple((o.key, o.extension_weight) for o in cfg.outputs)


class Supervisor:
    """The safety state machine (see the module docstring).

    Parameters
    ----------
    config
        ``None`` starts ``UNCONFIGURED`` (call :meth:`configure`), otherwise ``DISARMED``.

    Attributes
    ----------
    state : State
    trip_reason : Reason or None
        Reason of the trip while ``TRIPPED``.
    trip_message : str
    counters : dict[str, int]
        ``bad_commands``, ``trips``, ``steps``.
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.state = State.UNCONFIGURED
        self.config: SafetyConfig | None = None
        self.trip_reason: Reason | None = None
        self.trip_message = ""
        self.counters = {"bad_commands": 0, "trips": 0, "steps": 0}
        self._clear_runtime()
        if config is not None:
            self.configure(config)

    @property
    def measurement_faults(self) -> tuple[Reason, ...]:
        """Reasons of the checks the measurements of the last step failed (empty: healthy;
        :meth:`arm` is refused unless empty and at least one step was seen)."""
        return self._active_faults

    def _clear_runtime(self) -> None:
        self._held: dict[str, float] | None = None
        self._prev: dict[str, float] = {}
        self._prev_now: int | None = None
        self._last_now: int | None = None
        self._last_accept_ns: int | None = None
        self._last_stamp: int | None = None
        self._bad_in_row = 0
        self._faults_ok = False
        self._active_faults: tuple[Reason, ...] = ()
        self._last_position: float | None = None
        self._position_lost = ""  # why the position signal is lost ("" = it is not)
        cfg = self.config
        self._stuck = StuckDetector(cfg.stuck_repeats if cfg else {},
                                    cfg.stuck_span_V if cfg else {})
        self._limits = _Limits(cfg) if cfg else None

    # ------------------------------------------------------------------ transitions
    def configure(self, config: SafetyConfig, now_ns: int = 0) -> Event:
        """Load ``config``: ``UNCONFIGURED``/``DISARMED`` -> ``DISARMED``."""
        if self.state not in (State.UNCONFIGURED, State.DISARMED):
            raise SafetyError(f"configure() is not allowed in state {self.state.value} "
                              f"(allowed: unconfigured, disarmed)")
        if not isinstance(config, SafetyConfig):
            raise SafetyError(f"config = {config!r} is not a SafetyConfig")
        self.config = config
        self.state = State.DISARMED
        self._clear_runtime()
        return Event(now_ns, "configured")

    def unconfigure(self, now_ns: int = 0) -> Event:
        """Back to ``UNCONFIGURED`` (not while ``ARMED``: disarm first)."""
        if self.state == State.ARMED:
            raise SafetyError("unconfigure() is not allowed in state armed (disarm first)")
        self.state = State.UNCONFIGURED
        self.config = None
        self.trip_reason, self.trip_message = None, ""
        self._clear_runtime()
        return Event(now_ns, "unconfigured")

    def arm(self, now_ns: int) -> Event:
        """``DISARMED`` -> ``ARMED``; the command watchdog starts now.

        Raises
        ------
        SafetyError
            In any other state (from ``TRIPPED`` call :meth:`reset` first), or when the
            measurements of the last step failed a check (or no step was seen yet).
        """
        now_ns = _ns(now_ns, "now_ns")
        if self.state == State.TRIPPED:
            reason = self.trip_reason.value if self.trip_reason else ""
            raise SafetyError(f"arm() refused: tripped ({reason}: {self.trip_message}); "
                              f"call reset() first")
        if self.state != State.DISARMED:
            raise SafetyError(f"arm() is not allowed in state {self.state.value} "
                              f"(allowed: disarmed)")
        if not self._faults_ok:
            what = ", ".join(r.value for r in self._active_faults) or "no measurement checked yet"
            raise SafetyError(f"arm() refused: the last measurements failed a check ({what})")
        self.state = State.ARMED
        self._held = None
        self._prev = dict(self.config.safe_outputs) if self.config else {}
        self._prev_now = now_ns
        self._last_accept_ns = now_ns
        self._bad_in_row = 0
        return Event(now_ns, "armed")

    def disarm(self, now_ns: int) -> Event | None:
        """``ARMED`` -> ``DISARMED`` (outputs safe); ``None`` in any other state."""
        if self.state != State.ARMED:
            return None
        self.state = State.DISARMED
        self._held = None
        return Event(_ns(now_ns, "now_ns"), "disarmed")

    def reset(self, now_ns: int) -> Event:
        """Acknowledge a trip: ``TRIPPED`` -> ``DISARMED``."""
        if self.state != State.TRIPPED:
            raise SafetyError(f"reset() is not allowed in state {self.state.value} "
                              f"(allowed: tripped)")
        message = f"{self.trip_reason.value if self.trip_reason else ''}: {self.trip_message}"
        self.state = State.DISARMED
        self.trip_reason, self.trip_message = None, ""
        self._held = None
        return Event(_ns(now_ns, "now_ns"), "reset", None, f"acknowledged {message}")

    def trip(self, now_ns: int, reason: Reason, message: str) -> Event:
        """Trip from outside (DAQ fault, operator stop): outputs safe until reset + arm.

        Allowed in ``DISARMED`` and ``ARMED`` (a fault while disarmed latches too); in
        ``TRIPPED`` the first reason is kept and the event is still returned.
        """
        if self.state == State.UNCONFIGURED:
            raise SafetyError("trip() is not allowed in state unconfigured")
        return self._trip(_ns(now_ns, "now_ns"), Reason(reason), message)

    def _trip(self, now_ns: int, reason: Reason, message: str) -> Event:
        if self.state != State.TRIPPED:
            self.state = State.TRIPPED
            self.trip_reason, self.trip_message = reason, message
            self.counters["trips"] += 1
        self._held = None
        return Event(now_ns, "trip", reason, message)

    # ------------------------------------------------------------------ the cycle
    def step(self, now_ns: int, *, volts: Mapping[str, float], units: Mapping[str, float],
             command: Command | None = None) -> Decision:
        """Check one cycle and decide the outputs.

        Parameters
        ----------
        now_ns
            Time of the sample [ns].
        volts
            Input voltages by signal name [V] (``Sample.volts``).
        units
            The same inputs in engineering units, by key (``calibration.to_units``).
        command
            The newest command received since the last step, or ``None``.

        Returns
        -------
        Decision
            Outputs (safe unless armed with a good command), enable, state, events.
        """
        events: list[Event] = []
        if self.state == State.UNCONFIGURED or self.config is None:
            return Decision({}, False, self.state, (), False)
        cfg = self.config
        lim = self._limits_of(cfg)
        self.counters["steps"] += 1
        if type(now_ns) is not int or now_ns < _MIN_NOW_NS:
            now_ns = _ns(now_ns, "now_ns", minimum=_MIN_NOW_NS)
        faults: list[tuple[Reason, str]] = []
        if self._last_now is not None and now_ns < self._last_now:
            faults.append((Reason.CLOCK, f"time went backwards: now = {now_ns} ns < previous "
                                         f"{self._last_now} ns"))
        self._last_now = now_ns if self._last_now is None else max(now_ns, self._last_now)
        faults.extend(self._check_measurements(volts, units, now_ns, lim))

        bad: tuple[Reason, str] | None = None
        if command is not None:
            bad = self._check_command(now_ns, command, lim)
            if bad is None and command.stamp_ns != self._last_stamp:
                self._last_stamp = int(command.stamp_ns)
                if self.state == State.ARMED:
                    values = command.values
                    self._held = {k: float(values[k]) for k in lim.keys}
                    self._last_accept_ns = now_ns
                    self._bad_in_row = 0

        commanded = False
        outputs = lim.safe
        reasons = tuple([r for r, _ in faults]) if faults else ()
        if self.state == State.ARMED:
            if faults:
                events.append(self._trip(now_ns, *faults[0]))
            elif bad is not None:
                self.counters["bad_commands"] += 1
                self._bad_in_row += 1
                events.append(Event(now_ns, "bad_command", *bad))
                if self._bad_in_row > cfg.bad_command_limit:
                    events.append(self._trip(now_ns, bad[0], bad[1]))
            elif (self._last_accept_ns is not None
                  and now_ns - self._last_accept_ns >= cfg.command_timeout_ns):
                events.append(self._trip(
                    now_ns, Reason.COMMAND_TIMEOUT,
                    f"no command for {(now_ns - self._last_accept_ns) / 1e6:g} ms "
                    f"(allowed: < {cfg.command_timeout_ns / 1e6:g} ms)"))
            elif self._held is not None:
                candidate = self._limited(now_ns, lim)
                stroke = self._check_stroke(units, candidate, lim)
                if stroke is not None:
                    events.append(self._trip(now_ns, *stroke))
                else:
                    outputs, commanded = candidate, True
        else:  # not armed: commands reach nothing; faults are reported when they change
            if reasons != self._active_faults:
                if faults:
                    events.append(Event(now_ns, "fault", faults[0][0],
                                        "; ".join(m for _, m in faults)))
                else:
                    events.append(Event(now_ns, "fault_cleared"))
        self._active_faults = reasons
        self._faults_ok = not faults
        enable = self.state == State.ARMED
        if enable:
            self._prev = outputs if commanded else dict(outputs)  # a candidate is this step's own
            self._prev_now = now_ns
        return Decision(dict(outputs), enable, self.state, tuple(events), commanded)

    # ------------------------------------------------------------------ checks
    def _limits_of(self, cfg: SafetyConfig) -> _Limits:
        """The look-ups of ``cfg`` (made at configure, again if the config was replaced)."""
        lim = self._limits
        if lim is None or lim.config is not cfg:
            lim = self._limits = _Limits(cfg)
        return lim

    def _check_measurements(self, volts: Mapping[str, float], units: Mapping[str, float],
                            now_ns: int, lim: _Limits) -> list[tuple[Reason, str]]:
        cfg = lim.config
        isfinite, inf = math.isfinite, math.inf
        out: list[tuple[Reason, str]] = []
        for name, threshold in cfg.wire_break_V.items():
            v = volts.get(name)
            if v is not None and threshold <= v < inf:  # finite, above: most readings
                continue
            if v is None or not isfinite(v):
                out.append((Reason.SENSOR_INVALID, f"input {name} = {v!r} V is missing or "
                                                   f"not finite"))
            elif v < threshold:
                out.append((Reason.WIRE_BREAK, f"input {name} reads {v:.3f} V, below "
                                               f"{threshold:g} V: sensor wire broken (current "
                                               f"loop below 4 mA) or transducer failed"))
        for key, pressure in lim.measured:
            value = units.get(key)
            if value is None or not isfinite(value):
                out.append((Reason.SENSOR_INVALID, f"measurement {key} = {value!r} is missing "
                                                   f"or not finite"))
            elif pressure and value > cfg.max_pressure_MPa:
                out.append((Reason.OVER_PRESSURE, f"{key} = {value:.3f} MPa is above the limit "
                                                  f"(allowed: <= {cfg.max_pressure_MPa:g} MPa)"))
        x = units.get(cfg.position_key)
        if x is not None and isfinite(x):
            prev, self._last_position = self._last_position, float(x)
            if prev is not None and abs(x - prev) > cfg.max_position_step_mm:
                # no rod moves that far in one step: the signal went (or came back)
                self._position_lost = "" if self._position_lost else (
                    f"position jumped from {prev:.2f} to {x:.2f} mm in one step (allowed: <= "
                    f"{cfg.max_position_step_mm:g} mm): the position signal is lost (a broken "
                    f"wire of a 0-10 V transducer reads the open input); lost until the "
                    f"reading jumps back")
            if self._position_lost:
                out.append((Reason.WIRE_BREAK, self._position_lost))
        stuck = self._stuck.check(volts, now_ns)
        if stuck:
            out.extend((Reason.SENSOR_STUCK, m) for m in stuck)
        return out

    def _check_command(self, now_ns: int, command: Any, lim: _Limits
                       ) -> tuple[Reason, str] | None:
        cfg = lim.config
        raw_stamp: Any = getattr(command, "stamp_ns", None)
        values = getattr(command, "values", None)
        if isinstance(raw_stamp, bool) or not hasattr(raw_stamp, "__index__"):
            return Reason.COMMAND_MALFORMED, f"command stamp {raw_stamp!r} is not integer ns"
        stamp = int(raw_stamp)
        if type(values) is not dict and not isinstance(values, Mapping):
            return Reason.COMMAND_MALFORMED, f"command values {values!r} are not a mapping"
        keys = lim.keys
        # a dict whose keys are the outputs' has no unknown and no missing key
        if type(values) is not dict or values.keys() != lim.key_set:
            unknown = [k for k in values if k not in keys]
            missing = [k for k in keys if k not in values]
            if unknown or missing:
                return (Reason.COMMAND_MALFORMED,
                        f"command keys {sorted(values)!r} (allowed: exactly {list(keys)!r})")
        isfinite = math.isfinite
        for key in keys:
            v = values[key]
            try:
                fv = float(v)
            except (TypeError, ValueError):
                return Reason.COMMAND_MALFORMED, f"command {key} = {v!r} is not a number"
            if not isfinite(fv):
                return Reason.COMMAND_NOT_FINITE, f"command {key} = {fv!r} is not finite"
        if self._last_stamp is not None and stamp < self._last_stamp:
            return (Reason.COMMAND_STALE, f"command stamp {stamp} ns goes backwards "
                                          f"(previous {self._last_stamp} ns)")
        if now_ns - stamp > cfg.max_command_age_ns:
            return (Reason.COMMAND_STALE, f"command stamp {stamp} ns is "
                                          f"{(now_ns - stamp) / 1e6:g} ms old (allowed: <= "
                                          f"{cfg.max_command_age_ns / 1e6:g} ms)")
        if stamp - now_ns > cfg.max_command_lead_ns:
            return (Reason.COMMAND_STALE, f"command stamp {stamp} ns is "
                                          f"{(stamp - now_ns) / 1e6:g} ms in the future "
                                          f"(allowed: <= {cfg.max_command_lead_ns / 1e6:g} ms)")
        for key, lo, hi in lim.valid:
            fv = float(values[key])
            if not lo <= fv <= hi:
                return (Reason.COMMAND_OUT_OF_RANGE, f"command {key} = {fv!r} is out of range "
                                                     f"(allowed: {lo:g} to {hi:g})")
        return None

    def _limited(self, now_ns: int, lim: _Limits) -> dict[str, float]:
        """Held command clipped to the limits and rate limited from the previous output."""
        held = self._held or lim.safe
        dt = max(0, now_ns - (self._prev_now if self._prev_now is not None else now_ns)) * 1e-9
        prev_outputs = self._prev
        out: dict[str, float] = {}
        # min(max(x, lo), hi) as comparisons (lo <= hi, neither NaN: the same result)
        for key, lo, hi, rate, safe in lim.rates:
            target = held[key]
            target = lo if target < lo else hi if target > hi else target
            if rate is not None:
                prev = prev_outputs.get(key, safe)
                step = rate * dt
                lo_r, hi_r = prev - step, prev + step
                target = lo_r if target < lo_r else hi_r if target > hi_r else target
                target = lo if target < lo else hi if target > hi else target
            out[key] = target
        return out

    def _check_stroke(self, units: Mapping[str, float], outputs: Mapping[str, float],
                      lim: _Limits) -> tuple[Reason, str] | None:
        cfg = lim.config
        x = float(units[cfg.position_key])
        direction = sum([w * outputs[key] for key, w in lim.weights])
        lo, hi = cfg.stroke_limits_mm
        if x > hi and direction > 0:
            return (Reason.STROKE_LIMIT, f"position {x:.2f} mm is beyond the soft limit "
                                         f"{hi:g} mm and the command extends further")
        if x < lo and direction < 0:
            return (Reason.STROKE_LIMIT, f"position {x:.2f} mm is below the soft limit "
                                         f"{lo:g} mm and the command retracts further")
        return None


def default_safety_config(channel_map: ChannelMap, calibration: RigCalibration,
                          params: RigParams | None = None, *,
                          command_timeout_s: float = 0.020,
                          pump_max_pressure_MPa: float = 20.0,
                          relief_margin_MPa: float = 1.0,
                          stroke_margin_mm: float = 2.0,
                          pump_rate_rev_per_s2: float = 5000.0,
                          spool_rate_V_per_s: float = 2000.0,
                          position_step_factor: float = 5.0,
                          stuck_false_alarm: float | None = STUCK_FALSE_ALARM) -> SafetyConfig:
    """A supervisor configuration for a channel map, from the calibration and parameters.

    * outputs: ``valid`` = the calibrated range of the output channel; ``limit`` = that
      range cut to ``pump_circuit.max_speed_rpm`` (speeds) or ``valve_circuit.max_command_V``
      (spool); ``safe`` = the channel's ``safe_V`` in units; rate limits as given (project
      choices: 0 to 50 rev/s in 10 ms, 0 to 10 V in 5 ms, about the 70 Hz valve);
      extension weights: pump 2 (the only flow path of chamber B, Eqs. (3.15)-(3.16)) and
      the spool (P -> A for u > 0, Eq. (3.66));
    * pressure limit, on chambers A, B and the supply line (those in the map): the valve
      circuit's relief setting plus ``relief_margin_MPa``; the pump circuit has no relief
      valve in the model, ``pump_max_pressure_MPa`` (a project choice below the pumps'
      continuous rating);
    * stroke soft limits: ``stroke_margin_mm`` inside ``[0, cylinder.stroke_mm]``;
    * wire break thresholds: the channel map's ``wire_break_below_V``; the position
      signal is lost when it steps more than ``position_step_factor`` times what the rod
      can travel in one sample at the pumps' maximum speed (5 x 1.01 mm on the thesis
      rig);
    * stuck sensors: the inputs with a noise variance in ``params.sensors`` (position,
      chamber and supply pressures), each with :func:`hydro_daq.stuck.repeat_limit` of
      its noise at the card (the noise [unit] over the calibration's largest slope
      [unit/V]) and the card's code step, for ``stuck_false_alarm`` (``None``: no
      check, e.g. noise-free simulated transducers); not judged within one code of the
      ends of the calibration's ``signal_V`` (a transducer at the end of its span).
    """
    params = params or RigParams()
    circuit = channel_map.circuit
    calibration.require(channel_map.output_names)
    max_speed = params.pump_circuit.max_speed_rev_s
    outputs = []
    for ao in channel_map.outputs:
        cal = calibration[ao.name]
        valid = cal.range
        if cal.unit == "rev/s":
            limit = (max(valid[0], -max_speed), min(valid[1], max_speed))
            rate = pump_rate_rev_per_s2
        else:
            vmax = params.valve_circuit.max_command_V
            limit = (max(valid[0], -vmax), min(valid[1], vmax))
            rate = spool_rate_V_per_s
        weight = 1.0 if ao.name in ("pump2_speed_command", "spool_command") else 0.0
        outputs.append(OutputLimit(key=engineering_key(ao.name), valid=valid, limit=limit,
                                   max_rate_per_s=rate, safe=float(cal.to_units(ao.safe_V)),
                                   extension_weight=weight))
    if circuit == "valve":
        p_max = params.valve_circuit.relief_pressure_MPa + relief_margin_MPa
    else:
        p_max = pump_max_pressure_MPa
    stroke = params.cylinder.stroke_mm
    pressures = tuple(engineering_key(n) for n in ("pressure_a", "pressure_b", "pressure_s")
                      if n in channel_map.input_names)
    # the fastest the rod can go: pump 2 at its maximum speed into chamber B (3.16) (the
    # valve circuit's rod is slower); a position step of 5x that in one sample is a lost
    # signal, far above noise and quantisation (0.05 mm)
    period_s = 1.0 / channel_map.timing.sample_rate_Hz
    v_max = (params.pump_circuit.max_speed_rev_s
             * params.pump_circuit.displacement_mm3_per_rev / params.cylinder.area_b_mm2)
    max_step = max(position_step_factor * v_max * period_s, 1.0)
    timeout_ns = int(round(command_timeout_s * 1e9))
    stuck = _stuck_repeats(channel_map, calibration, params, stuck_false_alarm)
    lsb = lsb_volts(bits=channel_map.card.bits, range_V=channel_map.card.range_V)
    return SafetyConfig(
        stuck_repeats=stuck,
        stuck_span_V={n: (calibration[n].signal_V[0] + lsb, calibration[n].signal_V[1] - lsb)
                      for n in stuck},
        outputs=tuple(outputs), max_pressure_MPa=p_max,
        stroke_limits_mm=(stroke_margin_mm, stroke - stroke_margin_mm),
        wire_break_V={c.name: float(c.wire_break_below_V) for c in channel_map.inputs
                      if c.wire_break_below_V is not None},
        command_timeout_ns=timeout_ns, max_command_age_ns=timeout_ns,
        pressure_keys=pressures, position_key=engineering_key("position"),
        max_position_step_mm=max_step)


def _stuck_repeats(channel_map: ChannelMap, calibration: RigCalibration, params: RigParams,
                   false_alarm: float | None) -> dict[str, int]:
    """The stuck-sensor limits of :func:`default_safety_config` (see there)."""
    if false_alarm is None:
        return {}
    s = params.sensors
    variance = {"position": s.position_noise_variance_mm2,
                "pressure_a": s.pressure_a_noise_variance_MPa2,
                "pressure_b": s.pressure_b_noise_variance_MPa2,
                "pressure_s": s.supply_pressure_noise_variance_MPa2}
    step = lsb_volts(bits=channel_map.card.bits, range_V=channel_map.card.range_V)
    out = {}
    for name in channel_map.input_names:
        if name in variance:
            n = repeat_limit(math.sqrt(variance[name]) / calibration[name].max_slope, step,
                             false_alarm=false_alarm)
            if n is not None:
                out[name] = n
    return out
