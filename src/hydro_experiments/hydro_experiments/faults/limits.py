"""The limits the campaign judges against, taken from where the bridge takes them.

The DAQ bridge's watchdog time and lockstep trip time are the defaults of its parameter
schema (``hydro_daq.node.SPECS``); the pump drive's volts per rev/s come from the rig
calibration (``hydro_daq.calibration.default_calibration`` with the scenario's rig
parameters, ``pump_circuit.drive_command_rpm_per_V``); the speed command's magnitude and
rate limits from the supervisor configuration the bridge builds
(``hydro_daq.safety.default_safety_config`` with the schema's ``pump_rate_limit``) on the
shipped pump channel map (its sample rate). A change of any of them changes what the
campaign expects, not a copy of the number here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hydro_daq.calibration import default_calibration
from hydro_daq.channels import default_channel_map
from hydro_daq.node import SPECS as DAQ_SPECS
from hydro_daq.safety import default_safety_config
from hydro_plant.params import RigParams

__all__ = ["DAQ_DEFAULTS", "DAQ_MAXIMA", "PumpLimits", "pump_limits", "SAFE_ALLOWANCE_MS",
           "SLACK_MS"]

DAQ_DEFAULTS: dict[str, Any] = {s.name: s.default for s in DAQ_SPECS}
"""The DAQ bridge's parameter defaults by name (``watchdog_timeout`` [s], ...)."""

DAQ_MAXIMA: dict[str, Any] = {s.name: s.maximum for s in DAQ_SPECS}
"""The largest values the DAQ bridge's parameters accept, by name (``None``: unbounded)."""

SLACK_MS = 10.0
"""[ms] The timing target's slack beyond the watchdog time: thread wake-up and one sample
on a quiet 2-core machine (reported, :meth:`Checks.timing`)."""

SAFE_ALLOWANCE_MS = 150.0
"""[ms] The safety deadline's allowance beyond the watchdog time: the outputs must be safe
within the watchdog time plus this after the last command reached them (a check). Enough
for a machine 2.5x slower than the development machine with two other CPU-bound
processes beside the graph (the bridge's watchdog thread descheduled for several
time slices); the report shows the measured time and the allowance."""


@dataclass(frozen=True)
class PumpLimits:
    """The pump drive's limits as the bridge applies them.

    Attributes
    ----------
    watchdog_s : float
        Command watchdog time, the bridge's default ``watchdog_timeout`` [s].
    lockstep_trip_s : float
        Wall-clock silence after which a lockstep bridge latches ``command_timeout``,
        the default ``lockstep_trip_timeout`` [s].
    V_per_rev_s : float
        Drive command scale of the speed outputs [V/(rev/s)] (the calibration; the
        thesis rig: 300 rpm/V, 0.2 V per rev/s).
    rate_rev_per_s2 : float
        Largest change of a speed command per second [rev/s^2] (``pump_rate_limit``).
    max_abs_V : float
        Magnitude limit of a speed output [V] (the supervisor's limit, in volts).
    period_s : float
        Sample period of the loop [s] (the channel map's timing).
    """

    watchdog_s: float
    lockstep_trip_s: float
    V_per_rev_s: float
    rate_rev_per_s2: float
    max_abs_V: float
    period_s: float

    @property
    def watchdog_ms(self) -> float:
        """The watchdog time [ms]."""
        return self.watchdog_s * 1e3

    @property
    def rate_V_per_sample(self) -> float:
        """The rate limit as the largest output step in one sample [V]."""
        return self.rate_rev_per_s2 * self.period_s * self.V_per_rev_s


def pump_limits(params: RigParams | None = None) -> PumpLimits:
    """The pump drive's limits for the rig ``params`` (default: the thesis rig).

    Parameters
    ----------
    params
        Rig parameters (the scenario's run configuration's ``params``).

    Returns
    -------
    PumpLimits
    """
    rig = params or RigParams()
    cmap = default_channel_map("pump")
    cal = default_calibration(rig)
    safety = default_safety_config(cmap, cal, rig,
                                   command_timeout_s=DAQ_DEFAULTS["watchdog_timeout"],
                                   pump_rate_rev_per_s2=DAQ_DEFAULTS["pump_rate_limit"],
                                   spool_rate_V_per_s=DAQ_DEFAULTS["spool_rate_limit"])
    speed = next(cal[ao.name] for ao in cmap.outputs if cal[ao.name].unit == "rev/s")
    limit = next(o for o in safety.outputs if o.key == speed.key)
    v_per_unit = float(speed.to_volts(1.0)) - float(speed.to_volts(0.0))
    return PumpLimits(
        watchdog_s=float(DAQ_DEFAULTS["watchdog_timeout"]),
        lockstep_trip_s=float(DAQ_DEFAULTS["lockstep_trip_timeout"]),
        V_per_rev_s=v_per_unit,
        rate_rev_per_s2=float(limit.max_rate_per_s),
        max_abs_V=max(abs(float(speed.to_volts(v))) for v in limit.limit),
        period_s=1.0 / cmap.timing.sample_rate_Hz)
