"""Parameter changes during a run: the rig that wears while it runs (6.3).

A change ``T:SECTION.KEY=VALUE`` sets one rig parameter (:mod:`hydro_plant.params`) to
``VALUE`` from sample time ``T`` [s] on — a worn pump is
``30:pump_circuit.internal_leakage_mm3_per_s_MPa=2194``, C_i doubled at t = 30 s. The
simulated plant (:class:`hydro_plant.plant.Plant`, so the offline simulator and the
plant node alike) switches its model coefficients at the first sample ``k`` with
``k dt >= T``: the step from sample ``k`` to ``k + 1`` runs on the new parameters.
The online identifier is meant to follow such a change (its parameters are random walks).

Only the sections the model's physics reads change (``load``, ``oil``,
``pump_circuit``, ``valve_circuit``): the transducers and the cylinder's geometry stay
as they started. Plain Python, no ROS.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

__all__ = ["ParameterChange", "parse_change", "parse_changes", "parse_options", "params_at",
           "change_steps", "CHANGEABLE_SECTIONS"]

CHANGEABLE_SECTIONS = ("load", "oil", "pump_circuit", "valve_circuit")
_FORM = re.compile(r"^\s*([^:]+):\s*([A-Za-z_]+)\.([A-Za-z0-9_]+)\s*=\s*(\S+)\s*$")


@dataclass(frozen=True)
class ParameterChange:
    """One parameter set to a new value at a time of the run.

    Attributes
    ----------
    time : float
        Sample time the change takes effect [s] (>= 0).
    section, key : str
        The parameter (``pump_circuit``, ``internal_leakage_mm3_per_s_MPa``).
    value : float
        Its new value, in the parameter's unit (the key names it).
    """

    time: float
    section: str
    key: str
    value: float

    @property
    def name(self) -> str:
        """``SECTION.KEY``."""
        return f"{self.section}.{self.key}"

    def text(self) -> str:
        """The change in the form :func:`parse_change` reads (``T:SECTION.KEY=VALUE``)."""
        return f"{self.time:g}:{self.name}={self.value!r}"

    def step(self, dt: float) -> int:
        """The first sample index ``k`` with ``k dt >= time``."""
        return int(math.ceil(self.time / dt - 1e-9))


def parse_change(text: str, params: RigParams | None = None) -> ParameterChange:
    """Read ``T:SECTION.KEY=VALUE`` (e.g. ``30:pump_circuit.internal_leakage_mm3_per_s_MPa=2194``).

    Parameters
    ----------
    text
        The change.
    params
        The rig it changes (default the thesis'): the new value is validated against
        the key's range and the rig's consistency.

    Raises
    ------
    ParameterError
        For a malformed text, a negative or non-finite time, a section other than
        ``CHANGEABLE_SECTIONS``, an unknown key or an out-of-range value.
    """
    m = _FORM.match(str(text))
    if m is None:
        raise ParameterError(f"parameter change {text!r} is not allowed "
                             f"(allowed: T:SECTION.KEY=VALUE, e.g. "
                             f"30:pump_circuit.internal_leakage_mm3_per_s_MPa=2194)")
    t_text, section, key, v_text = m.groups()
    try:
        time, value = float(t_text), float(v_text)
    except ValueError:
        raise ParameterError(f"parameter change {text!r}: time {t_text!r} and value "
                             f"{v_text!r} must be numbers") from None
    if not (math.isfinite(time) and time >= 0):
        raise ParameterError(f"parameter change {text!r}: time = {time!r} s is out of range "
                             f"(allowed: >= 0)")
    if section not in CHANGEABLE_SECTIONS:
        raise ParameterError(f"parameter change {text!r}: section {section!r} cannot change "
                             f"during a run (allowed: {', '.join(CHANGEABLE_SECTIONS)})")
    change = ParameterChange(time, section, key, value)
    params_at(params or RigParams(), (change,), time)  # validates key and value
    return change


def parse_changes(texts: list[str] | tuple[str, ...], params: RigParams | None = None
                  ) -> tuple[ParameterChange, ...]:
    """:func:`parse_change` of each text, in time order (a stable sort: of two changes of
    one parameter at one time the later given wins)."""
    base = params or RigParams()
    changes = [parse_change(t, base) for t in texts]
    changes.sort(key=lambda c: c.time)
    params_at(base, changes, math.inf)  # together, too
    return tuple(changes)


def parse_options(texts: list[str] | tuple[str, ...], params: RigParams | None = None
                  ) -> RigParams:
    """The rig with plant options ``SECTION.KEY=VALUE`` set from the start (e.g.
    ``pump_circuit.motor_dead_band_rpm=5``): :func:`parse_change` at time 0, so the same
    sections, keys and ranges are allowed."""
    base = params or RigParams()
    return params_at(base, parse_changes([f"0:{t}" for t in texts], base), 0.0)


def params_at(params: RigParams, changes: tuple[ParameterChange, ...] | list[ParameterChange],
              time: float) -> RigParams:
    """The rig's parameters at ``time`` [s]: ``params`` with every change up to it applied."""
    values: dict[str, dict[str, float]] = {}
    for c in changes:
        if c.time <= time:
            values.setdefault(c.section, {})[c.key] = c.value
    return params.with_values(values) if values else params


def change_steps(params: RigParams, changes: tuple[ParameterChange, ...], dt: float
                 ) -> list[tuple[int, RigParams]]:
    """``[(k, parameters from sample k on)]``, one entry per distinct sample index of
    ``changes`` (ascending)."""
    steps = sorted({c.step(dt) for c in changes})
    return [(k, params_at(params, [c for c in changes if c.step(dt) <= k], math.inf))
            for k in steps]
