"""Control laws of both drives: what the controller does every sample.

Pump drive (4.3, 3.2.1): the position loop's state feedback gives pump 2's dynamic
speed ``n2 = -K [x - x_ref, x_dot, p_L]``, pump 1 follows with ``n1 = (gamma - 1) n2``
(3.4); the open-loop pressure loop adds the offset speeds of (3.32) and (3.36), which
are ``n2o = Psi p_sum`` and ``n1o = beta n2o`` (3.37)-(3.39) when the static load is
zero. ``p_L`` is the *dynamic* load pressure, ``gamma p_A - p_B`` less the static
load pressure ``m g / A_B`` (3.25) that the weight of a vertical load needs.

Valve drive (4.4): ``u_k = -K_ext e`` when ``u_{k-1} >= 0``, ``-K_ret e`` otherwise
(4.69). An optional dead band (the remedy 5.3 suggests for the chattering around zero
of Figure 5-13) adds hysteresis to that switch (the gain set changes only when the
previous command leaves ``+-dead_band``) and holds commands inside it at 0 V.

Actuator limits saturate (pump speeds at the smaller of the pumps' maximum and the
servo drives' +-10 V command span, keeping n1 = (gamma-1) n2 so the pressure loop is not
upset; the spool command at +-10 V) and are counted.

Open loop: the reference is a drive voltage — the servo drive's speed command for
pump 2 (pump 1 follows by (3.4), the offsets still pressurise), or the spool command.

A position reference outside the stroke (less ``reference_margin`` at each end) is held
at the nearest limit and counted: the law never asks for the end stops.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hydro_controller.design import (
    DEFAULT_SPOOL_POSITION,
    DEFAULT_SUPPLY_PRESSURE,
    design_pump,
    design_valve,
)
from hydro_msgs_py.units import rpm_to_rev_s
from hydro_plant.errors import ParameterError
from hydro_plant.linear import pump_offset_speeds
from hydro_plant.params import RigParams

__all__ = ["PumpLaw", "ValveLaw", "LawConfig", "LawStatus", "make_law", "pump_law_step",
           "valve_law_step", "clamp_reference"]

Array = NDArray[np.float64]
LAWS = ("state_feedback", "proportional", "open_loop")
DRIVE_SPAN_V = 10.0  # servo drive analog speed command range +-10 V
DESIGNS = ("continuous", "sampled")


@dataclass(frozen=True)
class LawConfig:
    """Settings of a drive's control law (validated when built).

    Attributes
    ----------
    law : str
        ``state_feedback`` (the thesis' design), ``proportional`` (``K = [k_p, 0, 0]``,
        the friction test of 5.1.2), or ``open_loop`` (reference is a drive voltage).
    bandwidth_hz : float
        Design bandwidth (dominant pole -2 pi f).
    poles : tuple of complex, optional
        Explicit desired poles [rad/s].
    proportional_gain : float
        ``k_p`` [rev/(s mm)] (pump) or [V/mm] (valve) for the proportional law.
    p_sum : float
        Pump drive: chamber pressure sum set point [MPa].
    static_load_compensation : bool
        Include the static load pressure in the offsets and in p_L (3.32), (3.36).
    supply_pressure, spool_position : float
        Valve drive: linearisation point of the design [MPa], [V].
    dead_band : float
        Valve drive: switching hysteresis and zero band [V]; 0 = the thesis' switch.
    design : str
        ``continuous``: gains for the continuous model (the thesis, its tables);
        ``sampled``: gains for the loop sampled at ``sample_time`` (see
        :mod:`hydro_controller.design`).
    sample_time : float
        Control period [s].
    reference_margin : float
        Position references are kept this far inside the stroke [mm].
    """

    law: str = "state_feedback"
    bandwidth_hz: float = 5.0
    poles: tuple[complex, ...] | None = None
    proportional_gain: float = 1.0
    p_sum: float = 12.0
    static_load_compensation: bool = True
    supply_pressure: float = DEFAULT_SUPPLY_PRESSURE
    spool_position: float = DEFAULT_SPOOL_POSITION
    dead_band: float = 0.0
    design: str = "continuous"
    sample_time: float = 1e-3
    reference_margin: float = 2.0

    def __post_init__(self) -> None:
        if self.design not in DESIGNS:
            raise ParameterError(f"design = {self.design!r} is not allowed "
                                 f"(allowed: {', '.join(DESIGNS)})")
        if not (math.isfinite(self.sample_time) and 0 < self.sample_time <= 0.1):
            raise ParameterError(f"sample_time = {self.sample_time!r} s is out of range "
                                 f"(allowed: > 0 to 0.1)")
        if self.law not in LAWS:
            raise ParameterError(f"law = {self.law!r} is not allowed (allowed: {', '.join(LAWS)})")
        if not (math.isfinite(self.bandwidth_hz) and self.bandwidth_hz > 0):
            raise ParameterError(f"bandwidth = {self.bandwidth_hz!r} Hz is out of range "
                                 f"(allowed: > 0)")
        if not (math.isfinite(self.p_sum) and 0 <= self.p_sum <= 40):
            raise ParameterError(f"p_sum = {self.p_sum!r} MPa is out of range "
                                 f"(allowed: 0 to 40)")
        if not (math.isfinite(self.dead_band) and 0 <= self.dead_band <= 1):
            raise ParameterError(f"dead_band = {self.dead_band!r} V is out of range "
                                 f"(allowed: 0 to 1)")
        if not (math.isfinite(self.reference_margin) and 0 <= self.reference_margin <= 20):
            raise ParameterError(f"reference_margin = {self.reference_margin!r} mm is out of "
                                 f"range (allowed: 0 to 20)")
        if not math.isfinite(self.proportional_gain):
            raise ParameterError(f"proportional_gain = {self.proportional_gain!r} is not finite")


@dataclass
class LawStatus:
    """Counters a controller node publishes on diagnostics."""

    steps: int = 0
    saturated: int = 0  #: samples with an actuator at its limit
    switches: int = 0  #: valve: gain-set changes
    reference_clamped: int = 0  #: position references held inside the stroke


# A sample of each law is a plain function of floats (and flags) with no Python objects
# in it: the law objects below call it, and the offline simulator's compiled loop
# compiles the very same function (hydro_experiments.compiled_loop), so the two agree
# bit for bit.
def clamp_reference(reference: float, low: float, high: float) -> tuple[float, bool]:
    """(the position reference held inside ``[low, high]`` [mm], whether it was moved)."""
    if reference < low or reference > high:
        return min(max(reference, low), high), True
    return reference, False


def pump_law_step(reference: float, x: float, v: float, p_load: float, K0: float, K1: float,
                  K2: float, low: float, high: float, p_static: float, n2_low: float,
                  n2_high: float, gamma: float, n1o: float, n2o: float, open_loop: bool,
                  volt_to_speed: float) -> tuple[float, float, bool, bool]:
    """One sample of :class:`PumpLaw` (its attributes as arguments): ``(n1, n2`` total
    speeds [rev/s], whether the reference was clamped, whether n2 saturated)."""
    clamped = False
    if open_loop:
        n2 = reference * volt_to_speed
    else:
        reference, clamped = clamp_reference(reference, low, high)
        n2 = -(K0 * (x - reference) + K1 * v + K2 * (p_load - p_static))  # (4.27)
    saturated = False
    if n2 < n2_low or n2 > n2_high or not math.isfinite(n2):
        saturated = True
        n2 = min(max(n2, n2_low), n2_high) if math.isfinite(n2) else 0.0
    return (gamma - 1.0) * n2 + n1o, n2 + n2o, clamped, saturated  # (3.4) + (3.36), (3.32)


def valve_law_step(reference: float, x: float, v: float, p_load: float, K_ext0: float,
                   K_ext1: float, K_ext2: float, K_ret0: float, K_ret1: float, K_ret2: float,
                   extending: bool, previous: float, dead_band: float, low: float, high: float,
                   p_static: float, max_command: float, open_loop: bool
                   ) -> tuple[float, bool, float, bool, bool, bool]:
    """One sample of :class:`ValveLaw` (its attributes as arguments): ``(u`` [V], the gain
    set in use and the previous command after it, whether the set switched, whether the
    reference was clamped, whether u saturated)."""
    switched = clamped = False
    if open_loop:
        u = reference
    else:
        db = dead_band
        if extending and previous < -db:  # (4.69) with hysteresis
            extending, switched = False, True
        elif not extending and previous >= db:
            extending, switched = True, True
        reference, clamped = clamp_reference(reference, low, high)
        e = x - reference
        if extending:
            u = -(K_ext0 * e + K_ext1 * v + K_ext2 * (p_load - p_static))
        else:
            u = -(K_ret0 * e + K_ret1 * v + K_ret2 * (p_load - p_static))
        previous = u
        if abs(u) < db:
            u = 0.0
    saturated = False
    if not math.isfinite(u):
        saturated, u = True, 0.0
    elif abs(u) > max_command:
        saturated, u = True, math.copysign(max_command, u)
    return u, extending, previous, switched, clamped, saturated


def _reference_limits(params: RigParams, config: LawConfig) -> tuple[float, float]:
    """The position references' range [mm]: the stroke less the margin at each end."""
    return config.reference_margin, params.cylinder.stroke_mm - config.reference_margin


