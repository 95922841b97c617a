"""Assembling the filter's samples from the measurement topics and the command.

The estimator receives the three measured channels of a sample (rod position ``x``
[mm], chamber pressures ``p_A``, ``p_B`` [MPa], the ``z`` of Eq. (4.110)) as separate
messages stamped with the sample's time [ns], and the actuator command of each sample
(pump speeds [n1, n2] [rev/s], or the spool command [V]). The filter predicts with the
command of the previous sample and updates with the sample (Eq. (4.5)):
:class:`SampleAssembler` says when a sample is ready for that step, and with which
command.

* ``lockstep``: a sample is ready once all three channels and the command of the
  previous filtered sample have arrived, in stamp order; nothing is guessed.
* ``realtime``: a sample is ready once its three channels have arrived, with the
  newest command (zero-order hold); a sample still incomplete when a newer one is
  complete is released with its missing channels as NaN (a partial update).

Rejected inputs never reach the filter's state and are counted (:attr:`counts`):

* a channel stamped at or before the last released sample is stale, except the
  position channel of the last released sample itself, which is the plant's resend
  (:attr:`Verdict.RESEND`: the last estimate is published again);
* a channel received twice for a stamp is a duplicate (the first one wins); a
  non-finite value is kept as NaN (left out of the update by the filter);
* a command is invalid when not finite; from the future when its stamp is newer than
  every channel received (a controller computes the command of a sample from that
  sample's estimate); a duplicate when its stamp equals the newest command's; stale
  when older than the newest command or than the last released sample.

This module is plain Python (no rclpy): the estimator node feeds it the decoded
messages and filters what it releases.
"""

from __future__ import annotations

import enum
import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["CHANNELS", "COUNTERS", "Sample", "SampleAssembler", "Verdict"]

CHANNELS = 3  # x, p_A, p_B
ALL_CHANNELS = (1 << CHANNELS) - 1
COUNTERS = ("samples", "stale_samples", "duplicate_channels", "incomplete_samples",
            "invalid_commands", "dropped_pending", "stale_commands", "future_commands",
            "duplicate_commands")


def _finite(command: Any) -> bool:
    """Every value of a command (a float or a sequence of them) finite; plain Python,
    which on one or two values is several times faster than ``np.all(np.isfinite())``."""
    if isinstance(command, (float, int)):
        return math.isfinite(command)
    return all(math.isfinite(v) for v in command)


class Verdict(enum.Enum):
    """What became of one input (a channel value or a command)."""

    ACCEPTED = "accepted"
    RESEND = "resend"  #: the position channel of the last released sample again
    STALE = "stale"
    DUPLICATE = "duplicate"
    FUTURE = "future"
    INVALID = "invalid"


class Sample(NamedTuple):
    """A sample ready for one filter step.

    Attributes
    ----------
    ns : int
        Sample time [ns] (the channels' header stamp).
    z : (3,) array
        ``[x [mm], p_A [MPa], p_B [MPa]]`` (Eq. (4.110)); NaN where a channel is missing
        or was not finite.
    command : array or float
        The model input of the prediction: pump speeds ``[n1, n2]`` [rev/s] or the spool
        command [V] (the previous sample's, or the newest in ``realtime``).
    complete : bool
        All three channels arrived (``False``: a partial update, ``realtime`` only).
    """

    ns: int
    z: NDArray[np.float64]
    command: Any
    complete: bool


