"""The DAQ bridge's record of a run, for ``/diagnostics`` and the statistics file, without ROS.

:class:`RunRecord` counts what the node's cycles did (commands received, applied,
ignored, refused by reason, trips, watchdog holds, backend errors, outputs published),
keeps the wall clock and sample of the last command that reached the outputs, since
when the outputs have been safe, and the newest trip; :func:`diagnostic_status` is the
level and message of the bridge's diagnostic status.

Diagnostics (status ``hydro/daq``, every ``diagnostics_period`` and at once after a
transition or a trip): ``lifecycle``, ``supervisor``, ``trip_reason``, ``trip_message``,
``measurement_faults``, the volts on each output (``out_<signal>_V``), ``enable``,
``outputs_safe``, ``safe_since_wall_ns`` (wall clock of the first safe write since the
outputs last followed a command), ``last_command_wall_ns`` and ``last_command_sample_ns``
(wall clock and sample of the last new command that reached the outputs),
``trip_sample_ns`` and ``trip_wall_ns``, the counters, the loop statistics of
:class:`~hydro_msgs_py.sample_source.SampleLoop`, backend health (``backend_open``,
``backend_errors``, ``last_error``, the hardware watchdog) and ``last_transition`` /
``transition_count`` (why an arming was refused: the lifecycle service only answers
true or false).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from hydro_daq.bridge import Bridge, Cycle
from hydro_daq.bridge_config import hardware_watchdog_text
from hydro_daq.safety import Command, Event

__all__ = ["COUNTERS", "RunRecord", "applied", "bridge_values", "diagnostic_status",
           "node_diagnostics", "node_stats"]

#: The counters of a run, in the order of the diagnostics.
COUNTERS = ("commands_received", "commands_applied", "commands_ignored", "watchdog_holds",
            "backend_errors", "outputs_published")


def applied(cycle: Cycle, command: Command | None) -> bool:
    """Whether a new command reached the outputs in ``cycle`` (the supervisor let it
    through and neither refused it nor tripped)."""
    if command is None or not cycle.decision.commanded:
        return False
    return not any(ev.kind in ("bad_command", "trip") for ev in cycle.events)


@dataclass
class RunRecord:
    """What the bridge did since it was configured (see the module docstring).

    Attributes
    ----------
    counts : dict[str, int]
        The :data:`COUNTERS`.
    rejected : dict[str, int]
        Refused commands by :class:`~hydro_daq.safety.Reason` code.
    trip_info : dict[str, Any]
        The newest trip: ``reason``, ``message``, ``sample_ns``, ``wall_ns`` (empty: none).
    last_command_wall_ns, last_command_sample_ns : int
        Wall clock and sample of the last new command that reached the outputs [ns].
    safe_since_wall_ns : int
        Wall clock of the first safe write since the outputs last followed a command
        (0 while they follow one) [ns].
    max_response_ns : int
        Lockstep: the longest wall-clock wait for a command [ns].
    command_sources : str
        The command topic's publishers in the ROS graph, the armed one marked
        (:meth:`hydro_daq.cycle.BridgeCycle.graph_check`).
    """

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    rejected: dict[str, int] = field(default_factory=dict)
    trip_info: dict[str, Any] = field(default_factory=dict)
    last_command_wall_ns: int = 0
    last_command_sample_ns: int = 0
    safe_since_wall_ns: int = 0
    max_response_ns: int = 0
    command_sources: str = ""
    _was_safe: bool = True
    _trips_seen: int = 0

    def note_cycle(self, ns: int, cycle: Cycle, command: Command | None, wall_ns: int) -> bool:
        """Count the cycle of sample ``ns`` [ns] at wall clock ``wall_ns`` [ns]; True when
        its command reached the outputs."""
        ok = applied(cycle, command)
        if ok:
            self.counts["commands_applied"] += 1
            self.last_command_wall_ns = wall_ns
            self.last_command_sample_ns = ns
        if cycle.error is not None:
            self.counts["backend_errors"] += 1
        return ok

    def note_outputs(self, safe: bool, wall_ns: int) -> None:
        """The outputs were published; ``safe``: at their safe values with enables off."""
        self.counts["outputs_published"] += 1
        if safe and not self._was_safe:
            self.safe_since_wall_ns = wall_ns
        elif not safe:
            self.safe_since_wall_ns = 0
        self._was_safe = safe

    def note_events(self, events: Iterable[Event], trips: int,
                    wall_ns: int) -> tuple[list[tuple[str, str]], bool]:
        """Record the supervisor's events.

        Parameters
        ----------
        events
            Events of a cycle or a transition.
        trips
            The supervisor's trip counter now (a ``trip`` event of a trip already
            latched is not a new trip).
        wall_ns
            Wall clock now [ns].

        Returns
        -------
        lines : list of (str, str)
            What to log: (``error``/``warning``/``info``, message).
        new_trip : bool
            A new trip was recorded (publish the diagnostics soon).
        """
        lines: list[tuple[str, str]] = []
        new_trip = False
        for ev in events:
            reason = ev.reason.value if ev.reason else ""
            if ev.kind == "trip":
                if trips != self._trips_seen:
                    self._trips_seen = trips
                    self.trip_info = {"reason": reason, "message": ev.message,
                                      "sample_ns": ev.time_ns, "wall_ns": wall_ns}
                    lines.append(("error", f"TRIP {reason}: {ev.message} (outputs safe; "
                                           f"re-arm with `hydro daq arm`)"))
                    new_trip = True
            elif ev.kind == "bad_command":
                key = reason or "unknown"
                self.rejected[key] = self.rejected.get(key, 0) + 1
            elif ev.kind == "fault":
                lines.append(("warning", f"measurement fault ({reason}): {ev.message}"))
            elif ev.kind in ("armed", "disarmed", "reset", "fault_cleared"):
                lines.append(("info", f"supervisor: {ev.kind}"
                                      + (f" ({ev.message})" if ev.message else "")))
        return lines, new_trip

    def stats(self) -> dict[str, Any]:
        """Counters, ``max_response_ms``, ``command_sources``, ``rejected_<reason>`` and
        ``trip_<key>``."""
        out: dict[str, Any] = dict(self.counts)
        out["max_response_ms"] = self.max_response_ns / 1e6
        out["command_sources"] = self.command_sources
        out.update({f"rejected_{k}": v for k, v in self.rejected.items()})
        out.update({f"trip_{k}": v for k, v in self.trip_info.items()})
        return out


def diagnostic_status(state: str, *, configured: bool, trip: dict[str, Any], faults: str,
                      last_error: str) -> tuple[str, str]:
    """Level (``ok``, ``warn``, ``error``) and message of the bridge's diagnostic status.

    Parameters
    ----------
    state
        The supervisor's state (``unconfigured`` when there is no bridge).
    configured
        Whether the node has a bridge (lifecycle configured).
    trip
        :attr:`RunRecord.trip_info`.
    faults
        The measurement faults, comma separated.
    last_error
        The last configuration or backend error ("" : none).
    """
    if state == "tripped":
        return "error", f"tripped: {trip.get('reason', '')}: {trip.get('message', '')}"
    if not configured:
        if last_error:
            return "error", f"unconfigured: {last_error}"
        return "warn", "unconfigured"
    if state == "armed":
        return "ok", "armed"
    return "warn", "disarmed" + (f" (measurement faults: {faults})" if faults else "")


def bridge_values(bridge: Bridge | None, record: RunRecord, *,
                  hardware: bool) -> tuple[dict[str, Any], str]:
    """The bridge's and the run record's keys of the diagnostics, and the supervisor's state.

    Parameters
    ----------
    bridge
        The configured bridge (``None``: unconfigured).
    record
        The run record.
    hardware
        The nidaqmx backend (the hardware id names the card).

    Returns
    -------
    values : dict
        ``supervisor`` (``unconfigured`` without a bridge), ``measurement_faults``, the
        trip (while tripped), the last command's and safe-since wall clocks; with a
        bridge also ``out_<signal>_V`` [V], ``enable``, ``outputs_safe``, ``backend_open``,
        the hardware watchdog, and ``hardware_id`` (the card and device on hardware).
    state : str
        The supervisor's state.
    """
    state, faults, values = "unconfigured", "", {}
    if bridge is not None:
        sup, cmap = bridge.supervisor, bridge.config.channel_map
        state = sup.state.value
        faults = ", ".join(r.value for r in sup.measurement_faults)
        values = {f"out_{n}_V": f"{v:.4f}" for n, v in bridge.volts.items()}
        values.update(enable=bridge.enabled, outputs_safe=bridge.outputs_safe,
                      backend_open=bridge.backend.is_open)
        if hasattr(bridge.backend, "watchdog_expired"):
            values["hardware_watchdog_expired"] = bridge.backend.watchdog_expired
        values["hardware_watchdog"] = hardware_watchdog_text(cmap)
        if hardware:
            values["hardware_id"] = f"{cmap.card.model} {cmap.device}"
    trip = record.trip_info if state == "tripped" else {}
    values.update({"supervisor": state, "measurement_faults": faults,
                   "trip_reason": trip.get("reason", ""), "trip_message": trip.get("message", ""),
                   "last_command_wall_ns": record.last_command_wall_ns,
                   "last_command_sample_ns": record.last_command_sample_ns,
                   "safe_since_wall_ns": record.safe_since_wall_ns})
    return values, state


def node_stats(base: dict[str, Any], loop_stats: dict[str, Any] | None, record: RunRecord,
               bridge: Bridge | None) -> dict[str, Any]:
    """The node's statistics (``stats_file``, diagnostics): ``base`` (mode, backend), the
    sample loop's (as the plant's; ``None``: unconfigured), the run record's counters and
    the supervisor's state and counts."""
    out = dict(base)
    if loop_stats is not None:
        out.update(loop_stats)
    out.update(record.stats())
    if bridge is not None:
        sup = bridge.supervisor
        out.update({"supervisor": sup.state.value, "trips": sup.counters["trips"],
                    "bad_commands": sup.counters["bad_commands"]})
    return out


def node_diagnostics(values: dict[str, Any], bridge: Bridge | None, record: RunRecord, *,
                     hardware: bool, last_error: str, last_transition: str,
                     transition_count: int, hardware_id: str
                     ) -> tuple[str, str, dict[str, Any], str]:
    """The node's diagnostics from its ``values`` (lifecycle, statistics): (level, message,
    every value with the bridge's keys (:func:`bridge_values`) and the transitions', the
    hardware id: the backend's, else ``hardware_id``)."""
    keys, state = bridge_values(bridge, record, hardware=hardware)
    values.update(keys, last_error=last_error, last_transition=last_transition,
                  transition_count=transition_count)
    level, message = diagnostic_status(
        state, configured=bridge is not None, faults=values["measurement_faults"],
        trip=record.trip_info if state == "tripped" else {}, last_error=last_error)
    return level, message, values, values.pop("hardware_id", hardware_id)
