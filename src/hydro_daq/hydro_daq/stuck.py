"""A sensor stuck at one value: exact repeats of a noisy quantised input.

A transducer whose output freezes (a seized float, a hung transmitter, a converter
holding its last code) still reads inside its range, so neither the wire-break
threshold nor the pressure limit sees it. But the rig's inputs are noisy and the card
quantises them: a live channel whose noise is larger than one code step hardly ever
gives the same code twice in a row, and ``N`` equal codes in a row are, for a live
channel, an event of probability ``p_eq^(N-1)``.

``N`` readings ``v + n_i`` of a constant value with independent Gaussian noise of
standard deviation ``sigma`` [V] fall into the same code of width ``q`` [V] with
probability ``sum_c P(c)^N <= max_c P(c)^(N-1)``, and no code holds more than
``p_code = q / (sqrt(2 pi) sigma)`` of the noise (the density's peak times ``q``),
whatever ``v``. So ``N`` equal codes in a row from a live channel have a probability of
at most ``p_code^(N-1)``; a moving rod only makes repeats rarer. :func:`repeat_limit`
takes the smallest ``N`` with ``p_code^(N-1) <= false_alarm``; a channel whose noise is
below one code (``sigma < q``: it may repeat legitimately, and the bound is loose) gets
no check.

On the thesis rig (12-bit +-10 V card, q = 4.88 mV; noise of Eq. (4.114)): position
0.154 mm = 15.4 mV (0-100 mm on 0-10 V), p_code = 0.126, ``N = 15`` (15 ms at 1 kHz)
for a false alarm of 1e-12 per sample (one in 30 years of running at 1 kHz per
channel); pressures A and B 0.076 and 0.081 MPa = 19 and 20 mV (0-40 MPa on 0-10 V),
p_code = 0.10 and 0.096, ``N = 14`` and 13. The pump speed feedback (0.01 rev/s) is below one
code and is not checked.

A reading at either end of the transducer's signal span (``span_V``: within one code
of it) is not judged: a transducer at the end of its span, a rod resting on an end stop
at 0 V, legitimately repeats the same code (its output clips before the card's noise
adds); such a reading restarts the count.

Plain Python: :class:`StuckDetector` is called by the supervisor with each sample's
volts (:mod:`hydro_daq.safety`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["repeat_limit", "StuckDetector", "STUCK_FALSE_ALARM", "MAX_REPEATS"]

STUCK_FALSE_ALARM = 1e-12
"""Probability per sample and channel that a live channel trips (the default)."""

MAX_REPEATS = 50
"""The most repeats a check may need: 50 samples = 50 ms at 1 kHz, the detection promise
(a channel that would need more is too quiet to check)."""


def repeat_limit(noise_std_V: float, step_V: float, *,
                 false_alarm: float = STUCK_FALSE_ALARM,
                 max_repeats: int = MAX_REPEATS) -> int | None:
    """How many equal readings in a row mean the input is stuck; ``None``: no check.

    Parameters
    ----------
    noise_std_V
        Standard deviation of the input's noise at the card [V].
    step_V
        The card's code step (one LSB) [V].
    false_alarm
        Largest probability that a live channel gives that many equal readings.
    max_repeats
        The largest limit returned (beyond it: ``None``).

    Returns
    -------
    int or None
        ``N >= 2``, or ``None`` when the noise is below one code step or ``N`` would
        exceed ``max_repeats``.
    """
    if not (noise_std_V >= step_V > 0) or not 0 < false_alarm < 1:
        return None
    p_code = step_V / (math.sqrt(2.0 * math.pi) * noise_std_V)  # <= 0.4 here
    n = 1 + math.ceil(math.log(false_alarm) / math.log(p_code))
    return n if n <= max_repeats else None


_ANY = (-math.inf, math.inf)  # the span of an input without one: every reading judged


class StuckDetector:
    """Counts equal readings in a row per input (see the module docstring).

    Parameters
    ----------
    limits
        Input signal name -> ``N`` (:func:`repeat_limit`).
    span_V
        Input signal name -> ``(lo, hi)`` [V]: readings at or outside are not judged
        (the signal span less one code at each end); default: every reading judged.

    Attributes
    ----------
    repeats : dict[str, int]
        Readings in a row equal to the last one, per input (1 = it changed).
    """

    def __init__(self, limits: Mapping[str, int],
                 span_V: Mapping[str, tuple[float, float]] | None = None) -> None:
        self.limits = dict(limits)
        self.span = dict(span_V or {})
        #: (input, limit, span lo, span hi) of every input checked
        self._checks = tuple((name, limit, *self.span.get(name, _ANY))
                             for name, limit in self.limits.items())
        self.repeats: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._sample_ns: int | None = None

    def reset(self) -> None:
        """Forget the readings."""
        self.repeats.clear()
        self._last.clear()
        self._sample_ns = None

    def check(self, volts: Mapping[str, float], sample_ns: int | None = None) -> list[str]:
        """Take one sample's volts; a message per input that is stuck now. ``sample_ns``:
        the sample's time [ns]; the same sample judged again (a lockstep bridge judges
        each stale or future command at its pending sample) is not counted again."""
        again = sample_ns is not None and sample_ns == self._sample_ns
        self._sample_ns = sample_ns
        repeats, last = self.repeats, self._last
        out = []
        for name, limit, lo, hi in self._checks:
            v = volts.get(name)
            if v is None or not lo < v < hi:  # NaN, missing: the wire-break check's
                last.pop(name, None)
                repeats[name] = 0
                continue
            if again:
                n = repeats[name]
            else:
                n = repeats[name] = repeats.get(name, 0) + 1 if last.get(name) == v else 1
                last[name] = v
            if n >= limit:
                out.append(f"input {name} read {v:.4f} V {n} times in a row "
                           f"(a live channel of its noise: at most {limit - 1}): the sensor "
                           f"is stuck")
        return out
