"""Calibration as data: volts <-> engineering units, one YAML file per rig.

Every analog signal (:mod:`hydro_daq.signals`) has one calibration: a piecewise-linear
map from the volts the card sees to the thesis' engineering unit, given either as a
straight line (``gain``/``offset`` or two points) or as a look-up table (the thesis'
RTWT model converted volts to mm, MPa and rev/s "through a look up table", section 5
intro, Figure 5-1). Beyond the ends of a table the end segments are extended (never
clamped: a clamped reading would hide a sensor fault from the supervisor).

Validation happens once, when a calibration is built or loaded: finite numbers,
strictly increasing volts, strictly monotonic values, the engineering ``range`` covered
by the table and mapped inside the transducer's electrical span ``signal_V``, which in
turn lies inside the card's input/output range; unknown keys are refused with their
name. Conversions are vectorised (scalars in, floats out; arrays in, arrays out).

The card quantises: 12 bits over +-10 V is 20/4096 V per LSB (NI 6025E, section 3.1).
:func:`quantise_volts` rounds volts as the card does: the round trip units -> volts ->
card -> units is within half an LSB times the map's slope up to the top code
(``+10 V - 1 LSB``), and within one LSB times the slope up to +10 V (the top code is
one LSB below full scale).

The 4-20 mA loops of the pressure transmitters (Stauff SPT) pass a Weidmueller WAS4
converter to 0-10 V: 4 mA = 0 V = 0 bar, 20 mA = 10 V = 400 bar, so a current below
4 mA reads below 0 V (a broken wire, 0 mA, reads -2.5 V). :func:`loop_current_to_volts`
and :func:`volts_to_loop_current` are that conversion.

YAML schema (``hydro_daq/config/rig_calibration.yaml`` is the thesis rig)::

    version: 1
    channels:
      <signal name>:                 # a key of hydro_daq.signals.SIGNALS (analog only)
        unit: MPa                    # must be the signal's unit (mm, MPa, rev/s, V)
        range: [0.0, 40.0]           # engineering range the map must cover [unit]
        signal_V: [0.0, 10.0]        # the transducer's / drive's electrical span [V]
        linear: {gain: 4.0, offset: 0.0}          # unit = gain * V + offset, or
        linear: {points: [[0.0, 0.0], [10.0, 40.0]]}  # two (V, unit) points, or
        table: {volts: [...], values: [...]}       # look-up table, >= 2 points
        note: free text              # optional
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hydro_daq._files import read_shipped_yaml, read_yaml
from hydro_daq.errors import CalibrationError
from hydro_daq.signals import AI, AO, SIGNALS, signal_of_key
from hydro_msgs_py.units import rpm_to_rev_s
from hydro_plant.params import RigParams

__all__ = [
    "CARD_RANGE_V",
    "CARD_BITS",
    "ChannelCalibration",
    "RigCalibration",
    "calibration_from_dict",
    "calibration_to_dict",
    "default_calibration",
    "load_calibration",
    "lsb_volts",
    "quantise_volts",
    "loop_current_to_volts",
    "volts_to_loop_current",
    "DEFAULT_CALIBRATION_FILE",
]

Array = NDArray[np.float64]

#: Input and output range of the NI 6025E used for every channel [V] (section 3.1).
CARD_RANGE_V: tuple[float, float] = (-10.0, 10.0)
#: Resolution of the NI 6025E's converters [bit].
CARD_BITS: int = 12
#: The shipped calibration of the thesis rig (inside the package).
DEFAULT_CALIBRATION_FILE = "rig_calibration.yaml"

_CHANNEL_KEYS = ("unit", "range", "signal_V", "linear", "table", "note")
_RANGE_TOLERANCE_V = 1e-9


# --------------------------------------------------------------------------- card, loops
def lsb_volts(*, bits: int = CARD_BITS, range_V: tuple[float, float] = CARD_RANGE_V) -> float:
    """One code step of the converter [V]: ``(hi - lo) / 2**bits`` (20/4096 V for the 6025E)."""
    return (range_V[1] - range_V[0]) / float(2 ** bits)


def quantise_volts(volts: ArrayLike, *, bits: int = CARD_BITS,
                   range_V: tuple[float, float] = CARD_RANGE_V) -> Array | float:
    """Volts as the card converts them: clipped to the range and rounded to a code.

    Codes run from 0 (``range_V[0]``) to ``2**bits - 1`` (one LSB below ``range_V[1]``);
    a 12-bit +-10 V converter reads -10 V to 9.99512 V in steps of 20/4096 V.

    Parameters
    ----------
    volts : array_like
        Voltages [V], any shape.

    Returns
    -------
    float or ndarray
        Same shape as ``volts`` [V].
    """
    if isinstance(volts, (float, int)) and not isinstance(volts, bool):
        return quantiser(bits=bits, range_V=tuple(range_V))(volts)
    lo = range_V[0]
    lsb = lsb_volts(bits=bits, range_V=range_V)
    v = np.asarray(volts, dtype=np.float64)
    codes = np.clip(np.round((v - lo) / lsb), 0, 2 ** bits - 1)
    out = lo + codes * lsb
    return float(out) if out.ndim == 0 else out


@functools.lru_cache(maxsize=16)
def quantiser(*, bits: int = CARD_BITS, range_V: tuple[float, float] = CARD_RANGE_V
              ) -> Callable[[float], float]:
    """:func:`quantise_volts` of one reading [V], its constants worked out once (the
    1 kHz loop)."""
    lo = range_V[0]
    lsb = lsb_volts(bits=bits, range_V=range_V)
    top = 2 ** bits - 1

    def quantise(volts: float) -> float:
        if volts != volts:
            return math.nan
        code = round((volts - lo) / lsb)
        code = 0 if code < 0 else top if code > top else code
        return lo + code * lsb

    return quantise


def loop_current_to_volts(current_mA: ArrayLike, *, loop_mA: tuple[float, float] = (4.0, 20.0),
                          out_V: tuple[float, float] = (0.0, 10.0)) -> Array | float:
    """Current-loop signal converter (WAS4): ``loop_mA`` maps linearly onto ``out_V``.

    Not clipped: below 4 mA the output goes below 0 V (0 mA -> -2.5 V).
    """
    one = isinstance(current_mA, float)  # one reading (the 1 kHz loop): no numpy per call
    i = current_mA if one else np.asarray(current_mA, dtype=np.float64)
    v = out_V[0] + (i - loop_mA[0]) * (out_V[1] - out_V[0]) / (loop_mA[1] - loop_mA[0])
    if one:
        return v
    return float(v) if v.ndim == 0 else v


def volts_to_loop_current(volts: ArrayLike, *, loop_mA: tuple[float, float] = (4.0, 20.0),
                          out_V: tuple[float, float] = (0.0, 10.0)) -> Array | float:
    """Inverse of :func:`loop_current_to_volts` [mA]."""
    v = np.asarray(volts, dtype=np.float64)
    i = loop_mA[0] + (v - out_V[0]) * (loop_mA[1] - loop_mA[0]) / (out_V[1] - out_V[0])
    return float(i) if i.ndim == 0 else i


# --------------------------------------------------------------------------- one channel
def _pwl_scalar(xp: tuple[float, ...], fp: tuple[float, ...], x: float) -> float:
    """:func:`_pwl` of one number, without numpy's per-call overhead (the 1 kHz loop)."""
    i = bisect.bisect_right(xp, x) - 1
    last = len(xp) - 2
    i = 0 if i < 0 else last if i > last else i
    return fp[i] + (fp[i + 1] - fp[i]) * (x - xp[i]) / (xp[i + 1] - xp[i])


