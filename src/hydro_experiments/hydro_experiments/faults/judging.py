"""Small judgements the scenarios share: supervisor states from a DAQ status, safe
outputs, counters, gap-free stamps, a log's error line, and the pump run they start."""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hydro_analysis.runconfig import RunConfig, run_config
from hydro_experiments.faults.harness import MS
from hydro_experiments.faults.results import Checks

__all__ = ["is_armed", "is_tripped", "wait_armed", "is_safe", "int_field", "increase", "rss_kib",
           "gap_free_prefix", "first_line", "pump_config", "outputs_after", "check_safe_from_trip",
           "recorder_written", "recorder_idle"]

_WRITTEN = re.compile(r"status: (\d+) messages written")


def is_armed(min_sample_s: float) -> Callable[[dict[str, Any]], bool]:
    return lambda s: (s.get("supervisor") == "armed"
                      and float(s.get("sample_time_s", 0)) >= min_sample_s)


def is_tripped(s: dict[str, Any]) -> bool:
    return s.get("supervisor") == "tripped"


def wait_armed(probe: Any, min_sample_s: float) -> dict[str, Any]:
    """The first DAQ status with ``min_sample_s`` [s] of armed sample time, or tripped."""
    return probe.wait_for(lambda s: is_armed(min_sample_s)(s) or is_tripped(s), 120,
                          f"an armed run ({min_sample_s:g} s of samples)")


STALL_RETRIES = 3  #: realtime: re-arms after a trip the machine caused before the fault


def rearm() -> int:
    """Re-arm the bridge (deactivate, activate) in this process, cheaper on a loaded
    machine than ``hydro daq arm``; the wall time [ns] it was re-armed at."""
    import time

    from hydro_experiments.daq_client import DaqClient

    with DaqClient("/daq", timeout=30) as client:
        client.change("deactivate")
        client.change("activate")
    return time.time_ns()


def wait_rearmed(probe: Any, since_ns: int, min_sample_s: float = 0.0) -> dict[str, Any]:
    """The first status after ``since_ns`` with commands reaching the re-armed outputs
    (and ``min_sample_s`` of armed samples), or tripped again."""
    return probe.wait_for(lambda s: (s["supervisor"] == "armed" and int(
        s["last_command_wall_ns"]) > since_ns and is_armed(min_sample_s)(s))
        or is_tripped(s), 120, "the re-armed run", since_ns=since_ns)


def armed_despite_stalls(probe: Any, min_sample_s: float, *,
                         retries: int = STALL_RETRIES) -> tuple[dict[str, Any], list[str]]:
    """The first status with ``min_sample_s`` of armed samples. A trip before it is the
    machine's stall (a descheduled stand-in or controller), not the scenario's subject:
    the bridge is re-armed, up to ``retries`` times. The status and the stalls' trip
    messages."""
    status = wait_armed(probe, min_sample_s)
    stalls: list[str] = []
    while status["supervisor"] != "armed" and len(stalls) < retries:
        stalls.append(status.get("trip_message", ""))
        status = wait_rearmed(probe, rearm(), min_sample_s)
    return status, stalls


def is_safe(volts: Sequence[float]) -> bool:
    """An outputs message (analog volts..., enable) at the safe values: every shipped
    channel map's analog outputs are safe at 0 V, and the enable is off."""
    return all(v == 0.0 for v in volts)


def int_field(status: Mapping[str, Any] | None, key: str) -> int:
    if not status:
        return 0
    try:
        return int(float(status.get(key, 0)))
    except (TypeError, ValueError):
        return 0


def increase(before: Mapping[str, Any] | None, after: Mapping[str, Any] | None,
             key: str) -> int:
    """How much the counter ``key`` of a status grew from ``before`` to ``after``."""
    return int_field(after, key) - int_field(before, key)


def rss_kib(pid: int, field: str = "VmRSS") -> int:
    """A resident-memory figure of a process [KiB] from Linux ``/proc/<pid>/status``:
    ``VmRSS`` (all of it), ``RssAnon`` (the private heap and stacks, where a leak shows),
    ``RssFile`` (library pages read in as new code runs) or ``RssShmem`` (shared memory:
    the DDS transport's segments, paged in as they are first written); 0 if unknown."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def gap_free_prefix(stamps: np.ndarray) -> tuple[bool, int]:
    """Whether the distinct stamps are ``0, 1 ms, ..., (n-1) ms``; ``n``."""
    unique = np.unique(np.asarray(stamps, dtype=np.int64))
    n = len(unique)
    return bool(n > 0 and np.array_equal(unique, np.arange(n, dtype=np.int64) * MS)), n


def first_line(text: str, needle: str = "error") -> str:
    for line in text.splitlines():
        if needle in line:
            return line.strip()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return lines[-1].strip() if lines else ""


def pump_config(reference: str = "sine", *, seed: int = 1, **kw: Any) -> RunConfig:
    return run_config(mode="pump", reference=reference, duration=100.0, seed=seed, **kw)



def outputs_after(probe: Any, stamp_ns: int) -> list[tuple[int, Any, Any, int]]:
    """The outputs messages a probe received for samples after ``stamp_ns`` [ns]
    (``(stamp, names, volts, received)`` tuples)."""
    with probe.lock:
        return [o for o in probe.outputs if o[0] > stamp_ns]


def check_safe_from_trip(c: Checks, tripped: Mapping[str, Any], before: Sequence[Any],
                         later: Sequence[Any]) -> None:
    """The checks of a trip that made the outputs safe: its status says so (enables off),
    the outputs messages ``before`` the trip's sample were commanded (not all safe), and
    every one from it on (``later``) is safe."""
    c.check(tripped["outputs_safe"] == "True" and tripped["enable"] == "False",
            "status: outputs safe, enables off")
    c.check(bool(before) and not all(is_safe(o[2]) for o in before),
            "the outputs were commanded before the fault")
    c.check(bool(later) and all(is_safe(o[2]) for o in later),
            "every output from the trip's sample on is safe")


def recorder_written(text: str) -> list[int]:
    """The messages written of every status line of a recorder's log (``status_period``)."""
    return [int(n) for n in _WRITTEN.findall(text)]


def recorder_idle(text: str, *, lines: int, below: int = 25) -> bool:
    """Whether the recorder's last ``lines`` status intervals each wrote fewer than
    ``below`` messages: it is not draining a 1 kHz backlog (only the graph's
    diagnostics come in)."""
    counts = recorder_written(text)[-(lines + 1):]
    return len(counts) == lines + 1 and all(b - a < below
                                            for a, b in zip(counts, counts[1:], strict=False))
