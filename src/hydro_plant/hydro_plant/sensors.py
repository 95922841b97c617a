"""Transducer models: additive Gaussian noise, then the transducer's resolution.

Noise variances default to the measured covariances of Eq. (4.114); resolutions to
section 3.1: position 10 um (Balluff BTL), pressure 0.4 MPa (Stauff SPT, "the
resolution is 4 bar"). A 0.4 MPa step is coarse next to the noise (std 0.08 MPa): the
quantisation alone has a variance of 0.4^2/12 = 0.013 MPa^2, twice R_22. The thesis'
4 bar is more likely the transducer's accuracy class than a step of its output (the
12-bit card resolves 0.02 MPa); set ``sensors.pressure_resolution_MPa`` to 0 or 0.02
for that reading. Everything is seeded: the same seed gives the same noise.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hydro_plant.model import N_STATES
from hydro_plant.params import RigParams

__all__ = ["SensorModel", "quantise", "read_channels"]

Array = NDArray[np.float64]
BLOCK = 1024  # noise samples drawn at once (same stream as one by one)


def quantise(value: Array | float, resolution: float) -> Array | float:
    """Round to the transducer's resolution (``0`` leaves the value unchanged)."""
    if resolution <= 0:
        return value
    return np.round(np.asarray(value) / resolution) * resolution


@njit(cache=True)
def read_channels(state: Array, noise: Array, resolution: Array, out: Array) -> None:
    """Channels of a state row plus noise, rounded to the resolution (0: none)."""
    out[0] = state[0]
    out[1] = state[2]
    out[2] = state[3]
    out[3] = state[4]
    out[4] = state[5]
    out[5] = state[6]
    for i in range(6):
        v = out[i] + noise[i]
        r = resolution[i]
        out[i] = np.round(v / r) * r if r > 0.0 else v


class SensorModel:
    """The rig's measured channels, from the model state, in thesis units.

    Channels (``CHANNELS``): ``x`` [mm], ``p_a``, ``p_b``, ``p_s`` [MPa], and the drive
    feedback ``aux0``, ``aux1`` (pump speeds n1, n2 [rev/s], or spool position [V]
    and 0 for the valve drive).

    Parameters
    ----------
    params
        Rig parameters (section ``sensors``).
    seed
        Seed of the noise generator.
    """

    CHANNELS = ("x", "p_a", "p_b", "p_s", "aux0", "aux1")

    def __init__(self, params: RigParams, *, seed: int = 0) -> None:
        s = params.sensors
        self.std = np.sqrt(np.array([
            s.position_noise_variance_mm2, s.pressure_a_noise_variance_MPa2,
            s.pressure_b_noise_variance_MPa2, s.supply_pressure_noise_variance_MPa2,
            s.speed_noise_variance_rps2, s.speed_noise_variance_rps2]))
        self.resolution = np.array([s.position_resolution_mm, s.pressure_resolution_MPa,
                                    s.pressure_resolution_MPa, s.pressure_resolution_MPa,
                                    0.0, 0.0])
        self._rng = np.random.default_rng(seed)
        self._noise = np.empty((0, 6))
        self._next = 0
        self._out = np.empty(6)
        # compile (or load from numba's cache) now, not within the first sample of a loop
        read_channels(np.zeros(N_STATES), np.zeros(6), self.resolution, self._out)

    def measure(self, state: Array) -> Array:
        """Measured channels (shape (6,)) of one model state row (``N_STATES``).

        The returned array is reused by the next call; copy it to keep it.
        """
        if self._next >= self._noise.shape[0]:
            self.noise_rows()  # the next block
        read_channels(state, self._noise[self._next], self.resolution, self._out)
        self._next += 1
        return self._out

    def noise_rows(self) -> Array:
        """The noise the next :meth:`measure` calls add, in order: the rows of the current
        block not used yet (a new block when it is used up). A caller that reads the
        channels itself (:func:`read_channels`, compiled) says how many rows it used
        (:meth:`skip`)."""
        if self._next >= self._noise.shape[0]:
            self._noise = self._rng.standard_normal((BLOCK, 6)) * self.std
            self._next = 0
        return self._noise[self._next:]

    def skip(self, rows: int) -> None:
        """``rows`` rows of :meth:`noise_rows` were used."""
        self._next += rows
