"""The simulated rig: the nonlinear model of one drive advanced at the control rate.

The same :class:`Plant` runs inside the offline simulator, the plant node and the
voltage-level DAQ simulation, so all three give the same answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydro_plant.changes import ParameterChange, change_steps
from hydro_plant.errors import ParameterError
from hydro_plant.linear import pump_steady_pressures
from hydro_plant.model import (
    N_STATES,
    PUMP,
    ModelCoefficients,
    make_workspace,
    model_coefficients,
    pack_coefficients,
    rig_step_packed,
    stable_substeps,
    state_columns,
)
from hydro_plant.params import RigParams

__all__ = ["Plant", "initial_state"]

Array = NDArray[np.float64]


def initial_state(params: RigParams, coeffs: ModelCoefficients, *, position: float | None = None,
                  p_sum: float = 12.0) -> Array:
    """A state at rest (one row of ``N_STATES``).

    Pump drive: chamber pressures at the steady state of the pressure sum ``p_sum``
    with the static load, Eqs. (3.27)-(3.28). Valve drive: supply at the relief set
    pressure and chamber pressures of the extension steady state (3.79)-(3.80)
    shifted by the static load (``gamma p_A - p_B = p_Ls``, ``p_s - p_A = gamma^2 p_B``).
    """
    x = params.cylinder.initial_position_mm if position is None else float(position)
    if not 0.0 <= x <= params.cylinder.stroke_mm:
        raise ParameterError(f"initial position {x!r} mm is out of range "
                             f"(allowed: 0 to {params.cylinder.stroke_mm:g})")
    g = params.cylinder.gamma
    p_ls = params.static_load_pressure_MPa
    state = np.zeros(N_STATES)
    state[0] = x
    if coeffs.circuit == PUMP:
        state[2], state[3] = pump_steady_pressures(p_sum, g, p_ls)
    else:
        ps = coeffs.supply_pressure
        state[4] = ps
        state[2] = (ps + g ** 2 * p_ls) / (1 + g ** 3)
        state[3] = g * state[2] - p_ls
    return state


class Plant:
    """One drive's nonlinear model, stepped with a zero-order hold on the command.

    Parameters
    ----------
    params, mode
        Rig parameters and the drive, ``"pump"`` or ``"valve"``.
    dt
        Sample time [s] (1 kHz, as the thesis' RTWT loop).
    p_sum
        Pump drive: the pressure sum the initial state is at [MPa].
    position
        Initial position [mm]; default ``cylinder.initial_position_mm``.
    changes
        Parameter changes during the run (:mod:`hydro_plant.changes`): at the first
        sample at or after each change's time the model's coefficients (and RK4
        sub-steps) become those of the changed parameters. Empty: the same model
        throughout.

    Attributes
    ----------
    state : (N_STATES,) ndarray
        The current state (a view: do not keep it across steps).
    time : float
        Time of ``state`` [s].
    """

    def __init__(self, params: RigParams, mode: str, *, dt: float = 1e-3, p_sum: float = 12.0,
                 position: float | None = None,
                 changes: tuple[ParameterChange, ...] = ()) -> None:
        if not dt > 0:
            raise ParameterError(f"dt = {dt!r} s is out of range (allowed: > 0)")
        self.params = params
        self.mode = mode
        self.dt = float(dt)
        self._use(model_coefficients(params, mode))
        # the second-order servomotor loop (6.3) adds the speeds' rates (state_columns)
        columns = max([state_columns(self.coeffs),
                       *(state_columns(c) for _, c in self._changed_coefficients(changes))])
        self._X = np.zeros((1, columns))
        self._X[0, :N_STATES] = initial_state(params, self.coeffs, position=position,
                                              p_sum=p_sum)
        self._state = self._X[0, :N_STATES]  # the state's view, made once (read every sample)
        self._U = np.zeros(2)
        self._U[1] = self.coeffs.supply_speed if mode == "valve" else 0.0
        self._work = make_workspace(1, columns)
        # compile (or load from numba's cache) now, not at the first sample: that took
        # 0.25-0.5 s, in a lockstep DAQ bridge with its lock held (the watchdog waited)
        rig_step_packed(self._X.copy(), self._U.copy(), self._packed, self.dt, self.substeps,
                        make_workspace(1, columns))
        self.time = 0.0
        self._steps = 0
        # [(sample index, coefficients from it on)], the next first
        self._pending = list(reversed(self._changed_coefficients(changes)))

    def _changed_coefficients(self, changes: tuple[ParameterChange, ...]
                              ) -> list[tuple[int, ModelCoefficients]]:
        return [(k, model_coefficients(p, self.mode))
                for k, p in change_steps(self.params, changes, self.dt)]

    @property
    def state(self) -> Array:
        return self._state

    def set_state(self, state: Array) -> None:
        """Replace the state (e.g. to start a run elsewhere; the servomotors' speed rates,
        if any, from rest)."""
        self._X[0, :N_STATES] = state
        self._X[0, N_STATES:] = 0.0

    def step(self, command: Array | tuple[float, ...]) -> None:
        """Advance one sample with the command held: [n1, n2] rev/s (pump) or [u] V (valve)."""
        if self.coeffs.circuit == PUMP:
            self._U[0] = command[0]
            self._U[1] = command[1]
        else:
            self._U[0] = command[0]
        if self._pending and self._steps >= self._pending[-1][0]:
            self._apply_change()
        rig_step_packed(self._X, self._U, self._packed, self.dt, self.substeps, self._work)
        self._steps += 1
        self.time = self._steps * self.dt

    def compiled_inputs(self) -> tuple[Any, ...]:
        """``rig_step_packed``'s arguments, the arrays stepped in place: what a compiled loop
        steps this plant with (:meth:`stepped` counts its samples), until
        :meth:`next_change`."""
        return self._X, self._U, self._packed, self.dt, self.substeps, self._work

    def next_change(self) -> int | None:
        """The sample (steps from the start) at which the coefficients change next."""
        return self._pending[-1][0] if self._pending else None

    def stepped(self, samples: int) -> None:
        """A compiled loop advanced the plant ``samples`` samples."""
        self._steps += samples
        self.time = self._steps * self.dt

    def _apply_change(self) -> None:
        """Switch to the coefficients of the change due at this sample."""
        self._use(self._pending.pop()[1])

    def _use(self, coeffs: ModelCoefficients) -> None:
        """Step with ``coeffs`` from now on (packed for the compiled step, and its RK4
        sub-steps)."""
        self.coeffs = coeffs
        self._packed = pack_coefficients(coeffs)
        self.substeps = stable_substeps(coeffs, self.dt)

    def set_supply_speed(self, rev_per_s: float) -> None:
        """Valve drive: change the speed of the supply pumps [rev/s]."""
        self._U[1] = float(rev_per_s)
