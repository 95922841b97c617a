"""The host's steal time: CPU time the hypervisor gave to other guests.

On a virtual machine a realtime loop can miss its deadlines although the guest looks
idle: the hypervisor ran someone else. Linux counts that time as *steal*, the 8th
field of the ``cpu`` line of ``/proc/stat`` (after user, nice, system, idle, iowait,
irq, softirq; in jiffies, USER_HZ). :class:`StealMeter` reports the steal of an
interval as a fraction of all the CPU time (the first eight fields, summed over the
CPUs) that elapsed in it; the campaign puts it next to a realtime scenario's timing
(``host_steal_fraction`` in the report's details).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["cpu_jiffies", "steal_fraction", "StealMeter"]

PROC_STAT = Path("/proc/stat")


def cpu_jiffies(text: str | None = None) -> tuple[int, int]:
    """``(steal, elapsed)`` jiffies since boot from the ``cpu`` line of ``/proc/stat``.

    Parameters
    ----------
    text
        The file's text (default: read it). ``elapsed`` is the sum of its first eight
        fields (guest time is already in user); ``(0, 0)`` when there is no such line
        or no file (not Linux).
    """
    if text is None:
        try:
            text = PROC_STAT.read_text(encoding="ascii")
        except OSError:
            return 0, 0
    for line in text.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu":
            values = [int(v) for v in fields[1:9]]
            values += [0] * (8 - len(values))  # kernels before 2.6.11 have no steal field
            return values[7], sum(values)
    return 0, 0


def steal_fraction(before: tuple[int, int], after: tuple[int, int]) -> float | None:
    """Steal over an interval as a fraction of its elapsed CPU time (``None``: unknown)."""
    elapsed = after[1] - before[1]
    if elapsed <= 0:
        return None
    return (after[0] - before[0]) / elapsed


class StealMeter:
    """The steal fraction from construction to :meth:`read` (see the module docstring)."""

    def __init__(self) -> None:
        self.start = cpu_jiffies()

    def read(self) -> dict[str, float | int | None]:
        """``host_steal_fraction`` [0-1] and the jiffies it comes from, since the start."""
        now = cpu_jiffies()
        return {"host_steal_fraction": steal_fraction(self.start, now),
                "host_steal_jiffies": now[0] - self.start[0],
                "host_elapsed_jiffies": now[1] - self.start[1]}
