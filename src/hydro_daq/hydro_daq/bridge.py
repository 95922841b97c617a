"""One control cycle of the DAQ bridge, without ROS: backend, calibration and supervisor.

:class:`Bridge` is the loop of :mod:`hydro_daq.backends.base` as an object the node
owns (and a test can drive by hand)::

    bridge.open()                                  # outputs safe, enables off
    sample, units = bridge.read()                  # volts -> engineering units
    cycle = bridge.step(now_ns, sample, units, command)  # supervisor decides, card written
    ...
    bridge.close()                                 # safe values first, then released

:meth:`Bridge.step` passes the newest command through the supervisor, converts its
decision (safe values, limited command) to volts, writes them, switches the enable
lines when the decision changes them and pets the hardware watchdog. A backend error
in any of these writes the safe values (the backend does that itself first), trips
the supervisor with ``daq_fault`` and is reported in the returned :class:`Cycle`;
nothing is raised from a cycle. Every way out of a run goes through
:meth:`Bridge.write_safe` or :meth:`Bridge.close`, which write the safe values before
anything is released: NI-DAQmx leaves an E Series analog output at its last value
when its task is closed.

Commands arrive in engineering units keyed ``<signal>_<unit>``; outputs the
controller does not command (the valve circuit's supply pump speed) are added from
``BridgeConfig.fixed_commands``. Simulated faults for tests and demonstrations
(:func:`parse_sim_faults`) are applied to a :class:`~hydro_daq.backends.sim.SimBackend`
by :meth:`Bridge.apply_sim_faults`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hydro_daq.backends.base import DaqBackend, Sample
from hydro_daq.calibration import RigCalibration
from hydro_daq.channels import ChannelMap
from hydro_daq.errors import DaqError, SafetyError
from hydro_daq.safety import Command, Decision, Event, Reason, SafetyConfig, State, Supervisor

__all__ = ["BridgeConfig", "Cycle", "Bridge", "SimFault", "SIM_FAULT_KINDS", "parse_sim_faults"]

#: Kinds of :class:`SimFault`.
SIM_FAULT_KINDS = ("broken_wire", "stuck", "offset", "pressure", "read_timeout", "overrun")
_READ_FAULTS = ("read_timeout", "overrun")  # of the card, not of an input: no target


@dataclass(frozen=True)
class SimFault:
    """A fault to inject on the simulated rig.

    Attributes
    ----------
    kind : str
        ``broken_wire`` (the input's wire cut: a 4-20 mA loop reads about -2.5 V),
        ``stuck`` (the input reads ``value`` [V]; NaN: its last reading, frozen),
        ``offset`` (the transducer reads ``value`` [unit] too high), ``pressure``
        (chamber ``target`` held at ``value`` [MPa]: a blocked line or an external
        load), ``read_timeout`` / ``overrun``
        (every read of the card fails from then on, as NI-DAQmx's -200284 / -200279).
    target : str
        Input signal name, or for ``pressure`` the chamber ``a``, ``b`` or ``s``;
        empty for the read faults.
    value : float
    """

    kind: str
    target: str
    value: float = 0.0


def parse_sim_faults(text: str, *, inputs: tuple[str, ...]) -> tuple[SimFault, ...]:
    """Faults from their text form, comma separated (empty text: none).

    ``broken_wire:<input>``, ``stuck:<input>`` (frozen at its last reading),
    ``stuck:<input>=<V>``, ``offset:<input>=<unit>``, ``pressure:<a|b|s>=<MPa>``,
    ``read_timeout``, ``overrun``; ``inputs`` are the inputs of the channel map.

    Raises
    ------
    SafetyError
        For an unknown kind, input or chamber, or a missing / non-finite value.
    """
    faults: list[SimFault] = []
    forms = ("broken_wire:<input>, stuck:<input>[=<V>], offset:<input>=<unit>, "
             "pressure:<a|b|s>=<MPa>, read_timeout, overrun")
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        kind, _, rest = part.partition(":")
        target, eq, raw = rest.partition("=")
        kind, target = kind.strip(), target.strip()
        if kind not in SIM_FAULT_KINDS:
            raise SafetyError(f"sim fault {part!r}: kind {kind!r} is not allowed (allowed: "
                              f"{forms})")
        if kind in _READ_FAULTS:
            if rest:
                raise SafetyError(f"sim fault {part!r}: {kind} takes no input or value "
                                  f"(allowed: {kind})")
            faults.append(SimFault(kind, ""))
            continue
        if kind == "pressure":
            if target not in ("a", "b", "s"):
                raise SafetyError(f"sim fault {part!r}: chamber {target!r} is not allowed "
                                  f"(allowed: a, b, s)")
        elif target not in inputs:
            raise SafetyError(f"sim fault {part!r}: input {target!r} is not allowed (allowed: "
                              f"{', '.join(inputs)})")
        value = 0.0
        if kind == "stuck" and not eq:
            value = math.nan  # frozen at the last reading
        elif kind != "broken_wire":
            try:
                value = float(raw) if eq else math.nan
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise SafetyError(f"sim fault {part!r}: needs a finite value after '=' "
                                  f"(allowed: {forms})")
        elif eq:
            raise SafetyError(f"sim fault {part!r}: broken_wire takes no value "
                              f"(allowed: broken_wire:<input>)")
        faults.append(SimFault(kind, target, value))
    return tuple(faults)


@dataclass(frozen=True)
class BridgeConfig:
    """Everything a :class:`Bridge` needs besides its backend.

    Attributes
    ----------
    channel_map : ChannelMap
    calibration : RigCalibration
        Must calibrate every input and output of the map.
    safety : SafetyConfig
        Its outputs must be exactly the map's analog outputs.
    fixed_commands : Mapping[str, float]
        Output values [unit] added to every command, by engineering key (outputs the
        controller does not command, such as ``supply_speed_command_rev_per_s``).
    """

    channel_map: ChannelMap
    calibration: RigCalibration
    safety: SafetyConfig
    fixed_commands: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.calibration.require(self.channel_map.input_names)
        self.calibration.require(self.channel_map.output_names)
        keys = sorted(o.key for o in self.safety.outputs)
        expected = sorted(self.calibration[n].key for n in self.channel_map.output_names)
        if keys != expected:
            raise SafetyError(f"safety outputs {keys!r} are not the channel map's outputs "
                              f"{expected!r} ({self.channel_map.source})")
        for key, value in self.fixed_commands.items():
            if key not in keys or not math.isfinite(float(value)):
                raise SafetyError(f"fixed command {key} = {value!r} is not allowed (allowed: "
                                  f"a finite value for one of {keys!r})")
        object.__setattr__(self, "fixed_commands",
                           {k: float(v) for k, v in self.fixed_commands.items()})


@dataclass(frozen=True)
class Cycle:
    """What one :meth:`Bridge.step` did.

    Attributes
    ----------
    decision : Decision
        The supervisor's decision (outputs in engineering units, enable, state, events).
    volts : dict[str, float]
        Output voltages written, by signal name [V] (the safe values after an error).
    enable : bool
        Level the enable lines were left at (``True`` = drives enabled).
    error : DaqError or None
        The backend error of this cycle (the supervisor tripped with ``daq_fault``).
    """

    decision: Decision
    volts: dict[str, float]
    enable: bool
    error: DaqError | None = None

    @property
    def events(self) -> tuple[Event, ...]:
        return self.decision.events


class Bridge:
    """Backend + calibration + supervisor (see the module docstring).

    Parameters
    ----------
    config
        Maps, calibration, limits.
    backend
        The card or its simulation (not yet open).

    Attributes
    ----------
    supervisor : Supervisor
    backend : DaqBackend
    volts : dict[str, float]
        The output voltages last written [V].
    enabled : bool
        The enable level last written.
    """

    def __init__(self, config: BridgeConfig, backend: DaqBackend) -> None:
        self.config = config
        self.backend = backend
        self.supervisor = Supervisor(config.safety)
        self._safe_volts = dict(config.channel_map.safe_volts)
        self.volts: dict[str, float] = dict(self._safe_volts)
        self.enabled = False
        self._output_keys = tuple(o.key for o in config.safety.outputs)
        cal = config.calibration
        # the conversions of one float each, by signal name (inputs) and by key (outputs)
        self._to_units = {name: (c.key, c.units_of) for name, c in cal.channels.items()}
        self._to_volts = {c.key: (name, c.volts_of) for name, c in cal.channels.items()}

    # ------------------------------------------------------------------ open / close
    def open(self) -> None:
        """Open the backend (outputs at their safe values, enables off)."""
        self.backend.open()
        self.volts, self.enabled = dict(self._safe_volts), False

    def close(self) -> None:
        """Safe values, then release the backend (also after errors; never raises)."""
        self.write_safe()
        try:
            self.backend.close()
        except DaqError:
            pass

    def write_safe(self) -> DaqError | None:
        """Analog outputs to their safe values and enables off, now (best effort).

        Returns the backend's error, if writing failed (it has tried every output).
        """
        self.volts, self.enabled = dict(self._safe_volts), False
        if not self.backend.is_open:
            return None
        try:
            self.backend.write_safe()
        except DaqError as err:
            return err
        return None

    # ------------------------------------------------------------------ the cycle
    def read(self) -> tuple[Sample, dict[str, float]]:
        """The next sample and its engineering values by key (``position_mm``, ...).

        Raises
        ------
        DaqError
            From the backend (which has written the safe values already).
        """
        sample = self.backend.read()
        to_units = self._to_units
        units: dict[str, float] = {}
        for name, v in sample.volts.items():
            conv = to_units.get(name)
            if conv is None or type(v) is not float:  # the calibration's own way (or error)
                cal = self.config.calibration
                return sample, {k: float(u) for k, u in cal.to_units(sample.volts).items()}
            units[conv[0]] = conv[1](v)
        return sample, units

    def command(self, stamp_ns: int, values: Mapping[str, Any]) -> Command:
        """A :class:`Command` of the controller's values plus the fixed ones (not judged)."""
        return Command(stamp_ns, {**self.config.fixed_commands, **values})

    def step(self, now_ns: int, sample: Sample, units: Mapping[str, float],
             command: Command | None) -> Cycle:
        """Let the supervisor decide on ``command`` and write its decision to the card.

        Parameters
        ----------
        now_ns
            Time of ``sample`` on the stamps' time line [ns].
        sample, units
            The newest measurement (from :meth:`read`).
        command
            The newest command since the last step, or ``None``.
        """
        decision = self.supervisor.step(now_ns, volts=sample.volts, units=units,
                                        command=command)
        volts = self._volts_of(decision.outputs)
        try:
            self.backend.write(dict(volts))
            self.volts = volts
            if decision.enable != self.enabled:
                self.backend.set_enable(decision.enable)
                self.enabled = decision.enable
            self.backend.pet_watchdog()
        except DaqError as err:
            return self._fault(now_ns, decision, err)
        return Cycle(decision, dict(self.volts), self.enabled)

    def _volts_of(self, outputs: Mapping[str, float]) -> dict[str, float]:
        """The volts of the outputs [unit], by signal name [V] (``RigCalibration.to_volts``)."""
        to_volts = self._to_volts
        volts: dict[str, float] = {}
        for key, value in outputs.items():
            conv = to_volts.get(key)
            if conv is None or type(value) is not float:  # the calibration's own way (or error)
                cal = self.config.calibration
                return {k: float(v) for k, v in cal.to_volts(outputs).items()}
            volts[conv[0]] = conv[1](value)
        return volts

    def _fault(self, now_ns: int, decision: Decision, err: DaqError) -> Cycle:
        self.write_safe()
        events = list(decision.events)
        if self.supervisor.state in (State.ARMED, State.DISARMED):
            events.append(self.supervisor.trip(now_ns, Reason.DAQ_FAULT, str(err)))
        tripped = Decision(self.config.safety.safe_outputs, False, self.supervisor.state,
                           tuple(events), False)
        return Cycle(tripped, dict(self.volts), False, err)

    def trip(self, now_ns: int, reason: Reason, message: str) -> Event:
        """Trip from outside (a DAQ fault, the lockstep watchdog): safe values first."""
        self.write_safe()
        return self.supervisor.trip(now_ns, reason, message)

    # ------------------------------------------------------------------ arming
    def arm(self, now_ns: int) -> list[Event]:
        """Acknowledge a trip (if tripped), clear a hardware watchdog expiry, arm, enable.

        Raises
        ------
        SafetyError
            When arming is refused (the reason in the message); a trip stays latched.
        DaqError
            When the enable lines cannot be switched (the safe values are written).
        """
        sup = self.supervisor
        if sup.state == State.TRIPPED and sup.measurement_faults:
            what = ", ".join(r.value for r in sup.measurement_faults)
            reason = sup.trip_reason.value if sup.trip_reason else ""
            raise SafetyError(f"arm() refused: the measurements still fail a check ({what}); "
                              f"the trip ({reason}: {sup.trip_message}) stays")
        events: list[Event] = []
        if sup.state == State.TRIPPED:
            events.append(sup.reset(now_ns))
        self.backend.clear_watchdog_expiration()
        events.append(sup.arm(now_ns))
        try:
            self.backend.set_enable(True)
            self.enabled = True
        except DaqError:
            self.write_safe()
            sup.trip(now_ns, Reason.DAQ_FAULT, "enable lines could not be switched on")
            raise
        return events

    def disarm(self, now_ns: int) -> Event | None:
        """Safe values and enables off first, then the supervisor disarms."""
        self.write_safe()
        return self.supervisor.disarm(now_ns)

    # ------------------------------------------------------------------ simulation
    def apply_sim_faults(self, faults: tuple[SimFault, ...]) -> None:
        """Replace the faults of a simulated backend by ``faults`` (empty: clear all).

        Raises
        ------
        SafetyError
            When the backend is not the simulation.
        """
        backend: Any = self.backend
        if not hasattr(backend, "inject_fault"):
            raise SafetyError(f"sim faults need the sim backend (this is "
                              f"{type(backend).__name__})")
        backend.clear_faults()
        for f in faults:
            if f.kind == "pressure":
                backend.set_pressure(f.target, f.value, hold=True)
            elif f.kind in _READ_FAULTS:
                backend.fail_reads(f.kind)
            else:
                backend.inject_fault(f.target, f.kind, f.value)

    # ------------------------------------------------------------------ look-ups
    @property
    def output_keys(self) -> tuple[str, ...]:
        """Engineering keys of the outputs, in the supervisor's order."""
        return self._output_keys

    @property
    def outputs_safe(self) -> bool:
        """Whether the outputs last written are the safe values with the enables off."""
        return not self.enabled and self.volts == self._safe_volts