class PumpLaw:
    """Pump drive: [n1, n2] total speeds [rev/s] from the reference and the estimate.

    Parameters
    ----------
    params
        Rig parameters.
    K : (3,) array
        Gains on ``[x - x_ref, x_dot, p_L]`` [rev/(s mm), rev/(s mm/s), rev/(s MPa)].
    config
        Law settings (p_sum, static load compensation, open loop).
    """

    def __init__(self, params: RigParams, K: Sequence[float], config: LawConfig) -> None:
        self.config = config
        self.K = np.asarray(K, dtype=float).reshape(3)
        self.gamma = params.cylinder.gamma
        self.p_static = params.static_load_pressure_MPa if config.static_load_compensation else 0.0
        self.n1o, self.n2o = pump_offset_speeds(params, config.p_sum, p_static=self.p_static)
        # the pumps' limit, or the servo drives' command span (+-10 V) when that is smaller
        pc = params.pump_circuit
        self.max_speed = rpm_to_rev_s(min(pc.max_speed_rpm,
                                          pc.drive_command_rpm_per_V * DRIVE_SPAN_V))
        self.volt_to_speed = params.pump_circuit.drive_command_rev_s_per_V
        lo1, hi1 = sorted(((-self.max_speed - self.n1o) / (self.gamma - 1),
                           (self.max_speed - self.n1o) / (self.gamma - 1)))
        n2_range = (max(-self.max_speed - self.n2o, lo1), min(self.max_speed - self.n2o, hi1))
        self.status = LawStatus()
        self.output = np.zeros(2)
        # pump_law_step's arguments after the sample's four (floats, made once)
        self.step_args = (*(float(k) for k in self.K), *_reference_limits(params, config),
                          float(self.p_static), *n2_range, self.gamma, float(self.n1o),
                          float(self.n2o), config.law == "open_loop", self.volt_to_speed)

    @classmethod
    def designed(cls, params: RigParams, config: LawConfig) -> PumpLaw:
        """The pump law with ``K`` designed for ``config`` (pole placement, (4.37))."""
        if config.law == "proportional":
            K = [config.proportional_gain, 0.0, 0.0]
        else:
            K = design_pump(params, bandwidth_hz=config.bandwidth_hz, poles=config.poles,
                            sample_time=_design_sample_time(config)).K[0]
        return cls(params, K, config)

    def retuned(self, params: RigParams, config: LawConfig) -> PumpLaw:
        """This law redesigned for ``config`` (a live change), continuing its counters.

        The pump law has no state between samples but its :class:`LawStatus`, which
        the new law keeps counting in (the same object).
        """
        law = self.designed(params, config)
        law.status = self.status
        return law

    def command(self, reference: float, x: float, v: float, p_load: float) -> Array:
        """Total pump speeds ``[n1, n2]`` [rev/s] (reused array: copy to keep).

        Parameters
        ----------
        reference
            x_ref [mm] (closed loop) or the drive voltage [V] (open loop).
        x, v, p_load
            Estimated position [mm], velocity [mm/s] and load pressure
            ``gamma p_A - p_B`` [MPa] (3.21).
        """
        status = self.status
        status.steps += 1
        n1, n2, clamped, saturated = pump_law_step(reference, x, v, p_load, *self.step_args)
        status.reference_clamped += clamped
        status.saturated += saturated
        self.output[0] = n1
        self.output[1] = n2
        return self.output


