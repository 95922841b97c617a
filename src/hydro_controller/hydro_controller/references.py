"""Reference signals of the thesis' tests (5.1.2, 5.2-5.4), as functions of time.

Position references are in mm, drive references (open loop) in V. Every signal is a
frozen dataclass, validated when built; calling it with a time or an array of times
[s] gives the value(s). The offline simulator evaluates whole arrays; the reference
node evaluates one sample at a time — the same formula either way.

* ``step``: square wave ``offset +- amplitude`` at ``frequency`` (5.2: 10 mm, 0.5 Hz,
  around 50 mm, so each edge after the first is a 20 mm step); the first half period
  is at ``offset + amplitude``.
* ``sine``: ``offset + amplitude sin(2 pi f t)``.
* ``chirp``: constant amplitude, frequency linear from f0 to f1 over ``duration``
  (:func:`scipy.signal.chirp`; 5.4.3: 4 mm, 0.1 -> 10 Hz, 100 s); after ``duration``
  it holds ``offset``.
* ``decaying_sweep``: ``amplitude exp(-t/tau) sin(phase)``, frequency linear from f0
  down to f1 over ``duration`` (5.4.2: 10 V, tau 13.77 s, 10 -> 0.1 Hz, 70 s).
* ``step_chirp`` (beyond the thesis: the excitation of the online identification, 6.3):
  the ``step`` square wave plus a ``chirp`` of ``CHIRP_FRACTION`` of its amplitude
  (the thesis' 4 mm chirp on its 10 mm step): the steps' large flows and pressure
  swings excite the leakage and the bulk modulus, the chirp's velocities the friction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hydro_plant.errors import ParameterError

__all__ = ["Reference", "SampledReference", "KINDS", "CHIRP_FRACTION", "BLOCK_SAMPLES",
           "thesis_reference"]

KINDS = ("step", "sine", "chirp", "decaying_sweep", "constant", "step_chirp")
CHIRP_FRACTION = 0.4  # step_chirp: chirp amplitude / step amplitude (5.4.3 4 mm / 5.2 10 mm)
BLOCK_SAMPLES = 1000  # samples of a SampledReference block: 1 s at 1 kHz


@dataclass(frozen=True)
class Reference:
    """A reference signal (see the module docstring for the kinds).

    Attributes
    ----------
    kind : str
        One of ``KINDS``.
    amplitude : float
        [mm] or [V].
    offset : float
        [mm] or [V].
    unit : str
        ``"mm"`` (position reference) or ``"V"`` (open-loop drive reference).
    frequency : float
        step, sine [Hz].
    f0, f1 : float
        chirp / decaying sweep start and end frequency [Hz].
    duration : float
        chirp / decaying sweep sweep time [s].
    tau : float
        decaying sweep amplitude time constant [s].
    """

    kind: str
    amplitude: float = 0.0
    offset: float = 0.0
    unit: str = "mm"
    frequency: float = 0.5
    f0: float = 0.1
    f1: float = 10.0
    duration: float = 100.0
    tau: float = math.inf

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError(f"reference kind = {self.kind!r} is not allowed "
                                 f"(allowed: {', '.join(KINDS)})")
        if self.unit not in ("mm", "V"):
            raise ParameterError(f"reference unit = {self.unit!r} (allowed: mm, V)")
        for name in ("amplitude", "offset", "frequency", "f0", "f1", "duration"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"reference {name} = {getattr(self, name)!r} is not finite")
        if self.amplitude < 0:
            raise ParameterError(f"reference amplitude = {self.amplitude!r} is out of range "
                                 f"(allowed: >= 0)")
        if self.kind in ("step", "sine", "step_chirp") and not self.frequency > 0:
            raise ParameterError(f"reference frequency = {self.frequency!r} Hz is out of range "
                                 f"(allowed: > 0)")
        if self.kind in ("chirp", "decaying_sweep", "step_chirp"):
            import scipy.signal  # noqa: F401  loaded here, not at the first sample (1-2 s)

            if not (self.f0 > 0 and self.f1 > 0):
                raise ParameterError(f"reference f0 = {self.f0!r}, f1 = {self.f1!r} Hz are out "
                                     f"of range (allowed: > 0)")
            if not self.duration > 0:
                raise ParameterError(f"reference duration = {self.duration!r} s is out of range "
                                     f"(allowed: > 0)")
        if not self.tau > 0:
            raise ParameterError(f"reference tau = {self.tau!r} s is out of range (allowed: > 0)")

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        a, k = self.amplitude, self.kind
        if k == "constant":
            return np.full_like(t, self.offset)
        if k == "step":
            return self.offset + self._square(t)
        if k == "sine":
            return self.offset + a * np.sin(2.0 * np.pi * self.frequency * t)
        if k == "step_chirp":
            return self.offset + self._square(t) + CHIRP_FRACTION * self._sweep(t, a)
        # chirp and decaying sweep
        envelope = a if k == "chirp" else a * np.exp(-t / self.tau)
        return self.offset + self._sweep(t, envelope)

    def _square(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """``+- amplitude`` at ``frequency``, the first half period high."""
        high = np.mod(t * self.frequency, 1.0) < 0.5
        return np.where(high, self.amplitude, -self.amplitude)

    def _sweep(self, t: NDArray[np.float64], envelope: Any) -> NDArray[np.float64]:
        """``envelope sin(phase)``, frequency linear f0 -> f1 over ``duration`` (phi = -90
        gives sin), 0 outside it."""
        from scipy import signal  # loaded by __post_init__

        within = (t >= 0) & (t <= self.duration)
        s = signal.chirp(np.clip(t, 0, self.duration), f0=self.f0, t1=self.duration, f1=self.f1,
                         method="linear", phi=-90.0)
        return np.where(within, envelope * s, 0.0)

    def sample(self, t: float) -> float:
        """The value at one time [s] (a float)."""
        return float(self(t))

    def max_rate(self) -> float:
        """Largest |d/dt| of the signal [unit/s] (for saturation checks)."""
        if self.kind == "constant":
            return 0.0
        if self.kind in ("step", "step_chirp"):
            return math.inf
        f = self.frequency if self.kind == "sine" else max(self.f0, self.f1)
        return 2 * math.pi * f * self.amplitude


class SampledReference:
    """A :class:`Reference` on the sample grid ``t_k = k dt``, worked out a block of
    ``block`` samples at a time: one vectorised call per block, where a call per sample
    cost about 15 us for a chirp (``scipy.signal.chirp`` on one value). The blocks start
    at multiples of ``block``, so a sample has one value however it is asked for (a
    resent window, a run started late); ``t_k`` is ``k * dt``, as ``hydro simulate``
    forms it."""

    def __init__(self, reference: Reference, dt: float, block: int = BLOCK_SAMPLES) -> None:
        self.reference = reference
        self.dt = float(dt)
        self.block = int(block)
        self._first = 0
        self._values: list[float] = []

    def at(self, k: int) -> float:
        """The value at sample ``k`` (``k >= 0``)."""
        i = k - self._first
        if not 0 <= i < len(self._values):
            self._first = k - k % self.block
            grid = np.arange(self._first, self._first + self.block) * self.dt
            self._values = self.reference(grid).tolist()
            i = k - self._first
        return self._values[i]


def thesis_reference(kind: str, mode: str, *, amplitude: float | None = None,
                     offset: float | None = None, frequency: float | None = None,
                     f0: float | None = None, f1: float | None = None,
                     duration: float | None = None) -> Reference:
    """A test signal with the thesis' defaults, overridden where given.

    Parameters
    ----------
    kind
        ``step`` (5.2: 10 mm at 0.5 Hz around 50 mm), ``sine`` (4.5.5.1: 5 mm, 1 Hz),
        ``chirp`` (5.4.3: 4 mm, 0.1 -> 10 Hz over 100 s around 50 mm), ``friction``
        (5.1.2: 5 mm, 0.1 -> 4 Hz over 66 s around 50 mm), ``step_chirp`` (the step and a
        0.4 of its amplitude chirp 0.1 -> 5 Hz over the run) or ``openloop`` (pump 5.4.2:
        10 V decaying with tau 13.77 s, 10 -> 0.1 Hz over 70 s; valve 5.4.4: 1 V around
        -0.1 V, 0.1 -> 10 Hz over 100 s).
    mode
        ``pump`` or ``valve`` (only ``openloop`` differs).
    amplitude, offset
        [mm] (position references) or [V] (openloop).
    """
    def pick(value: float | None, default: float) -> float:
        return default if value is None else float(value)

    if kind == "step":
        return Reference("step", pick(amplitude, 10.0), pick(offset, 50.0),
                         frequency=pick(frequency, 0.5))
    if kind == "sine":
        return Reference("sine", pick(amplitude, 5.0), pick(offset, 50.0),
                         frequency=pick(frequency, 1.0))
    if kind == "chirp":
        return Reference("chirp", pick(amplitude, 4.0), pick(offset, 50.0), f0=pick(f0, 0.1),
                         f1=pick(f1, 10.0), duration=pick(duration, 100.0))
    if kind == "step_chirp":
        return Reference("step_chirp", pick(amplitude, 10.0), pick(offset, 50.0),
                         frequency=pick(frequency, 0.5), f0=pick(f0, 0.1), f1=pick(f1, 5.0),
                         duration=pick(duration, 100.0))
    if kind == "friction":
        return Reference("chirp", pick(amplitude, 5.0), pick(offset, 50.0), f0=pick(f0, 0.1),
                         f1=pick(f1, 4.0), duration=pick(duration, 66.0))
    if kind == "openloop":
        if mode == "pump":
            return Reference("decaying_sweep", pick(amplitude, 10.0), pick(offset, 0.0),
                             f0=pick(f0, 10.0), f1=pick(f1, 0.1), duration=pick(duration, 70.0),
                             tau=13.77, unit="V")
        return Reference("chirp", pick(amplitude, 1.0), pick(offset, -0.1), f0=pick(f0, 0.1),
                         f1=pick(f1, 10.0), duration=pick(duration, 100.0), unit="V")
    raise ParameterError(f"reference = {kind!r} is not allowed "
                         f"(allowed: step, sine, chirp, friction, step_chirp, openloop)")