def _pwl_function(xp: tuple[float, ...], fp: tuple[float, ...]) -> Callable[[float], float]:
    """:func:`_pwl_scalar` through (xp, fp) as a function of one number, its constants
    worked out once: a two-point table (every linear calibration) needs no search."""
    if len(xp) == 2:
        x0, f0 = xp[0], fp[0]
        df, dx = fp[1] - fp[0], xp[1] - xp[0]
        return lambda x: f0 + df * (x - x0) / dx
    return functools.partial(_pwl_scalar, xp, fp)


def _pwl(x: ArrayLike, xp: Array, fp: Array) -> Array | float:
    """Piecewise-linear through (xp, fp), xp increasing, end segments extended."""
    xa = np.asarray(x, dtype=np.float64)
    y = np.interp(xa, xp, fp)
    s0 = (fp[1] - fp[0]) / (xp[1] - xp[0])
    s1 = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    y = np.where(xa < xp[0], fp[0] + s0 * (xa - xp[0]), y)
    y = np.where(xa > xp[-1], fp[-1] + s1 * (xa - xp[-1]), y)
    return float(y) if y.ndim == 0 else y


@dataclass(frozen=True)
class ChannelCalibration:
    """The calibration of one analog signal: a piecewise-linear volts <-> units map.

    A linear calibration is the two-point table through the ends of ``signal_V``.

    Parameters
    ----------
    name
        Signal name (a key of :data:`hydro_daq.signals.SIGNALS`).
    unit
        Engineering unit; must be the signal's unit.
    range
        Engineering range ``(lo, hi)`` the map must cover [unit].
    signal_V
        Electrical span ``(lo, hi)`` of the transducer output or drive input [V].
    volts, values
        Table points: volts strictly increasing [V], values strictly monotonic [unit],
        at least two.
    kind
        ``"linear"`` or ``"table"`` (how the file gave it; both convert the same way).
    note
        Free text kept with the calibration.
    card_range_V
        Range of the card channel [V]; ``signal_V`` must lie inside it.

    Raises
    ------
    CalibrationError
        On any violation, naming the channel and the key.
    """

    name: str
    unit: str
    range: tuple[float, float]
    signal_V: tuple[float, float]
    volts: tuple[float, ...]
    values: tuple[float, ...]
    kind: str = "table"
    note: str = ""
    card_range_V: tuple[float, float] = CARD_RANGE_V

    def __post_init__(self) -> None:
        where = f"channels.{self.name}"
        sig = SIGNALS.get(self.name)
        if sig is None or sig.kind not in (AI, AO):
            allowed = ", ".join(n for n, s in SIGNALS.items() if s.kind in (AI, AO))
            raise CalibrationError(f"unknown channel {where} (allowed: {allowed})")
        if self.unit != sig.unit:
            raise CalibrationError(f"{where}.unit = {self.unit!r} is not allowed "
                                   f"(allowed: {sig.unit!r})")
        if self.kind not in ("linear", "table"):
            raise CalibrationError(f"{where}: kind = {self.kind!r} (allowed: linear, table)")
        for key in ("range", "signal_V", "card_range_V"):
            pair = _pair(getattr(self, key), f"{where}.{key}")
            object.__setattr__(self, key, pair)
        volts = _numbers(self.volts, f"{where}.table.volts")
        values = _numbers(self.values, f"{where}.table.values")
        if len(volts) != len(values) or len(volts) < 2:
            raise CalibrationError(f"{where}.table: {len(volts)} volts and {len(values)} "
                                   f"values (allowed: the same number, at least 2)")
        object.__setattr__(self, "volts", volts)
        object.__setattr__(self, "values", values)
        dv = np.diff(volts)
        if not np.all(dv > 0):
            i = int(np.argmin(dv > 0))
            raise CalibrationError(
                f"{where}.table.volts is not strictly increasing at index {i + 1} "
                f"({volts[i]!r} -> {volts[i + 1]!r}) (allowed: strictly increasing)")
        du = np.diff(values)
        if not (np.all(du > 0) or np.all(du < 0)):
            raise CalibrationError(
                f"{where}.table.values {list(values)!r} is not monotonic "
                f"(allowed: strictly increasing or strictly decreasing)")
        c_lo, c_hi = self.card_range_V
        s_lo, s_hi = self.signal_V
        if s_lo < c_lo - _RANGE_TOLERANCE_V or s_hi > c_hi + _RANGE_TOLERANCE_V:
            raise CalibrationError(f"{where}.signal_V = [{s_lo:g}, {s_hi:g}] V is out of range "
                                   f"(allowed: within the card range [{c_lo:g}, {c_hi:g}] V)")
        r_lo, r_hi = self.range
        if self.kind == "table" and (min(values) > r_lo or max(values) < r_hi):
            raise CalibrationError(
                f"{where}.table.values span [{min(values):g}, {max(values):g}] {self.unit} "
                f"does not cover range = [{r_lo:g}, {r_hi:g}] {self.unit} "
                f"(allowed: a table that covers the range)")
        v_ends = np.asarray(self.to_volts(np.array(self.range)))
        tol = 1e-6 * max(1.0, s_hi - s_lo)
        if np.min(v_ends) < s_lo - tol or np.max(v_ends) > s_hi + tol:
            raise CalibrationError(
                f"{where}: range = [{r_lo:g}, {r_hi:g}] {self.unit} maps to "
                f"[{np.min(v_ends):g}, {np.max(v_ends):g}] V, out of range "
                f"(allowed: within signal_V = [{s_lo:g}, {s_hi:g}] V)")

    # ------------------------------------------------------------------ construction
    @classmethod
    def linear(cls, name: str, unit: str, *, gain: float, offset: float = 0.0,
               range: tuple[float, float], signal_V: tuple[float, float],
               note: str = "", card_range_V: tuple[float, float] = CARD_RANGE_V
               ) -> ChannelCalibration:
        """A straight line ``unit = gain * V + offset`` over ``signal_V``."""
        where = f"channels.{name}.linear"
        gain = _number(gain, f"{where}.gain")
        offset = _number(offset, f"{where}.offset")
        if gain == 0.0:
            raise CalibrationError(f"{where}.gain = 0.0 is not allowed (allowed: non-zero)")
        lo, hi = _pair(signal_V, f"channels.{name}.signal_V")
        return cls(name=name, unit=unit, range=range, signal_V=(lo, hi), volts=(lo, hi),
                   values=(gain * lo + offset, gain * hi + offset), kind="linear",
                   note=note, card_range_V=card_range_V)

    # ------------------------------------------------------------------ properties
    @property
    def key(self) -> str:
        """Engineering-unit key (``pressure_a_MPa``)."""
        return SIGNALS[self.name].key

    @property
    def max_slope(self) -> float:
        """Largest ``|d unit / d V|`` of the map [unit/V] (bounds the quantisation error)."""
        return float(np.max(np.abs(np.diff(self.values) / np.diff(self.volts))))

    @property
    def gain(self) -> float:
        """Slope of a linear calibration [unit/V] (of the first segment for a table)."""
        return (self.values[1] - self.values[0]) / (self.volts[1] - self.volts[0])

    @property
    def offset(self) -> float:
        """Value at 0 V of a linear calibration [unit] (first segment for a table)."""
        return self.values[0] - self.gain * self.volts[0]

    # ------------------------------------------------------------------ conversions
    @functools.cached_property
    def units_of(self) -> Callable[[float], float]:
        """:meth:`to_units` of one float [V] -> [unit] (a function made once: the 1 kHz loop)."""
        return _pwl_function(self.volts, self.values)

    @functools.cached_property
    def volts_of(self) -> Callable[[float], float]:
        """:meth:`to_volts` of one float [unit] -> [V] (a function made once: the 1 kHz loop)."""
        return _pwl_function(*self._inverse)

    @property
    def _inverse(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The table of :meth:`to_volts`: values increasing, their volts."""
        xp, fp = self.values, self.volts
        if xp[0] > xp[-1]:
            xp, fp = xp[::-1], fp[::-1]
        return xp, fp

    def to_units(self, volts: ArrayLike) -> Array | float:
        """Engineering value(s) of voltage(s) [V] -> [unit], any shape."""
        if isinstance(volts, (float, int)) and not isinstance(volts, bool):
            return self.units_of(float(volts))
        return _pwl(volts, np.asarray(self.volts), np.asarray(self.values))

    def to_volts(self, value: ArrayLike) -> Array | float:
        """Voltage(s) of engineering value(s) [unit] -> [V], any shape."""
        if isinstance(value, (float, int)) and not isinstance(value, bool):
            return self.volts_of(float(value))
        xp, fp = self._inverse
        return _pwl(value, np.asarray(xp), np.asarray(fp))


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise CalibrationError(f"{where} = {value!r} is not a number (allowed: a finite number)")
    number = float(value)
    if not math.isfinite(number):
        raise CalibrationError(f"{where} = {number!r} is not finite (allowed: a finite number)")
    return number


def _numbers(values: Any, where: str) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise CalibrationError(f"{where} = {values!r} is not a list of numbers")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(values))


def _pair(values: Any, where: str) -> tuple[float, float]:
    nums = _numbers(values, where)
    if len(nums) != 2 or not nums[0] < nums[1]:
        raise CalibrationError(f"{where} = {list(nums)!r} is not allowed "
                               f"(allowed: [lo, hi] with lo < hi)")
    return nums[0], nums[1]


# --------------------------------------------------------------------------- the rig
@dataclass(frozen=True)
class RigCalibration:
    """The calibrations of all analog signals of a rig.

    Attributes
    ----------
    channels : Mapping[str, ChannelCalibration]
        By signal name.
    source : str
        Where it was loaded from (for messages).
    """

    channels: Mapping[str, ChannelCalibration]
    source: str = "calibration"

    def __getitem__(self, name: str) -> ChannelCalibration:
        try:
            return self.channels[name]
        except KeyError:
            raise CalibrationError(f"{self.source}: no calibration for channel {name!r} "
                                   f"(calibrated: {', '.join(self.channels)})") from None

    def __contains__(self, name: object) -> bool:
        return name in self.channels

    def require(self, names: Iterable[str]) -> None:
        """Raise :class:`CalibrationError` naming the first of ``names`` without calibration."""
        for name in names:
            self[name]

    def to_units(self, volts: Mapping[str, ArrayLike]) -> dict[str, Any]:
        """Engineering values keyed ``<signal>_<unit>`` of volts keyed by signal name."""
        return {self[name].key: self[name].to_units(v) for name, v in volts.items()}

    def to_volts(self, units: Mapping[str, ArrayLike]) -> dict[str, Any]:
        """Volts keyed by signal name of engineering values keyed ``<signal>_<unit>``."""
        out: dict[str, Any] = {}
        for key, value in units.items():
            name = signal_of_key(key)
            if name is None:
                raise CalibrationError(f"unknown engineering key {key!r} (allowed: "
                                       f"{', '.join(c.key for c in self.channels.values())})")
            out[name] = self[name].to_volts(value)
        return out

    def with_drive_scale(self, rpm_per_V: float) -> RigCalibration:
        """A copy with the servo drive speed commands at ``rpm_per_V`` (``0 V = 0 rpm``).

        The commands' range becomes what the drive input span ``signal_V`` commands.

        ``pump_circuit.drive_command_rpm_per_V`` of :class:`~hydro_plant.params.RigParams`
        is the one source of this scale; :func:`default_calibration` applies it.
        """
        rpm_per_V = _number(rpm_per_V, "drive_command_rpm_per_V")
        gain = rpm_to_rev_s(rpm_per_V)  # [rev/s per V]
        channels = dict(self.channels)
        for name in ("pump1_speed_command", "pump2_speed_command", "supply_speed_command"):
            if name in channels:
                old = channels[name]
                ends = sorted((gain * old.signal_V[0], gain * old.signal_V[1]))
                channels[name] = ChannelCalibration.linear(
                    name, old.unit, gain=gain, offset=0.0, range=(ends[0], ends[1]),
                    signal_V=old.signal_V, note=old.note, card_range_V=old.card_range_V)
        return RigCalibration(channels=channels, source=self.source)


def calibration_from_dict(data: Any, *, source: str = "calibration",
                          card_range_V: tuple[float, float] = CARD_RANGE_V) -> RigCalibration:
    """Build a :class:`RigCalibration` from the YAML schema of the module docstring.

    Raises
    ------
    CalibrationError
        For a malformed document, an unknown key (named), a non-number, a table that is
        not monotonic or does not cover its range.
    """
    if not isinstance(data, dict):
        raise CalibrationError(f"{source}: expected a mapping with keys version, channels, "
                               f"got {type(data).__name__}")
    for key in data:
        if key not in ("version", "channels"):
            raise CalibrationError(f"{source}: unknown key {key!r} (allowed: version, channels)")
    if data.get("version", 1) != 1:
        raise CalibrationError(f"{source}: version = {data.get('version')!r} (allowed: 1)")
    channels_in = data.get("channels")
    if not isinstance(channels_in, dict) or not channels_in:
        raise CalibrationError(f"{source}: 'channels' must be a non-empty mapping of signals")
    channels: dict[str, ChannelCalibration] = {}
    for name, entry in channels_in.items():
        try:
            channels[str(name)] = _channel_from_dict(str(name), entry, card_range_V)
        except CalibrationError as err:
            raise CalibrationError(f"{source}: {err}") from None
    return RigCalibration(channels=channels, source=source)


def _channel_from_dict(name: str, entry: Any, card_range_V: tuple[float, float]
                       ) -> ChannelCalibration:
    where = f"channels.{name}"
    sig = SIGNALS.get(name)
    if sig is None or sig.kind not in (AI, AO):
        allowed = ", ".join(n for n, s in SIGNALS.items() if s.kind in (AI, AO))
        raise CalibrationError(f"unknown channel {where} (allowed: {allowed})")
    if not isinstance(entry, dict):
        raise CalibrationError(f"{where} must be a mapping (keys: {', '.join(_CHANNEL_KEYS)})")
    for key in entry:
        if key not in _CHANNEL_KEYS:
            raise CalibrationError(f"unknown key {where}.{key} "
                                   f"(allowed: {', '.join(_CHANNEL_KEYS)})")
    for key in ("unit", "range", "signal_V"):
        if key not in entry:
            raise CalibrationError(f"{where}.{key} is missing (required: unit, range, signal_V)")
    has_lin, has_tab = "linear" in entry, "table" in entry
    if has_lin == has_tab:
        raise CalibrationError(f"{where}: give exactly one of 'linear' and 'table'")
    common = dict(name=name, unit=entry["unit"], range=entry["range"],
                  signal_V=entry["signal_V"], note=str(entry.get("note", "")),
                  card_range_V=card_range_V)
    if has_tab:
        tab = entry["table"]
        if not isinstance(tab, dict):
            raise CalibrationError(f"{where}.table must be a mapping with keys volts, values")
        for key in tab:
            if key not in ("volts", "values"):
                raise CalibrationError(f"unknown key {where}.table.{key} (allowed: volts, values)")
        if "volts" not in tab or "values" not in tab:
            raise CalibrationError(f"{where}.table needs both 'volts' and 'values'")
        return ChannelCalibration(volts=tab["volts"], values=tab["values"], kind="table",
                                  **common)
    lin = entry["linear"]
    if not isinstance(lin, dict):
        raise CalibrationError(f"{where}.linear must be a mapping ({{gain, offset}} or {{points}})")
    for key in lin:
        if key not in ("gain", "offset", "points"):
            raise CalibrationError(f"unknown key {where}.linear.{key} "
                                   f"(allowed: gain, offset, points)")
    if "points" in lin:
        if "gain" in lin or "offset" in lin:
            raise CalibrationError(f"{where}.linear: give either points or gain/offset")
        pts = lin["points"]
        if not isinstance(pts, list) or len(pts) != 2 or not all(
                isinstance(p, list) and len(p) == 2 for p in pts):
            raise CalibrationError(f"{where}.linear.points = {pts!r} (allowed: "
                                   f"[[V0, value0], [V1, value1]])")
        (v0, u0), (v1, u1) = pts
        v0 = _number(v0, f"{where}.linear.points[0][0]")
        v1 = _number(v1, f"{where}.linear.points[1][0]")
        u0 = _number(u0, f"{where}.linear.points[0][1]")
        u1 = _number(u1, f"{where}.linear.points[1][1]")
        if v0 == v1:
            raise CalibrationError(f"{where}.linear.points have the same volts {v0!r} "
                                   f"(allowed: two different voltages)")
        gain = (u1 - u0) / (v1 - v0)
        offset = u0 - gain * v0
    else:
        if "gain" not in lin:
            raise CalibrationError(f"{where}.linear.gain is missing")
        gain = lin["gain"]
        offset = lin.get("offset", 0.0)
    return ChannelCalibration.linear(gain=gain, offset=offset, **common)


def calibration_to_dict(calibration: RigCalibration) -> dict[str, Any]:
    """The calibration in the YAML schema (:func:`calibration_from_dict` reads it back)."""
    channels: dict[str, Any] = {}
    for name, c in calibration.channels.items():
        entry: dict[str, Any] = {"unit": c.unit, "range": list(c.range),
                                 "signal_V": list(c.signal_V)}
        if c.kind == "linear":
            entry["linear"] = {"gain": c.gain, "offset": c.offset}
        else:
            entry["table"] = {"volts": list(c.volts), "values": list(c.values)}
        if c.note:
            entry["note"] = c.note
        channels[name] = entry
    return {"version": 1, "channels": channels}


def load_calibration(path: str | Path | None = None) -> RigCalibration:
    """Load a calibration YAML file (``None``: the shipped thesis-rig calibration)."""
    if path is None or str(path) == "":
        data, source = read_shipped_yaml(DEFAULT_CALIBRATION_FILE, CalibrationError)
    else:
        data, source = read_yaml(path, CalibrationError)
    return calibration_from_dict(data, source=source)


def default_calibration(params: RigParams | None = None) -> RigCalibration:
    """The shipped thesis-rig calibration, with the drive command scale of ``params``.

    Parameters
    ----------
    params
        Rig parameters; ``pump_circuit.drive_command_rpm_per_V`` sets the speed command
        channels (defaults when ``None``).
    """
    params = params or RigParams()
    return load_calibration(None).with_drive_scale(params.pump_circuit.drive_command_rpm_per_V)
