"""Pairing the estimate with the reference: which pair a command is computed from.

The controller computes the command of a sample from the estimate ``[x [mm],
x_dot [mm/s], p_L [MPa]]`` and the reference of that sample (Eq. (4.27), (4.69)), both
stamped with the sample's time [ns]. :class:`Pairing` decides, for every input, whether
a command is due and from which pair, or why not (:class:`Verdict`):

* ``lockstep``: the estimate and the reference of the same stamp, whichever comes
  second completes the pair; inputs older than a computed pair are forgotten (their
  partner can only come stale).
* ``realtime``: every estimate with the newest reference (zero-order hold); estimates
  before the first reference are not used.
* open loop: every reference is the drive voltage and is paired with no estimate
  (NaN); estimates are not used.

An input stamped at or before the last pair is stale and counted, except a resend of
the last pair's input (the estimate; in open loop the reference), which asks for the
last command again. A reference in the wrong unit (a voltage in closed loop, a position
in open loop) is counted and dropped. A non-finite estimate is counted and still used
(the law turns it into no motion).

Plain Python (no rclpy): the controller node feeds it the decoded messages and computes
what it pairs.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

__all__ = ["COUNTERS", "OPEN_LOOP_UNIT", "Pair", "Pairing", "Verdict"]

COUNTERS = ("commands", "stale_inputs", "wrong_reference_unit", "invalid_estimates")
OPEN_LOOP_UNIT = "V"  # the unit of an open-loop reference (a drive voltage)
NO_ESTIMATE = (math.nan, math.nan, math.nan)

EstimateValues = tuple[float, float, float]


class Verdict(enum.Enum):
    """Why an input gave no pair."""

    RESEND = "resend"  #: the last pair's input again: send the last command again
    STALE = "stale"  #: at or before the last pair (counted)
    WRONG_UNIT = "wrong_unit"  #: a reference in the other loop's unit (counted)
    WAITING = "waiting"  #: lockstep: kept until its partner of the same stamp arrives
    HELD = "held"  #: realtime: the newest reference, held for the next estimates
    UNUSED = "unused"  #: an estimate in open loop, or before the first reference


class Pair(NamedTuple):
    """The inputs of one command.

    Attributes
    ----------
    ns : int
        Sample time of the command [ns] (the estimate's stamp; open loop: the reference's).
    reference : float
        Position reference [mm], or the drive voltage [V] in open loop.
    estimate : tuple of float
        ``(x [mm], x_dot [mm/s], p_L [MPa])``; NaN in open loop.
    """

    ns: int
    reference: float
    estimate: EstimateValues


class Pairing:
    """Pairs estimates with references by stamp (see the module docstring).

    Parameters
    ----------
    lockstep : bool
        ``True``: pair equal stamps; ``False``: hold the newest reference.
    open_loop : bool
        The reference is a drive voltage and the only input of a command.

    Attributes
    ----------
    counts : dict of str to int
        The counters of :data:`COUNTERS` (published on /diagnostics): ``commands`` =
        pairs given.
    last_ns : int
        Stamp of the last pair [ns] (-1 before the first).
    """

    def __init__(self, *, lockstep: bool, open_loop: bool) -> None:
        self.lockstep = lockstep
        self.open_loop = open_loop
        self.last_ns = -1
        self.latest_reference: float | None = None
        self._estimates: dict[int, EstimateValues] = {}
        self._references: dict[int, float] = {}
        self.counts = dict.fromkeys(COUNTERS, 0)

    @property
    def waiting(self) -> int:
        """Lockstep inputs kept for their partner."""
        return len(self._estimates) + len(self._references)

    def on_estimate(self, ns: int, estimate: EstimateValues) -> Pair | Verdict:
        """Take the estimate ``(x, x_dot, p_L)`` of sample ``ns`` [ns]."""
        if ns <= self.last_ns:
            return self._old(ns, resend=True)
        if not all(math.isfinite(v) for v in estimate):
            self.counts["invalid_estimates"] += 1  # the law turns it into no motion
        if self.open_loop:
            return Verdict.UNUSED
        if self.lockstep:
            self._estimates[ns] = estimate
            return self._match(ns)
        if self.latest_reference is None:
            return Verdict.UNUSED
        return self._pair(ns, self.latest_reference, estimate)

    def on_reference(self, ns: int, value: float, unit: str) -> Pair | Verdict:
        """Take the reference of sample ``ns`` [ns]: ``value`` [mm] or [V] (``unit``)."""
        if (unit == OPEN_LOOP_UNIT) != self.open_loop:
            self.counts["wrong_reference_unit"] += 1
            return Verdict.WRONG_UNIT
        if ns <= self.last_ns:
            return self._old(ns, resend=self.open_loop)
        self.latest_reference = value
        if self.open_loop:
            return self._pair(ns, value, NO_ESTIMATE)
        if self.lockstep:
            self._references[ns] = value
            return self._match(ns)
        return Verdict.HELD

    def _old(self, ns: int, *, resend: bool) -> Verdict:
        if resend and ns == self.last_ns and self.counts["commands"]:
            return Verdict.RESEND
        self.counts["stale_inputs"] += 1
        return Verdict.STALE

    def _match(self, ns: int) -> Pair | Verdict:
        estimates, references = self._estimates, self._references
        if ns not in estimates or ns not in references:
            return Verdict.WAITING
        pair = self._pair(ns, references.pop(ns), estimates.pop(ns))
        for d in (estimates, references):
            # the older ones, from the front: a publisher's stamps come in order (a resent
            # stamp keeps its place), and a straggler is reached once those before it go;
            # not a scan of the references' lead window (200 of them) at every sample
            while d:
                t = next(iter(d))
                if t >= ns:
                    break
                del d[t]
        return pair

    def _pair(self, ns: int, reference: float, estimate: EstimateValues) -> Pair:
        self.last_ns = ns
        self.counts["commands"] += 1
        return Pair(ns, reference, estimate)
