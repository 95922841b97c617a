"""The wall-clock command watchdog of the lockstep clock, without threads or ROS.

In lockstep (``clock: lockstep``, sim backend) sample time stands still while the
bridge waits for the command of the sample it sent, so the supervisor's own watchdog
(:class:`hydro_daq.safety.Supervisor`, on the sample clock) cannot see a dead
controller. A wall-clock thread of the node asks :meth:`LockstepWatchdog.decide` what
to do and acts on the answer:

* ``watchdog_timeout`` of wall-clock silence (no command for the sample sent) after a
  command was accepted since arming: **hold** — safe outputs and the enables off at
  once, once per silence;
* ``lockstep_trip_timeout`` of silence: **trip** — a ``command_timeout`` trip latches.

A command that arrives between the two (a slow graph, not a dead one) is applied
normally and releases the hold: the simulated rig only advances on a command, which
rewrites the outputs, so a hold changes nothing the plant sees and slow runs stay
deterministic. When the controller dies, the outputs are safe within
``watchdog_timeout`` either way, the run stops advancing, and the trip follows.
Before the first command after arming there is no hold (the graph may still be
starting; the supervisor's sample-clock watchdog covers realtime).

The thread asks for SCHED_FIFO priority (:func:`realtime_priority`, best effort) so
that a loaded machine does not delay it.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from hydro_daq.errors import SafetyError

__all__ = ["Action", "WatchdogDecision", "LockstepWatchdog", "realtime_priority",
           "run_watchdog"]

#: Wait of the thread while nothing is watched [ns].
IDLE_WAIT_NS = 5_000_000
#: Shortest wait of the thread [ns] (no busy loop at a deadline).
MIN_WAIT_NS = 100_000
#: A step that ends this much after it was due is reported (:func:`run_watchdog`) [ns],
#: the first this many times.
LATE_NS = 50_000_000
LATE_REPORTS = 10


class Action(str, Enum):
    """What the watchdog thread does now."""

    NONE = "none"
    HOLD = "hold"  # safe outputs, enables off (the trip is not latched)
    TRIP = "trip"  # latch a command_timeout trip (safe outputs first)


@dataclass(frozen=True)
class WatchdogDecision:
    """The answer of :meth:`LockstepWatchdog.decide`.

    Attributes
    ----------
    action : Action
    wait_ns : int
        How long the thread may sleep before it asks again [ns]: until the next
        deadline, never longer than ``timeout_ns`` (a sample sent while it sleeps has its
        deadline after the next wake-up) nor shorter than ``MIN_WAIT_NS``.
    silent_ns : int
        Wall-clock time since the sample was sent [ns] (0 while nothing is watched).
    """

    action: Action
    wait_ns: int
    silent_ns: int = 0


@dataclass(frozen=True)
class LockstepWatchdog:
    """The lockstep command watchdog's rule (see the module docstring).

    Parameters
    ----------
    timeout_ns
        ``watchdog_timeout``: silence after which the outputs are held safe [ns].
    trip_timeout_ns
        ``lockstep_trip_timeout``: silence after which a ``command_timeout`` trip
        latches [ns].
    """

    timeout_ns: int
    trip_timeout_ns: int

    def __post_init__(self) -> None:
        for name in ("timeout_ns", "trip_timeout_ns"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise SafetyError(f"{name} = {value!r} is out of range (allowed: an integer "
                                  f"> 0 [ns])")

    @classmethod
    def from_seconds(cls, watchdog_timeout: float,
                     lockstep_trip_timeout: float) -> LockstepWatchdog:
        """From the node parameters ``watchdog_timeout`` and ``lockstep_trip_timeout`` [s]."""
        return cls(int(round(watchdog_timeout * 1e9)), int(round(lockstep_trip_timeout * 1e9)))

    def decide(self, now_ns: int, since_ns: int, *, watching: bool,
               held: bool) -> WatchdogDecision:
        """What to do at wall-clock time ``now_ns``.

        Parameters
        ----------
        now_ns
            Wall-clock (monotonic) time now [ns].
        since_ns
            Wall-clock time the current sample was sent, i.e. since when its command is
            awaited [ns].
        watching
            The run is going, the supervisor armed and a command was accepted since
            arming; otherwise nothing is watched (``Action.NONE``).
        held
            The outputs are already held for this silence (no second hold).
        """
        if not watching:
            return self._decision(Action.NONE, IDLE_WAIT_NS)
        silent = now_ns - since_ns
        if silent >= self.trip_timeout_ns:
            return self._decision(Action.TRIP, IDLE_WAIT_NS, silent)
        if silent >= self.timeout_ns:
            action = Action.NONE if held else Action.HOLD
            return self._decision(action, self.trip_timeout_ns - silent, silent)
        return self._decision(Action.NONE, self.timeout_ns - silent, silent)

    def _decision(self, action: Action, wait_ns: int, silent_ns: int = 0) -> WatchdogDecision:
        return WatchdogDecision(action, max(min(wait_ns, self.timeout_ns), MIN_WAIT_NS),
                                silent_ns)

    def trip_message(self, k: int, silent_ns: int, *, clock: str = "lockstep") -> str:
        """The message of the ``command_timeout`` trip for sample ``k`` (``clock``: what
        the message starts with)."""
        return (f"{clock}: no command for sample {k} within {silent_ns / 1e6:.0f} ms of "
                f"wall-clock time (allowed: < {self.trip_timeout_ns / 1e6:g} ms; outputs safe "
                f"after {self.timeout_ns / 1e6:g} ms)")


def realtime_priority(priority: int = 10) -> bool:
    """Linux: the calling thread to SCHED_FIFO (best effort; needs root or CAP_SYS_NICE)
    so that a busy machine cannot delay the wall-clock watchdog; True when granted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return False
    return True


def run_watchdog(step: Callable[[], int], stop: threading.Event, *,
                 warn: Callable[[str], None] | None = None,
                 watched: Callable[[], bool] = lambda: True, late_ns: int = LATE_NS,
                 reports: int = LATE_REPORTS, clock: Callable[[], int] = time.monotonic_ns,
                 wait: Callable[[float], object] | None = None) -> None:
    """The body of the watchdog thread: SCHED_FIFO if granted (:func:`realtime_priority`),
    then ``step()`` (ask and act; the wait until the next ask [ns]) until ``stop``.

    A step that ends more than ``late_ns`` after it was due while ``watched()`` (the
    outputs depended on it) is reported to ``warn``, the first ``reports`` of them: how
    late the thread woke (the machine or the interpreter lock held it) and how long the
    step took (the node's lock held elsewhere), so that a late hold says why in the
    node's log. ``clock`` [ns] and ``wait`` [s] (default ``stop.wait``) are the thread's
    time and sleep.
    """
    realtime_priority()
    sleep = stop.wait if wait is None else wait
    due, late = clock(), 0
    while not stop.is_set():
        woke = clock()
        wait_ns = step()
        done = clock()
        if warn is not None and done - due > late_ns and late < reports and watched():
            late += 1
            warn(f"watchdog: a step ended {(done - due) / 1e6:.0f} ms after it was due: the "
                 f"thread woke {(woke - due) / 1e6:.1f} ms late (the machine or the interpreter "
                 f"lock), the step took {(done - woke) / 1e6:.1f} ms (the node's lock)"
                 + (" (no more of these are logged)" if late == reports else ""))
        due = done + wait_ns
        sleep(wait_ns * 1e-9)