class ValveLaw:
    """Valve drive: the spool command [V] with extension/retraction gain sets (4.69).

    Parameters
    ----------
    params
        Rig parameters.
    K_ext, K_ret : (3,) arrays
        Gains [V/mm, V/(mm/s), V/MPa].
    config
        Law settings (dead band, open loop).
    """

    def __init__(self, params: RigParams, K_ext: Sequence[float], K_ret: Sequence[float],
                 config: LawConfig) -> None:
        self.config = config
        self.K_ext = np.asarray(K_ext, dtype=float).reshape(3)
        self.K_ret = np.asarray(K_ret, dtype=float).reshape(3)
        self.gamma = params.cylinder.gamma
        self.p_static = params.static_load_pressure_MPa if config.static_load_compensation else 0.0
        self.max_command = params.valve_circuit.max_command_V
        self.dead_band = config.dead_band
        self.extending = True  # gain set in use; u_{-1} = 0 >= 0 selects K_ext
        self.previous = 0.0
        self.status = LawStatus()
        # valve_law_step's arguments: the gains, and after the state those made once
        self.gains = (*(float(k) for k in self.K_ext), *(float(k) for k in self.K_ret))
        self.step_args = (float(self.dead_band), *_reference_limits(params, config),
                          float(self.p_static), float(self.max_command),
                          config.law == "open_loop")

    @classmethod
    def designed(cls, params: RigParams, config: LawConfig) -> ValveLaw:
        """The valve law with ``K_ext``, ``K_ret`` designed for ``config`` (4.4)."""
        if config.law == "proportional":
            K = [config.proportional_gain, 0.0, 0.0]
            return cls(params, K, K, config)
        d = design_valve(params, bandwidth_hz=config.bandwidth_hz, poles=config.poles,
                         supply_pressure=config.supply_pressure,
                         spool_position=config.spool_position,
                         sample_time=_design_sample_time(config))
        return cls(params, d.extension.K[0], d.retraction.K[0], config)

    def retuned(self, params: RigParams, config: LawConfig) -> ValveLaw:
        """This law redesigned for ``config`` (a live change), continuing from its state.

        The new law keeps the gain set in use and the previous command ``u_{k-1}`` of
        the switch (4.69), so the next command is the one this law would have switched
        to with the new gains (no spurious switch, no reset to ``K_ext``), and keeps
        counting in the same :class:`LawStatus`.
        """
        law = self.designed(params, config)
        law.extending, law.previous = self.extending, self.previous
        law.status = self.status
        return law

    def command(self, reference: float, x: float, v: float, p_load: float) -> float:
        """Spool command [V]; arguments as :meth:`PumpLaw.command` (open loop: V)."""
        status = self.status
        status.steps += 1
        u, self.extending, self.previous, switched, clamped, saturated = valve_law_step(
            reference, x, v, p_load, *self.gains, self.extending, self.previous,
            *self.step_args)
        status.switches += switched
        status.reference_clamped += clamped
        status.saturated += saturated
        return u


def _design_sample_time(config: LawConfig) -> float | None:
    """The design's sample time [s]: ``None`` for the continuous design."""
    return config.sample_time if config.design == "sampled" else None


def make_law(params: RigParams, mode: str, config: LawConfig | None = None) -> PumpLaw | ValveLaw:
    """The control law of a drive, with gains designed from the parameters.

    A running law changes its gains with ``retuned`` instead, which keeps its state.
    """
    config = config or LawConfig()
    if mode == "pump":
        return PumpLaw.designed(params, config)
    if mode == "valve":
        return ValveLaw.designed(params, config)
    raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")
