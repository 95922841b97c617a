"""A voltage-level simulation of the rig behind the card: plant, transducers, drives, watchdog.

:class:`SimBackend` puts the nonlinear plant (:class:`hydro_plant.plant.Plant`) behind
models of what the card would see and drive:

* **transducers** (:class:`Transducer`): the true value, with a gain error, an offset
  and seeded Gaussian noise in engineering units, through the nominal characteristic
  of the channel's calibration to volts, saturated at the transducer's output span
  (0-10 V, +-10 V). Pressure transmitters are 4-20 mA loops (saturating at 3.8 and
  20.5 mA) converted to 0-10 V by the WAS4, so a broken wire (0 mA) reads -2.5 V;
* **the card**: inputs clipped to the channel range and quantised to 12 bits;
* **the drives** behind the analog outputs: servo drive speed = volts times the drive
  scale (``pump_circuit.drive_command_rpm_per_V``), 0 while the drive enable is off;
  the valve spool follows its command volts while the valve driver is enabled, and is
  centred otherwise; in the valve circuit the supply pumps follow ``supply_speed_command``;
* **the hardware watchdog**: if ``pet_watchdog()`` is not called for longer than
  ``watchdog.timeout_s`` of sample time, the enables drop and stay off until
  :meth:`SimBackend.clear_watchdog_expiration`.

``read()`` advances the rig by one sample with the outputs last written (the first
read returns the state at ``open()``); it never sleeps: pacing is the caller's. Faults
for tests: :meth:`SimBackend.inject_fault` (``broken_wire``, ``stuck``, ``offset``),
:meth:`SimBackend.set_pressure` (over-pressure) and :meth:`SimBackend.fail_reads` (the
card's read timing out or overrunning, as NI-DAQmx's -200284 / -200279).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from hydro_daq.backends.base import DaqBackend, Sample
from hydro_daq.calibration import (
    ChannelCalibration,
    RigCalibration,
    default_calibration,
    loop_current_to_volts,
    quantiser,
)
from hydro_daq.channels import ChannelMap
from hydro_daq.errors import DaqError, overrun_error, read_timeout_error
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant

__all__ = ["Transducer", "SimBackend", "FAULTS", "READ_FAULTS", "default_transducers"]

#: Fault kinds of :meth:`SimBackend.inject_fault`.
FAULTS = ("broken_wire", "stuck", "offset")
#: Fault kinds of :meth:`SimBackend.fail_reads`.
READ_FAULTS = ("read_timeout", "overrun")

_PRESSURES = ("pressure_a", "pressure_b", "pressure_s")
# Which entry of the plant state each input measures, per circuit (hydro_plant.model rows).
_STATE_INDEX = {
    "pump": {"position": 0, "pressure_a": 2, "pressure_b": 3, "pressure_s": 4,
             "pump1_speed": 5, "pump2_speed": 6},
    "valve": {"position": 0, "pressure_a": 2, "pressure_b": 3, "pressure_s": 4,
              "spool_position": 5},
}


@dataclass(frozen=True)
class Transducer:
    """A transducer and its signal path up to the card's terminal.

    Parameters
    ----------
    calibration
        Nominal characteristic of the channel (value -> volts); the transducer follows
        it exactly when ``gain == 1`` and ``offset == 0``.
    current_loop
        4-20 mA transmitter + current-to-voltage converter onto ``signal_V``.
    gain, offset
        Measured = ``gain * true + offset`` [unit] before the characteristic.
    noise_std
        Standard deviation of additive Gaussian noise [unit].
    loop_mA
        Current at the ends of the calibration's ``signal_V`` [mA].
    saturation_mA
        Current loop: the transmitter's output limits [mA].
    saturation_V
        Voltage output limits [V]; default ``signal_V`` of the calibration.
    open_circuit_V
        Voltage output: what the card reads with the signal wire broken [V].
    """

    calibration: ChannelCalibration
    current_loop: bool = False
    gain: float = 1.0
    offset: float = 0.0
    noise_std: float = 0.0
    loop_mA: tuple[float, float] = (4.0, 20.0)
    saturation_mA: tuple[float, float] = (3.8, 20.5)
    saturation_V: tuple[float, float] | None = None
    open_circuit_V: float = 0.0
    _volts: Callable[[float, float], float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        name = self.calibration.name
        for key in ("gain", "offset", "noise_std", "open_circuit_V"):
            if not math.isfinite(getattr(self, key)):
                raise ParameterError(f"transducer {name}: {key} = {getattr(self, key)!r} "
                                     f"is not finite (allowed: a finite number)")
        if self.noise_std < 0:
            raise ParameterError(f"transducer {name}: noise_std = {self.noise_std!r} is out "
                                 f"of range (allowed: >= 0)")
        object.__setattr__(self, "_volts", self._volts_function())

    def volts(self, true_value: float, noise: float = 0.0) -> float:
        """Terminal voltage for a true value [unit] and a noise draw (standard normal)."""
        return self._volts(true_value, noise)

    def _volts_function(self) -> Callable[[float, float], float]:
        """:meth:`volts`, its constants worked out once (every input, every sample)."""
        gain, offset, noise_std = self.gain, self.offset, self.noise_std
        cal = self.calibration
        volts_of, to_volts = cal.volts_of, cal.to_volts
        signal_V = s_lo, s_hi = cal.signal_V
        if self.current_loop:
            loop_mA = i_lo, i_hi = self.loop_mA
            sat_lo, sat_hi = self.saturation_mA

            def loop_volts(true_value: float, noise: float) -> float:
                measured = gain * true_value + offset + noise_std * noise
                v = volts_of(measured) if type(measured) is float else float(to_volts(measured))
                current = i_lo + (v - s_lo) * (i_hi - i_lo) / (s_hi - s_lo)
                current = min(max(current, sat_lo), sat_hi)
                return float(loop_current_to_volts(current, loop_mA=loop_mA, out_V=signal_V))

            return loop_volts
        lo, hi = self.saturation_V or (s_lo, s_hi)

        def volts(true_value: float, noise: float) -> float:
            measured = gain * true_value + offset + noise_std * noise
            v = volts_of(measured) if type(measured) is float else float(to_volts(measured))
            return min(max(v, lo), hi)

        return volts

    def loop_volts(self, current_mA: float) -> float:
        """Converter output for a loop current [mA] -> [V]."""
        return float(loop_current_to_volts(current_mA, loop_mA=self.loop_mA,
                                           out_V=self.calibration.signal_V))

    def broken_wire_volts(self) -> float:
        """What the card reads with the signal wire broken [V] (0 mA in a current loop)."""
        return self.loop_volts(0.0) if self.current_loop else self.open_circuit_V


def default_transducers(channel_map: ChannelMap, calibration: RigCalibration,
                        params: RigParams, *, noise: bool = True) -> dict[str, Transducer]:
    """Ideal-gain transducers for every input of the map, pressures as 4-20 mA loops.

    Noise standard deviations are those of ``params.sensors`` (Eq. (4.114) for position
    and pressures, ``speed_noise_variance_rps2`` for the speed feedback); the spool
    position feedback is noise-free.
    """
    s = params.sensors
    std = {
        "position": math.sqrt(s.position_noise_variance_mm2),
        "pressure_a": math.sqrt(s.pressure_a_noise_variance_MPa2),
        "pressure_b": math.sqrt(s.pressure_b_noise_variance_MPa2),
        "pressure_s": math.sqrt(s.supply_pressure_noise_variance_MPa2),
        "pump1_speed": math.sqrt(s.speed_noise_variance_rps2),
        "pump2_speed": math.sqrt(s.speed_noise_variance_rps2),
    }
    return {name: Transducer(calibration[name], current_loop=name in _PRESSURES,
                             noise_std=std.get(name, 0.0) if noise else 0.0)
            for name in channel_map.input_names}


class SimBackend(DaqBackend):
    """The rig simulated at the card's terminals (see the module docstring).

    Parameters
    ----------
    channel_map
        Which signals exist (the circuit of the map selects the plant's mode).
    calibration
        Nominal characteristics of the transducers; default :func:`default_calibration`.
    params
        Rig parameters of the plant and of the drive scale.
    seed
        Seed of the noise generator.
    noise
        ``False``: noise-free transducers (quantisation remains).
    transducers
        Replace some of the default transducers, by signal name.
    position, p_sum
        Initial position [mm] and pump circuit pressure sum [MPa] (see ``Plant``).

    Attributes
    ----------
    plant : hydro_plant.plant.Plant
        The simulated drive; its ``state`` is the truth.
    enabled : bool
        Whether the drives / valve driver see their enable.
    watchdog_expired : bool
    """

    def __init__(self, channel_map: ChannelMap, calibration: RigCalibration | None = None,
                 params: RigParams | None = None, *, seed: int = 0, noise: bool = True,
                 transducers: Mapping[str, Transducer] | None = None,
                 position: float | None = None, p_sum: float = 12.0) -> None:
        super().__init__(channel_map)
        self.params = params or RigParams()
        self.calibration = calibration or default_calibration(self.params)
        self.calibration.require(channel_map.input_names)
        for name in channel_map.input_names:
            if name not in _STATE_INDEX[channel_map.circuit]:
                raise ParameterError(f"{channel_map.source}: input {name!r} has no simulated "
                                     f"quantity in the {channel_map.circuit} circuit (allowed: "
                                     f"{', '.join(_STATE_INDEX[channel_map.circuit])})")
        self.transducers = default_transducers(channel_map, self.calibration, self.params,
                                               noise=noise)
        for name, tr in (transducers or {}).items():
            if name not in self.transducers:
                raise ParameterError(f"transducer for {name!r}: no such input "
                                     f"(inputs: {', '.join(channel_map.input_names)})")
            self.transducers[name] = tr
        self._seed = seed
        self._position = position
        self._p_sum = float(p_sum)
        card_lo, card_hi = channel_map.card.range_V
        index = _STATE_INDEX[channel_map.circuit]
        # per input, in sample order: its plant state row and its clip range (the channel's
        # range within the card's) [V]
        self._inputs = tuple((c.name, index[c.name], max(c.range_V[0], card_lo),
                              min(c.range_V[1], card_hi)) for c in channel_map.inputs)
        self._plan: tuple[tuple[str, int, float, float, Transducer,
                                Callable[[float, float], float]], ...] = ()
        self._quantise = quantiser(bits=channel_map.card.bits, range_V=channel_map.card.range_V)
        self._dt = 1.0 / channel_map.timing.sample_rate_Hz
        self._watchdog_samples = channel_map.watchdog.timeout_s / self._dt + 1e-9
        self._lines = frozenset(d.name for d in channel_map.digital)
        self._period_ns = channel_map.timing.period_ns
        self._drive_scale = self.params.pump_circuit.drive_command_rev_s_per_V
        self._faults: dict[str, tuple[str, float]] = {}
        self._last_volts: dict[str, float] = {}  # the last reading of each input [V]
        self._read_fault = ""  # "": reads work; else a kind of READ_FAULTS
        self._held_pressure: dict[int, float] = {}
        self._reset_state()

    def _reset_state(self) -> None:
        self.plant = Plant(self.params, self.channel_map.circuit, dt=self._dt,
                           p_sum=self._p_sum, position=self._position)
        self._rng = np.random.default_rng(self._seed)
        # the measurement of a run: each input with its transducer and that one's volts
        # (Transducer's own function unless a subclass has its own volts)
        self._plan = tuple((*inp, tr, tr._volts if type(tr).volts is Transducer.volts else tr.volts)
                           for inp in self._inputs for tr in (self.transducers[inp[0]],))
        self._outputs = dict(self.channel_map.safe_volts)
        self.enabled = False
        self.watchdog_expired = False
        self._heartbeat = False
        self._index = -1
        self._last_pet_index = 0

    # ------------------------------------------------------------------ interface
    def open(self) -> None:
        """Start from the initial plant state; outputs safe, enables off, watchdog petted."""
        self._reset_state()
        self._open = True

    def read(self) -> Sample:
        """Advance one sample with the last outputs (not for the first read) and measure it.

        Raises
        ------
        DaqError
            ``"timeout"`` or ``"overrun"`` while :meth:`fail_reads` says so (the safe
            values written first, the rig not advanced), as the nidaqmx backend.
        """
        if not self._open:
            self._require_open("read")
        if self._read_fault:
            self.write_safe()
            if self._read_fault == "overrun":
                raise overrun_error("read")
            raise read_timeout_error("read", self.channel_map.timing.read_timeout_s)
        if self._index >= 0:
            self._step_plant()
        self._index += 1
        if self._index - self._last_pet_index > self._watchdog_samples:
            self.watchdog_expired = True
            self.enabled = False
        return Sample(index=self._index, time_ns=self._index * self._period_ns,
                      volts=self._measure())

    def write(self, outputs: Mapping[str, float]) -> None:
        """Set the analog outputs [V] (held until the next write)."""
        self._require_open("write")
        values = self._output_volts(outputs)
        self._outputs = dict(zip(self.channel_map.output_names, values, strict=True))

    def write_safe(self) -> None:
        """Outputs to their safe values, enables off."""
        self._outputs = dict(self.channel_map.safe_volts)
        self.enabled = False

    def set_enable(self, enabled: bool) -> None:
        """Enable lines on/off; refused (enables stay off) after a watchdog expiry."""
        self._require_open("set_enable")
        if enabled and self.watchdog_expired:
            self.enabled = False
            raise DaqError("set_enable(True) refused: the hardware watchdog expired "
                           "(clear_watchdog_expiration() first)", code="watchdog")
        self.enabled = bool(enabled)

    def pet_watchdog(self) -> None:
        """Reset the watchdog timer at the current sample and toggle the heartbeat."""
        self._require_open("pet_watchdog")
        self._last_pet_index = max(self._index, 0)
        self._heartbeat = not self._heartbeat

    def clear_watchdog_expiration(self) -> None:
        """Unlock the enables after an expiry (they stay off until ``set_enable(True)``)."""
        self.watchdog_expired = False
        self._last_pet_index = max(self._index, 0)

    def close(self) -> None:
        """Safe values, then closed."""
        self.write_safe()
        self._open = False

    # ------------------------------------------------------------------ faults
    def inject_fault(self, channel: str, kind: str, value: float = 0.0) -> None:
        """Make an input misbehave until :meth:`clear_faults`.

        Parameters
        ----------
        channel
            Input signal name.
        kind
            ``"broken_wire"`` (current loop at 0 mA, about -2.5 V; a voltage output reads
            its ``open_circuit_V``), ``"stuck"`` (reads ``value`` [V]; NaN: its last
            reading, frozen) or ``"offset"`` (adds ``value`` [unit] to the measured value).
        """
        if channel not in self.transducers:
            raise ParameterError(f"fault on {channel!r}: no such input "
                                 f"(inputs: {', '.join(self.transducers)})")
        if kind not in FAULTS:
            raise ParameterError(f"fault kind {kind!r} is not allowed "
                                 f"(allowed: {', '.join(FAULTS)})")
        if kind == "stuck" and math.isnan(value):
            value = self._last_volts.get(channel, math.nan)  # NaN still: the next reading
        elif not math.isfinite(value):
            raise ParameterError(f"fault value {value!r} is not finite")
        self._faults[channel] = (kind, float(value))

    def fail_reads(self, kind: str) -> None:
        """Make every :meth:`read` fail from now on until :meth:`clear_faults`.

        Parameters
        ----------
        kind
            ``"read_timeout"`` (no sample within the map's ``read_timeout_s``: the
            sample clock or the card stopped) or ``"overrun"`` (the input buffer
            overwrote unread samples: the loop fell a whole buffer behind).
        """
        if kind not in READ_FAULTS:
            raise ParameterError(f"read fault {kind!r} is not allowed "
                                 f"(allowed: {', '.join(READ_FAULTS)})")
        self._read_fault = kind

    def clear_faults(self, channel: str | None = None) -> None:
        """Remove the faults of one input (or of all: also held pressures and read faults)."""
        if channel is None:
            self._faults.clear()
            self._held_pressure.clear()
            self._read_fault = ""
        else:
            self._faults.pop(channel, None)

    def set_pressure(self, chamber: str, pressure_MPa: float, *, hold: bool = False) -> None:
        """Set a pressure of the plant state (``"a"``, ``"b"`` or ``"s"``) [MPa].

        With ``hold`` the pressure is imposed again after every step (a blocked line
        or an external load), until :meth:`clear_faults` is called without a channel.
        """
        index = {"a": 2, "b": 3, "s": 4}.get(chamber)
        if index is None:
            raise ParameterError(f"chamber {chamber!r} is not allowed (allowed: a, b, s)")
        if not math.isfinite(pressure_MPa):
            raise ParameterError(f"pressure {pressure_MPa!r} MPa is not finite")
        state = self.plant.state.copy()
        state[index] = pressure_MPa
        self.plant.set_state(state)
        if hold:
            self._held_pressure[index] = float(pressure_MPa)

    # ------------------------------------------------------------------ internals
    @property
    def outputs(self) -> dict[str, float]:
        """The analog output voltages currently held [V]."""
        return dict(self._outputs)

    @property
    def heartbeat_level(self) -> bool:
        """Current level of the heartbeat line."""
        return self._heartbeat

    def _drive_volts(self, name: str) -> float:
        return min(max(self._outputs.get(name, 0.0), -10.0), 10.0)

    def _enable_of(self, line: str) -> bool:
        return self.enabled if line in self._lines else True

    def _step_plant(self) -> None:
        if self.channel_map.circuit == "pump":
            on = self.enabled and self._enable_of("drive_enable")
            n1 = self._drive_volts("pump1_speed_command") * self._drive_scale if on else 0.0
            n2 = self._drive_volts("pump2_speed_command") * self._drive_scale if on else 0.0
            self.plant.step((n1, n2))
        else:
            valve_on = self.enabled and self._enable_of("valve_enable")
            drives_on = self.enabled and self._enable_of("drive_enable")
            if "supply_speed_command" in self._outputs:
                n = self._drive_volts("supply_speed_command") * self._drive_scale
                self.plant.set_supply_speed(n if drives_on else 0.0)
            self.plant.step((self._drive_volts("spool_command") if valve_on else 0.0,))
        if self._held_pressure:
            state = self.plant.state.copy()
            for i, p in self._held_pressure.items():
                state[i] = p
            self.plant.set_state(state)

    def _measure(self) -> dict[str, float]:
        state = self.plant.state.tolist()
        noise = self._rng.standard_normal(len(self._plan)).tolist()
        faults, quantise = self._faults, self._quantise
        out: dict[str, float] = {}
        for (name, i, lo, hi, tr, volts), z in zip(self._plan, noise, strict=True):
            fault = faults.get(name) if faults else None
            if fault is None:
                v = volts(state[i], z)
            else:
                kind, value = fault
                if kind == "offset":
                    v = replace(tr, offset=tr.offset + value).volts(state[i], z)
                elif kind == "broken_wire":
                    v = tr.broken_wire_volts()
                elif kind == "stuck" and math.isfinite(value):
                    v = value
                else:  # stuck, frozen from this reading on
                    v = volts(state[i], z)
            v = min(max(v, lo), hi)
            out[name] = quantise(v)
            if fault is not None and fault[0] == "stuck" and not math.isfinite(fault[1]):
                faults[name] = ("stuck", out[name])
        self._last_volts = out
        return out
