"""Which command applies to which sample in lockstep, without ROS.

In lockstep the bridge sends sample ``k`` (stamp ``k * PERIOD_NS``) and waits; the rig
advances when the command stamped with that sample arrives. Every other command is
sorted by :func:`match_command`:

* **current**: stamped with the pending sample: applied (step, write, advance);
* **duplicate**: stamped within ``watchdog_timeout`` before the pending sample (a
  resend crossing the next sample, or a command the graph sent twice): ignored;
* **stale** (stamped earlier still) and **future** (stamped after the pending sample,
  which no controller has seen): judged by the supervisor at the pending sample, which
  refuses them (safe values; a trip beyond ``bad_command_limit``);
* **idle**: the run is not going (waiting for the graph, or ended): counted only.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Match", "match_command"]


class Match(str, Enum):
    """How a lockstep command relates to the pending sample."""

    CURRENT = "current"
    DUPLICATE = "duplicate"
    STALE = "stale"
    FUTURE = "future"
    IDLE = "idle"

    @property
    def judged(self) -> bool:
        """Whether the supervisor judges the command at the pending sample (and refuses it)."""
        return self in (Match.STALE, Match.FUTURE)


def match_command(stamp_ns: int, pending_ns: int, *, running: bool,
                  duplicate_window_ns: int) -> Match:
    """Sort a command by its stamp (see the module docstring).

    Parameters
    ----------
    stamp_ns
        The command's header stamp [ns].
    pending_ns
        Stamp of the sample sent and not yet answered, ``k * PERIOD_NS`` [ns].
    running
        Whether the run is going (``SampleLoop.state == "running"``).
    duplicate_window_ns
        Commands stamped in ``[pending_ns - duplicate_window_ns, pending_ns)`` are
        duplicates (``watchdog_timeout`` [ns]).
    """
    if not running:
        return Match.IDLE
    if stamp_ns == pending_ns:
        return Match.CURRENT
    if stamp_ns > pending_ns:
        return Match.FUTURE
    if stamp_ns >= pending_ns - duplicate_window_ns:
        return Match.DUPLICATE
    return Match.STALE
