"""One run's configuration, built once from the user's options.

``hydro simulate``, ``hydro launch`` and ``hydro experiment`` take the same options
(mode, reference and its signal options in SI, duration, bandwidth, p_sum, supply
pressure, parameter file, seed); :func:`run_config` turns them into the validated
objects every part of the loop needs — the offline simulator uses them directly, the
launcher writes them into the nodes' parameter files — so the graph and the simulator
cannot drift apart.

A chirp or open-loop sweep runs over the whole run duration (the thesis' 100 s / 70 s
tests are ``--duration 100`` / ``70``); the open-loop decay's time constant scales
with it (13.77 s for 70 s). ``hold`` is a constant position reference (``offset``,
default 50 mm): the closed loop holding the cylinder at rest, the "trial and error" of
the leakage identification (5.1.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from hydro_controller.laws import LawConfig
from hydro_controller.references import Reference, thesis_reference
from hydro_estimator.common import EstimatorConfig
from hydro_msgs_py.units import M_PER_MM
from hydro_plant.changes import ParameterChange, parse_changes
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams, load_params

__all__ = ["RunConfig", "run_config", "REFERENCES", "MODES"]

MODES = ("pump", "valve")
REFERENCES = ("step", "sine", "chirp", "openloop", "friction", "hold", "step_chirp")
OPEN_LOOP_TAU_PER_S = 13.77 / 70.0  # 5.4.2: tau 13.77 s over a 70 s sweep
HOLD_POSITION_MM = 50.0  # the position the thesis' tests work around (5.1.2, 5.2)


@dataclass(frozen=True)
class RunConfig:
    """Everything one closed-loop (or open-loop) run needs."""

    mode: str
    reference_kind: str
    reference: Reference
    duration: float
    params: RigParams
    law: LawConfig
    estimator: EstimatorConfig
    seed: int = 0
    dt: float = 1e-3
    params_file: str = ""
    options: dict = field(default_factory=dict)  # the options as given (for records)
    changes: tuple[ParameterChange, ...] = ()  # the simulated rig's changes during the run

    @property
    def steps(self) -> int:
        """Number of samples of the run."""
        return int(round(self.duration / self.dt))

    @property
    def open_loop(self) -> bool:
        return self.law.law == "open_loop"


def run_config(*, mode: str, reference: str, duration: float, amplitude: float | None = None,
               offset: float | None = None, frequency: float | None = None,
               f0: float | None = None, f1: float | None = None, bandwidth: float = 5.0,
               p_sum: float = 12.0, supply_pressure: float = 8.3,
               params: str | RigParams | None = None, seed: int = 0,
               dead_band: float = 0.0, poles: tuple[complex, ...] | None = None,
               law: str | None = None, proportional_gain: float = 1.0,
               design: str = "continuous",
               changes: list[str] | tuple[str, ...] | None = None) -> RunConfig:
    """Validate the options of a run and build its configuration.

    Parameters
    ----------
    amplitude, offset
        [m] for position references, [V] for ``openloop`` (the drive voltage).
    frequency, f0, f1
        [Hz]; defaults are the thesis' (see :func:`thesis_reference`).
    duration
        Run length [s]; sweeps (chirp, openloop, friction) span all of it.
    params
        A parameter file path, a :class:`RigParams`, or None for the defaults.
    changes
        The simulated rig's parameter changes during the run, each
        ``T:SECTION.KEY=VALUE`` (:func:`hydro_plant.changes.parse_change`).
    """
    if mode not in MODES:
        raise ParameterError(f"mode = {mode!r} is not allowed (allowed: {', '.join(MODES)})")
    if reference not in REFERENCES:
        raise ParameterError(f"reference = {reference!r} is not allowed "
                             f"(allowed: {', '.join(REFERENCES)})")
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration = {duration!r} s is out of range (allowed: > 0)")
    if not (math.isfinite(supply_pressure) and 0 < supply_pressure <= 35):
        raise ParameterError(f"supply pressure = {supply_pressure!r} MPa is out of range "
                             f"(allowed: > 0 to 35)")
    options = dict(mode=mode, reference=reference, duration=duration, amplitude=amplitude,
                   offset=offset, frequency=frequency, f0=f0, f1=f1, bandwidth=bandwidth,
                   p_sum=p_sum, supply_pressure=supply_pressure, seed=seed,
                   dead_band=dead_band, law=law, design=design)
    if changes:
        options["changes"] = list(changes)
    params_file = params if isinstance(params, str) else ""
    rig = params if isinstance(params, RigParams) else load_params(params)
    if mode == "valve":
        rig = rig.with_values({"valve_circuit": {"relief_pressure_MPa": supply_pressure}})
    open_loop = reference == "openloop"
    scale = 1.0 if open_loop else 1.0 / M_PER_MM  # SI options -> mm
    if reference == "hold":  # 5.1.1: the cylinder held at rest at one position
        ref = Reference("constant", offset=HOLD_POSITION_MM if offset is None
                        else offset * scale)
    else:
        ref = thesis_reference(
            reference, mode,
            amplitude=None if amplitude is None else amplitude * scale,
            offset=None if offset is None else offset * scale,
            frequency=frequency, f0=f0, f1=f1, duration=duration)
    if ref.kind == "decaying_sweep":
        ref = replace(ref, tau=OPEN_LOOP_TAU_PER_S * duration)
    law_name = "open_loop" if open_loop else (law or "state_feedback")
    if open_loop and law not in (None, "open_loop"):
        raise ParameterError(f"law = {law!r} does not go with reference openloop "
                             f"(allowed: open_loop)")
    law_cfg = LawConfig(law=law_name, bandwidth_hz=bandwidth, poles=poles, p_sum=p_sum,
                        supply_pressure=supply_pressure, dead_band=dead_band,
                        proportional_gain=proportional_gain, design=design)
    if not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed = {seed!r} is not allowed (allowed: integer >= 0)")
    return RunConfig(mode=mode, reference_kind=reference, reference=ref, duration=float(duration),
                     params=rig, law=law_cfg,
                     estimator=EstimatorConfig(supply_pressure=supply_pressure), seed=seed,
                     params_file=params_file, options=options,
                     changes=parse_changes(tuple(changes or ()), rig))
