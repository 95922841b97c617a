"""Channel maps: which logical signal is wired to which channel of the card.

The defaults are the connection tables of the thesis' Appendix D ("Pump / Valve
Controlled System NI 6025E Data Acquisition Card Connections", 100-pin SCB-100 block)
shipped as ``hydro_daq/config/pump_channels.yaml`` and ``valve_channels.yaml``; the
comments there give pin numbers and every choice the thesis does not make (the
digital enable and heartbeat lines). A channel map is a frozen dataclass validated
when built: signal names from :mod:`hydro_daq.signals`, physical channel names of
the card (``Dev1/ai15``, ``Dev1/ao0``, ``Dev1/port0/line0``), no channel used twice,
differential inputs only on ai0-ai7 with their ai(i+8) partner free (NI-DAQmx E Series
physical channels: "You can configure only channels 0 through 7 in differential mode
... channel plus eight is the negative input"), ranges inside the card's, safe output
values inside the output range, and a watchdog that is not switched off entirely.

YAML schema::

    version: 1
    circuit: pump | valve
    device: Dev1
    card: {model: NI PCI-6025E, ai_channels: 16, ao_channels: 2, do_ports: 4,
           do_lines_per_port: 8, bits: 12, range_V: [-10, 10]}
    timing: {sample_rate_Hz: 1000, buffer_samples: 1000, read_timeout_s: 0.1,
             max_backlog_samples: 1}
    inputs:                       # analog inputs, in the order of a Sample
      <signal>: {channel: Dev1/ai1, terminal: RSE | NRSE | DIFF, range_V: [-10, 10],
                 pin: 5, wire_break_below_V: -0.5, note: ...}   # pin, wire_break, note optional
    outputs:                      # analog outputs
      <signal>: {channel: Dev1/ao0, range_V: [-10, 10], safe_V: 0.0, pin: 20, note: ...}
    digital:                      # digital output lines
      <signal>: {line: Dev1/port0/line0, active_low: true, pin: 25, note: ...}
    watchdog: {device_timer: true, timeout_s: 0.05, heartbeat: heartbeat}
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from hydro_daq._files import read_shipped_yaml, read_yaml, shipped_config_path
from hydro_daq.errors import ChannelMapError
from hydro_daq.signals import AI, AO, DO, SIGNALS

__all__ = [
    "CardSpec",
    "Timing",
    "AnalogInputChannel",
    "AnalogOutputChannel",
    "DigitalLine",
    "WatchdogSpec",
    "ChannelMap",
    "REQUIRED_SIGNALS",
    "TERMINALS",
    "channel_map_from_dict",
    "default_channel_map",
    "load_channel_map",
    "shipped_config_path",
]

#: Terminal configurations (names of ``nidaqmx.constants.TerminalConfiguration``).
TERMINALS = ("RSE", "NRSE", "DIFF")
#: Signals a channel map of each circuit must have.
REQUIRED_SIGNALS: dict[str, tuple[str, ...]] = {
    "pump": ("position", "pressure_a", "pressure_b", "pump1_speed_command",
             "pump2_speed_command", "drive_enable"),
    "valve": ("position", "pressure_a", "pressure_b", "spool_command", "valve_enable"),
}
_AI_RE = re.compile(r"^(?P<dev>[^/\s]+)/ai(?P<i>\d+)$")
_AO_RE = re.compile(r"^(?P<dev>[^/\s]+)/ao(?P<i>\d+)$")
_DO_RE = re.compile(r"^(?P<dev>[^/\s]+)/port(?P<p>\d+)/line(?P<l>\d+)$")
_Channel = TypeVar("_Channel", bound="_AnalogChannel")


def _channel_number(pattern: re.Pattern[str], channel: str) -> int:
    """The number ``i`` of a physical channel that matches ``pattern`` (-1 if it does not)."""
    m = pattern.match(channel)
    return int(m.group("i")) if m else -1


def _err(where: str, value: Any, allowed: str) -> ChannelMapError:
    return ChannelMapError(f"{where} = {value!r} is not allowed (allowed: {allowed})")


def _num(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(where, value, "a number")
    if value != value or value in (float("inf"), float("-inf")):
        raise _err(where, value, "a finite number")
    return float(value)


def _int(value: Any, where: str, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _err(where, value, f"an integer >= {minimum}")
    return value


def _range(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise _err(where, value, "[lo, hi]")
    lo, hi = _num(value[0], f"{where}[0]"), _num(value[1], f"{where}[1]")
    if not lo < hi:
        raise _err(where, [lo, hi], "[lo, hi] with lo < hi")
    return lo, hi


@dataclass(frozen=True)
class CardSpec:
    """What the card has (defaults: NI 6025E, section 3.1 and NI-DAQmx E Series names).

    Attributes
    ----------
    model : str
    ai_channels, ao_channels : int
        Number of analog inputs (16) and outputs (2).
    do_ports, do_lines_per_port : int
        Digital ports (the 6025E: port0 = DIO0-7, port1-3 = the 8255's PA, PB, PC) and
        lines per port (8).
    bits : int
        Converter resolution (12).
    range_V : (float, float)
        Analog input/output range used [V] (+-10 V).
    """

    model: str = "NI PCI-6025E"
    ai_channels: int = 16
    ao_channels: int = 2
    do_ports: int = 4
    do_lines_per_port: int = 8
    bits: int = 12
    range_V: tuple[float, float] = (-10.0, 10.0)

    def __post_init__(self) -> None:
        for key in ("ai_channels", "ao_channels", "do_ports", "do_lines_per_port", "bits"):
            _int(getattr(self, key), f"card.{key}", minimum=1)
        object.__setattr__(self, "range_V", _range(self.range_V, "card.range_V"))


@dataclass(frozen=True)
class Timing:
    """Hardware timing of the acquisition.

    Attributes
    ----------
    sample_rate_Hz : float
        Analog input sample clock; paces the control loop (1000 Hz, section 3.1).
    buffer_samples : int
        Continuous AI buffer per channel [samples].
    read_timeout_s : float
        Longest wait for one sample before the read is a fault [s].
    max_backlog_samples : int
        Samples allowed to wait unread after a read; more means the loop is late.
    """

    sample_rate_Hz: float = 1000.0
    buffer_samples: int = 1000
    read_timeout_s: float = 0.1
    max_backlog_samples: int = 1

    def __post_init__(self) -> None:
        rate = _num(self.sample_rate_Hz, "timing.sample_rate_Hz")
        if not rate > 0:
            raise _err("timing.sample_rate_Hz", rate, "> 0")
        object.__setattr__(self, "sample_rate_Hz", rate)
        _int(self.buffer_samples, "timing.buffer_samples", minimum=2)
        timeout = _num(self.read_timeout_s, "timing.read_timeout_s")
        if not timeout > 1.0 / rate:
            raise _err("timing.read_timeout_s", timeout, f"> one sample period {1.0 / rate:g} s")
        object.__setattr__(self, "read_timeout_s", timeout)
        _int(self.max_backlog_samples, "timing.max_backlog_samples", minimum=0)

    @property
    def period_ns(self) -> int:
        """Sample period [ns] (1_000_000 at 1 kHz)."""
        return int(round(1e9 / self.sample_rate_Hz))


@dataclass(frozen=True)
class _AnalogChannel:
    """What an analog input and an analog output share: the signal and its physical
    channel, numbered by the pattern of its kind."""

    _PATTERN: ClassVar[re.Pattern[str]]
    name: str
    channel: str

    @property
    def index(self) -> int:
        """Channel number (15 for ``Dev1/ai15``, 0 for ``Dev1/ao0``)."""
        return _channel_number(self._PATTERN, self.channel)


@dataclass(frozen=True)
class AnalogInputChannel(_AnalogChannel):
    """One analog input: signal, physical channel, terminal configuration, range.

    Attributes
    ----------
    name : str
        Signal name.
    channel : str
        Physical channel (``Dev1/ai15``).
    terminal : str
        ``"RSE"``, ``"NRSE"`` or ``"DIFF"``.
    range_V : (float, float)
        ``min_val``, ``max_val`` of the DAQmx channel [V].
    pin : int or None
        Connector pin (SCB-100), documentation only.
    wire_break_below_V : float or None
        Below this input voltage the sensor wire is taken as broken (current loop below
        4 mA reads below 0 V); ``None`` = no check.
    note : str
    """

    _PATTERN = _AI_RE
    terminal: str = "RSE"
    range_V: tuple[float, float] = (-10.0, 10.0)
    pin: int | None = None
    wire_break_below_V: float | None = None
    note: str = ""


@dataclass(frozen=True)
class AnalogOutputChannel(_AnalogChannel):
    """One analog output: signal, physical channel, range and safe value [V]."""

    _PATTERN = _AO_RE
    range_V: tuple[float, float] = (-10.0, 10.0)
    safe_V: float = 0.0
    pin: int | None = None
    note: str = ""


@dataclass(frozen=True)
class DigitalLine:
    """One digital output line.

    Attributes
    ----------
    name : str
        Signal name (``drive_enable``, ``valve_enable``, ``heartbeat``).
    line : str
        Physical line (``Dev1/port0/line0``).
    active_low : bool
        ``True``: the line low means enabled (fail-safe with E Series lines, which power
        up as inputs pulled high; the relay coil sinks into the line).
    pin : int or None
    note : str
    """

    name: str
    line: str
    active_low: bool = True
    pin: int | None = None
    note: str = ""

    def level(self, enabled: bool) -> bool:
        """Line level (``True`` = high) for the enabled/disabled state."""
        return enabled != self.active_low

    @property
    def disabled_level(self) -> bool:
        """Line level that disables (also the watchdog expiration state)."""
        return self.level(False)


@dataclass(frozen=True)
class WatchdogSpec:
    """How a hung loop is caught in hardware.

    Attributes
    ----------
    device_timer : bool
        Use the card's watchdog timer (``nidaqmx.system.WatchdogTask``) with the enable
        lines' disabled levels as expiration states. X Series and industrial DIO boards
        have one; E Series boards such as the 6025E do not.
    timeout_s : float
        Watchdog timeout [s].
    heartbeat : str or None
        Digital line toggled by every ``pet_watchdog()``, for an external retriggerable
        watchdog relay in series with the enables; ``None`` = none.
    """

    device_timer: bool = True
    timeout_s: float = 0.05
    heartbeat: str | None = "heartbeat"


@dataclass(frozen=True)
class ChannelMap:
    """A validated channel map of one circuit.

    Attributes
    ----------
    circuit : str
        ``"pump"`` or ``"valve"``.
    device : str
        NI-DAQmx device name (``Dev1``).
    inputs, outputs, digital : tuple
        :class:`AnalogInputChannel`, :class:`AnalogOutputChannel`, :class:`DigitalLine`,
        in file order.
    card, timing, watchdog
        :class:`CardSpec`, :class:`Timing`, :class:`WatchdogSpec`.
    source : str
        Where it came from (for messages).
    """

    circuit: str
    device: str
    inputs: tuple[AnalogInputChannel, ...]
    outputs: tuple[AnalogOutputChannel, ...]
    digital: tuple[DigitalLine, ...]
    card: CardSpec = field(default_factory=CardSpec)
    timing: Timing = field(default_factory=Timing)
    watchdog: WatchdogSpec = field(default_factory=WatchdogSpec)
    source: str = "channel map"

    def __post_init__(self) -> None:
        src = self.source
        if self.circuit not in REQUIRED_SIGNALS:
            raise _err(f"{src}: circuit", self.circuit, "pump, valve")
        if not isinstance(self.device, str) or not self.device or "/" in self.device:
            raise _err(f"{src}: device", self.device, "a device name such as Dev1")
        card = self.card
        used: dict[str, str] = {}
        names: set[str] = set()

        def claim(kind: str, name: str, physical: str) -> None:
            where = f"{src}: {kind}.{name}"
            sig = SIGNALS.get(name)
            if sig is None or sig.kind != {"inputs": AI, "outputs": AO, "digital": DO}[kind]:
                allowed = ", ".join(n for n, s in SIGNALS.items()
                                    if s.kind == {"inputs": AI, "outputs": AO,
                                                  "digital": DO}[kind])
                raise ChannelMapError(f"{src}: unknown signal {kind}.{name} "
                                      f"(allowed: {allowed})")
            if name in names:
                raise ChannelMapError(f"{where} is given twice")
            names.add(name)
            if physical in used:
                raise ChannelMapError(f"{where}: channel {physical!r} is already used by "
                                      f"{used[physical]} (allowed: each channel once)")
            used[physical] = name

        def claim_analog(kind: str, ch: _AnalogChannel, count: int, allowed: str = "") -> str:
            """Claim the analog channel ``ch`` (``kind``: inputs, outputs), one of the card's
            ``count`` (``allowed``: more of the allowed text); ``where`` it is in the map."""
            where = f"{src}: {kind}.{ch.name}"
            claim(kind, ch.name, ch.channel)
            m = ch._PATTERN.match(ch.channel)
            if m is None or m.group("dev") != self.device or ch.index >= count:
                prefix = f"{self.device}/a{kind[0]}"
                raise _err(f"{where}.channel", ch.channel,
                           f"{prefix}0 to {prefix}{count - 1}{allowed}")
            return where

        for ch in self.inputs:
            where = claim_analog("inputs", ch, card.ai_channels)
            if ch.terminal not in TERMINALS:
                raise _err(f"{where}.terminal", ch.terminal, ", ".join(TERMINALS))
            self._check_range(f"{where}.range_V", ch.range_V)
            if ch.wire_break_below_V is not None:
                wb = _num(ch.wire_break_below_V, f"{where}.wire_break_below_V")
                if not ch.range_V[0] < wb < ch.range_V[1]:
                    raise _err(f"{where}.wire_break_below_V", wb,
                               f"inside range_V = [{ch.range_V[0]:g}, {ch.range_V[1]:g}] V")
        half = card.ai_channels // 2
        for ch in self.inputs:
            if ch.terminal == "DIFF":
                where = f"{src}: inputs.{ch.name}"
                if ch.index >= half:
                    raise _err(f"{where}.terminal", "DIFF",
                               f"RSE or NRSE on ai{ch.index} (only ai0-ai{half - 1} can be "
                               f"differential, with ai(i+{half}) as the negative input)")
                partner = f"{self.device}/ai{ch.index + half}"
                if partner in used:
                    raise ChannelMapError(
                        f"{where}: differential on ai{ch.index} needs {partner} as its "
                        f"negative input, but {used[partner]} uses it")
        for ao in self.outputs:
            where = claim_analog("outputs", ao, card.ao_channels,
                                 f" (the card has {card.ao_channels} analog outputs)")
            self._check_range(f"{where}.range_V", ao.range_V)
            safe = _num(ao.safe_V, f"{where}.safe_V")
            if not ao.range_V[0] <= safe <= ao.range_V[1]:
                raise _err(f"{where}.safe_V", safe,
                           f"inside range_V = [{ao.range_V[0]:g}, {ao.range_V[1]:g}] V")
        for do in self.digital:
            where = f"{src}: digital.{do.name}"
            claim("digital", do.name, do.line)
            m = _DO_RE.match(do.line)
            if (m is None or m.group("dev") != self.device
                    or int(m.group("p")) >= card.do_ports
                    or int(m.group("l")) >= card.do_lines_per_port):
                raise _err(f"{where}.line", do.line,
                           f"{self.device}/port<0-{card.do_ports - 1}>/"
                           f"line<0-{card.do_lines_per_port - 1}>")
            if not isinstance(do.active_low, bool):
                raise _err(f"{where}.active_low", do.active_low, "true, false")
        for name in REQUIRED_SIGNALS[self.circuit]:
            if name not in names:
                raise ChannelMapError(f"{src}: the {self.circuit} circuit needs signal {name!r} "
                                      f"(required: {', '.join(REQUIRED_SIGNALS[self.circuit])})")
        wd = self.watchdog
        timeout = _num(wd.timeout_s, f"{src}: watchdog.timeout_s")
        if not timeout > 0:
            raise _err(f"{src}: watchdog.timeout_s", timeout, "> 0")
        if not isinstance(wd.device_timer, bool):
            raise _err(f"{src}: watchdog.device_timer", wd.device_timer, "true, false")
        if wd.heartbeat is not None and wd.heartbeat not in {d.name for d in self.digital}:
            raise _err(f"{src}: watchdog.heartbeat", wd.heartbeat,
                       "the name of a line in 'digital', or null")
        if not wd.device_timer and wd.heartbeat is None:
            raise ChannelMapError(f"{src}: watchdog.device_timer = false and watchdog.heartbeat "
                                  f"= null leave the outputs without a hardware watchdog "
                                  f"(allowed: at least one of them)")

    def _check_range(self, where: str, value: tuple[float, float]) -> None:
        lo, hi = _range(value, where)
        c_lo, c_hi = self.card.range_V
        if lo < c_lo or hi > c_hi:
            raise _err(where, [lo, hi], f"within the card range [{c_lo:g}, {c_hi:g}] V")

    # ------------------------------------------------------------------ look-ups
    @cached_property
    def input_names(self) -> tuple[str, ...]:
        """Analog input signal names, in sample order (read every sample: worked out once)."""
        return tuple(c.name for c in self.inputs)

    @cached_property
    def output_names(self) -> tuple[str, ...]:
        """Analog output signal names, in write order (worked out once)."""
        return tuple(c.name for c in self.outputs)

    @property
    def enable_lines(self) -> tuple[DigitalLine, ...]:
        """The digital lines that enable drives or the valve driver (all but the heartbeat)."""
        return tuple(d for d in self.digital if d.name != self.watchdog.heartbeat)

    @property
    def heartbeat_line(self) -> DigitalLine | None:
        """The heartbeat line, if any."""
        for d in self.digital:
            if d.name == self.watchdog.heartbeat:
                return d
        return None

    @property
    def safe_volts(self) -> dict[str, float]:
        """Safe value of every analog output [V], by signal name."""
        return {c.name: c.safe_V for c in self.outputs}

    def input(self, name: str) -> AnalogInputChannel:
        """The analog input of signal ``name``."""
        return self._named(self.inputs, name, "input")

    def output(self, name: str) -> AnalogOutputChannel:
        """The analog output of signal ``name``."""
        return self._named(self.outputs, name, "output")

    def _named(self, channels: Sequence[_Channel], name: str, kind: str) -> _Channel:
        """The channel of signal ``name`` among ``channels``, the analog ``kind`` (input,
        output) of the map."""
        for c in channels:
            if c.name == name:
                return c
        raise ChannelMapError(f"{self.source}: no analog {kind} {name!r} "
                              f"({kind}s: {', '.join(c.name for c in channels)})")


# --------------------------------------------------------------------------- YAML
_TOP_KEYS = ("version", "circuit", "device", "card", "timing", "inputs", "outputs", "digital",
             "watchdog")
_SECTION_KEYS = {
    "inputs": ("channel", "terminal", "range_V", "pin", "wire_break_below_V", "note"),
    "outputs": ("channel", "range_V", "safe_V", "pin", "note"),
    "digital": ("line", "active_low", "pin", "note"),
}


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ChannelMapError(f"{where} must be a mapping, got {type(value).__name__}")
    return value


def _check_keys(entry: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in entry:
        if key not in allowed:
            raise ChannelMapError(f"unknown key {where}.{key} (allowed: {', '.join(allowed)})")


def channel_map_from_dict(data: Any, *, source: str = "channel map") -> ChannelMap:
    """Build a :class:`ChannelMap` from the YAML schema of the module docstring.

    Raises
    ------
    ChannelMapError
        For an unknown key (named), an unknown signal, a channel the card does not have,
        a channel used twice, a bad range or terminal configuration.
    """
    top = _mapping(data, source)
    _check_keys(top, _TOP_KEYS, source)
    if top.get("version", 1) != 1:
        raise _err(f"{source}: version", top.get("version"), "1")
    for key in ("circuit", "device", "inputs", "outputs"):
        if key not in top:
            raise ChannelMapError(f"{source}: {key!r} is missing")
    card_d = _mapping(top.get("card"), f"{source}: card")
    _check_keys(card_d, tuple(CardSpec.__dataclass_fields__), f"{source}: card")
    timing_d = _mapping(top.get("timing"), f"{source}: timing")
    _check_keys(timing_d, tuple(Timing.__dataclass_fields__), f"{source}: timing")
    wd_d = _mapping(top.get("watchdog"), f"{source}: watchdog")
    _check_keys(wd_d, tuple(WatchdogSpec.__dataclass_fields__), f"{source}: watchdog")
    try:
        card_kwargs: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                       for k, v in card_d.items()}
        card = CardSpec(**card_kwargs)
        timing = Timing(**timing_d)
    except ChannelMapError as err:
        raise ChannelMapError(f"{source}: {err}") from None
    sections: dict[str, list[Any]] = {"inputs": [], "outputs": [], "digital": []}
    classes = {"inputs": AnalogInputChannel, "outputs": AnalogOutputChannel,
               "digital": DigitalLine}
    for section, cls in classes.items():
        entries = _mapping(top.get(section), f"{source}: {section}")
        for name, entry in entries.items():
            where = f"{source}: {section}.{name}"
            entry = _mapping(entry, where)
            _check_keys(entry, _SECTION_KEYS[section], where)
            first = "line" if section == "digital" else "channel"
            if first not in entry:
                raise ChannelMapError(f"{where}.{first} is missing")
            kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in entry.items()}
            kwargs["note"] = str(kwargs.get("note", ""))
            sections[section].append(cls(name=str(name), **kwargs))
    return ChannelMap(circuit=top["circuit"], device=top["device"],
                      inputs=tuple(sections["inputs"]), outputs=tuple(sections["outputs"]),
                      digital=tuple(sections["digital"]), card=card, timing=timing,
                      watchdog=WatchdogSpec(**wd_d), source=source)


def load_channel_map(path: str | Path) -> ChannelMap:
    """Load a channel map YAML file."""
    data, source = read_yaml(path, ChannelMapError)
    return channel_map_from_dict(data, source=source)


def default_channel_map(circuit: str) -> ChannelMap:
    """The shipped Appendix D channel map of ``circuit`` (``"pump"`` or ``"valve"``)."""
    if circuit not in REQUIRED_SIGNALS:
        raise _err("circuit", circuit, "pump, valve")
    data, source = read_shipped_yaml(f"{circuit}_channels.yaml", ChannelMapError)
    return channel_map_from_dict(data, source=source)