class SampleAssembler:
    """Collects channels and commands by stamp and releases samples in stamp order.

    Parameters
    ----------
    lockstep : bool
        ``True``: wait for the previous sample's command; ``False`` (real time):
        zero-order hold on the newest command, partial samples released.
    max_pending : int
        Samples (and, in lockstep, commands) kept while waiting; when a new stamp
        arrives with this many pending, the oldest pending sample is dropped and counted.
    initial_command : array or float
        The command before any was received (the first sample's prediction input).

    Attributes
    ----------
    counts : dict of str to int
        The counters of :data:`COUNTERS` (published on /diagnostics): ``samples``
        released, inputs rejected by kind, ``incomplete_samples`` released partial,
        ``dropped_pending`` samples dropped from a full queue.
    last_ns : int or None
        Stamp of the last released sample [ns].
    newest_sample_ns : int or None
        Newest stamp of any channel accepted [ns].
    newest_command_ns : int or None
        Newest stamp of a command accepted [ns].
    """

    def __init__(self, *, lockstep: bool, max_pending: int, initial_command: Any) -> None:
        self.lockstep = lockstep
        self.max_pending = max_pending
        self.latest_command: Any = initial_command
        # stamp -> [x, p_a, p_b, bit mask of the channels received]
        self._pending: dict[int, list[Any]] = {}
        self._commands: dict[int, Any] = {}  # lockstep: stamp -> command
        self.last_ns: int | None = None
        self.newest_sample_ns: int | None = None
        self.newest_command_ns: int | None = None
        self.counts = dict.fromkeys(COUNTERS, 0)

    @property
    def pending(self) -> int:
        """Samples waiting for their channels or their command."""
        return len(self._pending)

    def add_channel(self, ns: int, channel: int, value: float) -> Verdict:
        """Take channel ``channel`` (0: x [mm], 1: p_A, 2: p_B [MPa]) of sample ``ns`` [ns]."""
        if self.last_ns is not None and ns <= self.last_ns:
            if ns == self.last_ns and channel == 0:
                return Verdict.RESEND  # the plant resent its sample: pass the resend on
            self.counts["stale_samples"] += 1
            return Verdict.STALE
        if self.newest_sample_ns is None or ns > self.newest_sample_ns:
            self.newest_sample_ns = ns
        row = self._pending.get(ns)
        if row is None:
            if len(self._pending) >= self.max_pending:
                self._pending.pop(min(self._pending))
                self.counts["dropped_pending"] += 1
            row = self._pending[ns] = [math.nan, math.nan, math.nan, 0]
        if row[CHANNELS] & (1 << channel):
            self.counts["duplicate_channels"] += 1  # a resent sample
            return Verdict.DUPLICATE
        row[channel] = value if math.isfinite(value) else math.nan
        row[CHANNELS] |= 1 << channel
        return Verdict.ACCEPTED

    def add_command(self, ns: int, command: Any) -> Verdict:
        """Take the actuator command stamped ``ns`` [ns] (pump speeds or spool command)."""
        if not _finite(command):  # the drive cannot execute it: no model input
            self.counts["invalid_commands"] += 1
            return Verdict.INVALID
        if self.newest_sample_ns is None or ns > self.newest_sample_ns:
            self.counts["future_commands"] += 1
            return Verdict.FUTURE
        newest = self.newest_command_ns
        if newest is not None and ns <= newest:
            if ns == newest:
                self.counts["duplicate_commands"] += 1
                return Verdict.DUPLICATE
            self.counts["stale_commands"] += 1
            return Verdict.STALE
        if self.last_ns is not None and ns < self.last_ns:
            self.counts["stale_commands"] += 1
            return Verdict.STALE
        self.newest_command_ns = ns
        self.latest_command = command
        if self.lockstep:
            self._commands[ns] = command
            if len(self._commands) > self.max_pending:
                self._commands.pop(min(self._commands))
        return Verdict.ACCEPTED

    def pop_ready(self) -> Sample | None:
        """The oldest pending sample if it is ready (it is then released), else ``None``.

        Call until ``None`` after every input: samples come out in stamp order, each once.
        """
        pending = self._pending
        if not pending:
            return None
        ns = min(pending)
        row = pending[ns]
        complete = row[CHANNELS] == ALL_CHANNELS
        if self.lockstep:
            if not complete:
                return None
            if self.last_ns is None:
                command = self.latest_command
            elif self.last_ns in self._commands:
                command = self._commands.pop(self.last_ns)
            else:
                return None  # the previous sample's command is still on its way
        else:
            if not complete and not any(r[CHANNELS] == ALL_CHANNELS
                                        for t, r in pending.items() if t > ns):
                return None
            if not complete:
                self.counts["incomplete_samples"] += 1
            command = self.latest_command
        del pending[ns]
        return self._release(ns, row, command, complete)

    def _release(self, ns: int, row: list[Any], command: Any, complete: bool) -> Sample:
        self.last_ns = ns
        self.counts["samples"] += 1
        for t in [t for t in self._commands if t < ns]:
            del self._commands[t]
        return Sample(ns, np.array(row[:CHANNELS]), command, complete)
