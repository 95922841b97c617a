"""The DAQ bridge's per-sample loop, without ROS: one :class:`BridgeCycle` per configuration.

:class:`BridgeCycle` holds the :class:`~hydro_daq.bridge.Bridge` (backend, calibration,
supervisor) and the :class:`~hydro_daq.health.RunRecord` of the run, and does what the
node's sample loop does each sample; the node (:mod:`hydro_daq.node`) only turns topics,
timers and threads into these calls and publishes through the :class:`Hooks` it gives:

* **realtime** (:meth:`BridgeCycle.realtime_sample`): read the card (volts -> units),
  publish the measurements, inject due simulated faults, take the newest command
  (:meth:`BridgeCycle.offer`), let the supervisor decide and write the card;
* **lockstep** (:meth:`BridgeCycle.lockstep_command`, :meth:`BridgeCycle.lockstep_apply`,
  :meth:`BridgeCycle.judge`): the command of the pending sample steps and writes, then
  the simulated rig advances one sample; stale and future commands are judged (and
  refused) at the pending sample (:mod:`hydro_daq.lockstep`);
* after every cycle (:meth:`BridgeCycle.after_cycle`): the run record, the outputs
  topic, the supervisor's events logged (a new trip: the diagnostics soon);
* a backend read error (:meth:`BridgeCycle.read_error`) trips ``daq_fault``; after
  ``MAX_READ_ERRORS`` in a row the loop is stopped;
* the lockstep wall-clock watchdog's actions (:meth:`BridgeCycle.watchdog_step`, the rule
  of :mod:`hydro_daq.watchdog`): hold the outputs safe, then trip ``command_timeout``;
* one command source (:mod:`hydro_daq.sources`): armed with one publisher, every step
  of an armed bridge first counts the command subscription's matched publishers (a
  second one trips ``multiple_command_sources`` before its command could be applied),
  and :meth:`BridgeCycle.graph_check` (10 Hz) looks at the ROS graph: another GID trips,
  the second publisher's node is named in the trip and in ``command_sources``.

The node's clocks: ``realtime`` — a 1 kHz loop thread (paced by the card's hardware-timed read,
or by the wall clock with the sim backend); the supervisor's watchdog runs on the
sample clock; a command applies from the sample after the one it was computed from (a
card cannot apply a command retroactively). ``lockstep`` (sim backend only) — the
plant's protocol, with the wall-clock watchdog thread of :mod:`hydro_daq.watchdog`.
``duration`` counts from the first arming, so on the rig the run is as long as asked
however long the operator took to arm. ``sim_fault`` is injected at ``sim_fault_time``
of sample time and is writable (``/daq/set_parameters``; empty clears the faults).

The caller serialises the calls (the node's lock); only :meth:`BridgeCycle.offer` and the
realtime take of the pending command share a lock of their own (the executor thread
against the 1 kHz thread).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, cast

from hydro_daq.arming import SteadyCommands
from hydro_daq.backends.base import Sample
from hydro_daq.bridge import Bridge, Cycle, SimFault
from hydro_daq.errors import DaqError
from hydro_daq.health import RunRecord
from hydro_daq.lockstep import Match, match_command
from hydro_daq.safety import Command, Event, Reason, State
from hydro_daq.sources import Source, describe, source_verdict
from hydro_daq.watchdog import Action, LockstepWatchdog
from hydro_msgs_py.units import SAMPLE_PERIOD_NS, rad_s_to_rev_s

__all__ = ["MAX_READ_ERRORS", "PERIOD_NS", "SOURCE_CHECK_SAMPLES", "Hooks", "BridgeCycle",
           "LateSamples", "command_values", "measurement_vector"]

#: Consecutive backend read errors before the loop gives up.
MAX_READ_ERRORS = 100
PERIOD_NS = SAMPLE_PERIOD_NS  # [ns], 1 kHz
#: Pause after a read error [s]: no hot loop on a card in error.
READ_ERROR_PAUSE_S = 0.001
#: Period of the ROS graph check of the command sources [ns] (10 Hz).
GRAPH_CHECK_NS = 100_000_000
#: Realtime on the fast path: samples between two counts of the command topic's
#: publishers in the ROS graph, in the loop's slack (a count costs about 50 us).
SOURCE_CHECK_SAMPLES = 5


def measurement_vector(mode: str, units: Mapping[str, float]) -> tuple[float, ...]:
    """The measurement publisher's vector of a sample: position [mm], pressures A, B, S
    [MPa], then the pump speeds [rev/s] (``pump``) or the spool position [V] and 0
    (``valve``); NaN where the map has no such input."""
    nan = math.nan
    if mode == "pump":
        aux = (units.get("pump1_speed_rev_per_s", nan), units.get("pump2_speed_rev_per_s", nan))
    else:
        aux = (units.get("spool_position_V", nan), 0.0)
    return (units.get("position_mm", nan), units.get("pressure_a_MPa", nan),
            units.get("pressure_b_MPa", nan), units.get("pressure_s_MPa", nan), *aux)


def command_values(mode: str, position: Sequence[float], velocity: Sequence[float]
                   ) -> tuple[dict[str, float], tuple[float, float]]:
    """The engineering values of a command message's ``JointState`` arrays (keys missing
    when the message lacks them: the supervisor refuses it as malformed) and the
    sample loop's command: pump speeds [rev/s] from ``velocity`` [rad/s], or the spool
    command [V] from ``position`` (and 0)."""
    if mode == "pump":
        if len(velocity) < 2:
            return {}, (math.nan, math.nan)
        n1, n2 = rad_s_to_rev_s(velocity[0]), rad_s_to_rev_s(velocity[1])
        return ({"pump1_speed_command_rev_per_s": n1, "pump2_speed_command_rev_per_s": n2},
                (n1, n2))
    if len(position) < 1:
        return {}, (math.nan, math.nan)
    u = float(position[0])
    return {"spool_command_V": u}, (u, 0.0)


@dataclass
class LateSamples:
    """Realtime on the fast path: which samples skip the chain (the estimator and the
    controller, called from within the sample's publication).

    A sample that goes out past its deadline (the loop fell behind) goes to DDS only, so
    that the loop catches up instead of working every late sample through the chain, as
    a subscription that keeps only the newest sample skips it; but at most
    ``max_skipped`` in a row: a loop that stays behind (a machine too loaded for 1 kHz in
    one process) still works every ``max_skipped + 1``-th sample through the chain, so
    the commands keep coming at a lower rate, as they do over DDS, instead of stopping.

    Attributes
    ----------
    skipped : int
        Samples that skipped the chain (``samples_past_deadline``).
    """

    max_skipped: int = 9
    skipped: int = 0
    _in_row: int = 0

    def skip(self, ns: int, sample: Sample | None, *, paced: bool,
             wall_ns: Callable[[], int] = time.time_ns) -> bool:
        """Whether the sample stamped ``ns`` [ns] skips the chain: it is late (with the
        card, ``paced``: more samples wait in its buffer; on the wall clock, sim backend:
        its stamp is more than a period ago) and fewer than ``max_skipped`` did in a row."""
        late = (sample is not None and sample.backlog > 0) if paced else \
            wall_ns() - ns > PERIOD_NS
        if not late or self._in_row >= self.max_skipped:
            self._in_row = 0
            return False
        self._in_row += 1
        self.skipped += 1
        return True


def _nothing(*_: Any) -> None:
    """A hook that does nothing."""


@dataclass
class Hooks:
    """What a :class:`BridgeCycle` asks of its node (every hook optional).

    Attributes
    ----------
    publish_measurements : callable
        ``(ns, units)``: publish the measurements of the sample stamped ``ns`` [ns];
        ``units`` by engineering key (``position_mm``, ...).
    publish_outputs : callable
        ``(ns, values)``: publish what was written: the volts of each output of the
        channel map, in its order [V], then the enable (1.0/0.0).
    log : callable
        ``(level, text)`` with level ``error``, ``warning`` or ``info``.
    new_trip : callable
        ``()``: a new trip was recorded (publish the diagnostics soon).
    error : callable
        ``(text)``: the newest backend error (``last_error`` of the diagnostics).
    stop : callable
        ``()``: stop the sample loop (too many read errors in a row).
    wall_ns, monotonic_ns : callable
        The clocks [ns] (``time.time_ns``, ``time.monotonic_ns``).
    pause : callable
        ``(seconds)``: wait after a read error (``time.sleep``).
    matched_publishers : callable
        ``()``: publishers matched by the command subscription (cheap: every sample).
    command_publishers : callable
        ``()``: the command topic's publishers in the ROS graph (:class:`Source` list).
    """

    publish_measurements: Callable[[int, Mapping[str, float]], None] = _nothing
    publish_outputs: Callable[[int, list[float]], None] = _nothing
    log: Callable[[str, str], None] = _nothing
    new_trip: Callable[[], None] = _nothing
    error: Callable[[str], None] = _nothing
    stop: Callable[[], None] = _nothing
    wall_ns: Callable[[], int] = time.time_ns
    monotonic_ns: Callable[[], int] = time.monotonic_ns
    pause: Callable[[float], None] = time.sleep
    matched_publishers: Callable[[], int] = lambda: 1  # noqa: E731
    command_publishers: Callable[[], list[Source]] = list


@dataclass
class _RunState:
    """What a run remembers between samples (reset at each configuration)."""

    sample: Sample | None = None
    units: dict[str, float] = field(default_factory=dict)
    held: bool = False  # lockstep: the watchdog holds the outputs safe
    command_since_arm: bool = False  # a command reached the outputs since arming
    awaiting_since_ns: int = 0  # lockstep: wall clock [ns] the pending sample went out
    read_errors_in_row: int = 0
    newest_stamp_ns: int | None = None  # stamp of the newest command received
    lockstep_command: Command | None = None  # lockstep: the command of the pending sample
    last_ns: int = 0  # the sample last stepped [ns]


class BridgeCycle:
    """The per-sample loop of the DAQ bridge (see the module docstring).

    Parameters
    ----------
    bridge
        The bridge, open (outputs safe, enables off).
    lockstep
        The clock: lockstep (``True``) or realtime.
    watchdog
        The command watchdog's times (``watchdog_timeout``: also the duplicate window
        of lockstep and the realtime autostart's gap, half of it).
    sim_faults
        Simulated faults to inject (sim backend).
    sim_fault_ns
        Sample time, relative to the first sample, at which ``sim_faults`` are injected
        [ns]; ``None``: nothing due.
    hooks
        The node's side (see :class:`Hooks`).
    command_topic
        The command topic (in the messages about its publishers).

    Attributes
    ----------
    record : RunRecord
        Counters, last command, trip (the diagnostics).
    steady : SteadyCommands
        Realtime: whether the commands come steadily (``autostart``).
    armed_once : bool
        The bridge was armed at least once (``duration`` counts from the first arming).
    armed_source : Source or None
        The command publisher the bridge was armed with.
    watched : bool
        The wall-clock watchdog watched at its last step (a run going, armed, a command
        accepted since arming).
    """

    def __init__(self, bridge: Bridge, *, lockstep: bool, watchdog: LockstepWatchdog,
                 sim_faults: tuple[SimFault, ...] = (), sim_fault_ns: int | None = None,
                 hooks: Hooks | None = None, command_topic: str = "") -> None:
        self.bridge = bridge
        self.lockstep = lockstep
        self.watchdog = watchdog
        self.hooks = hooks or Hooks()
        self.record = RunRecord()
        self.steady = SteadyCommands(watchdog.timeout_ns // 2)
        self.armed_once = False
        self.armed_source: Source | None = None
        self.watched = False
        self.command_topic = command_topic
        self._graph_checked_ns: int | None = None
        self._run = _RunState(awaiting_since_ns=self.hooks.monotonic_ns())
        self._sim_faults = sim_faults
        self._faults_due_ns = sim_fault_ns if sim_faults else None
        self._pending: Command | None = None  # realtime: the newest command not yet stepped
        self._pending_lock = threading.Lock()
        self._output_names = bridge.config.channel_map.output_names

    # ------------------------------------------------------------------ look-ups
    @property
    def newest_stamp_ns(self) -> int | None:
        """Stamp of the newest command received [ns] (``None``: none came)."""
        return self._run.newest_stamp_ns

    @property
    def sample(self) -> Sample | None:
        """The newest sample read."""
        return self._run.sample

    @property
    def units(self) -> dict[str, float]:
        """The newest sample in engineering units, by key."""
        return self._run.units

    # ------------------------------------------------------------------ the run
    def start(self) -> None:
        """After the bridge opened: inject faults due at 0; lockstep: read and check
        sample 0 (the state at open), so that arming can happen before the run starts."""
        self.maybe_inject(0)
        if self.lockstep:
            self._read()
            self.after_cycle(0, self._step(0, None))

    def realtime_sample(self, ns: int, rel_ns: int) -> None:
        """Realtime: one whole sample stamped ``ns`` [ns], ``rel_ns`` after the first:
        read, publish, inject, step with the newest command, write."""
        if self.realtime_read(ns):
            self.hooks.publish_measurements(ns, self._run.units)
            self.realtime_step(ns, rel_ns)

    def realtime_read(self, ns: int) -> bool:
        """Realtime, the first part of :meth:`realtime_sample`: read the sample stamped
        ``ns`` [ns]; False after a read error (:meth:`read_error`: nothing to publish or
        step). On the fast path of a composed graph the node publishes the measurements
        itself between the two parts, without its lock: the estimator and the controller
        run within that publication (their command is offered before
        :meth:`realtime_step`, which writes it in the same cycle), and the wall-clock
        watchdog must be able to act while they do."""
        self.sample_sent()
        try:
            self._read()
        except DaqError as err:
            self.read_error(ns, err)
            return False
        return True

    def realtime_step(self, ns: int, rel_ns: int) -> None:
        """Realtime, the second part of :meth:`realtime_sample`: inject due faults, step
        with the newest command, write."""
        if self._faults_due_ns is not None:
            self.maybe_inject(rel_ns)
        with self._pending_lock:
            command, self._pending = self._pending, None
        self.steady.note(ns, taken=command is not None)
        self.after_cycle(ns, self._step(ns, command), command)

    def lockstep_send(self, ns: int) -> None:
        """Lockstep: publish the pending sample stamped ``ns`` [ns] (again, on a resend)."""
        if self._run.sample is not None:
            self.hooks.publish_measurements(ns, self._run.units)

    def sample_sent(self) -> None:
        """The pending sample goes out now: the wall-clock watchdog counts from here
        (lockstep; realtime on the fast path, where the loop runs the estimator and the
        controller and a stall of theirs stalls it)."""
        self._run.awaiting_since_ns = self.hooks.monotonic_ns()

    lockstep_sent = sample_sent

    def lockstep_apply(self, ns: int) -> None:
        """Lockstep: the command of the pending sample ``ns`` [ns] arrived: step, write,
        then the rig advances one sample."""
        if self._run.sample is None:
            return
        command, self._run.lockstep_command = self._run.lockstep_command, None
        self.after_cycle(ns, self._step(ns, command), command)
        self.maybe_inject(ns + PERIOD_NS)
        try:
            self._read()  # the rig advances one sample
        except DaqError as err:  # not from the simulation; kept for completeness
            self.read_error(ns, err)
        self.sample_sent()

    # ------------------------------------------------------------------ commands
    def receive(self, stamp_ns: int, values: Mapping[str, float]) -> Command:
        """A command message arrived: counted, the newest stamp noted; the
        :class:`~hydro_daq.safety.Command` of its values (not yet judged)."""
        counts = self.record.counts
        counts["commands_received"] += 1
        if self.bridge.supervisor.state != State.ARMED:
            counts["commands_ignored"] += 1  # they reach nothing (safe values)
        self._run.newest_stamp_ns = stamp_ns
        return self.bridge.command(stamp_ns, values)

    def offer(self, command: Command) -> None:
        """Realtime: ``command`` is the newest; the next sample steps with it."""
        with self._pending_lock:
            self._pending = command

    def lockstep_command(self, command: Command, pending_ns: int, *, running: bool,
                         arrived_ns: int) -> Match:
        """Lockstep: sort ``command`` against the pending sample ``pending_ns`` [ns]; the
        current one is kept for :meth:`lockstep_apply` (its wall-clock wait recorded,
        ``arrived_ns`` monotonic [ns])."""
        match = match_command(int(command.stamp_ns), pending_ns, running=running,
                              duplicate_window_ns=self.watchdog.timeout_ns)
        if match == Match.CURRENT:
            self.record.max_response_ns = max(self.record.max_response_ns,
                                              arrived_ns - self._run.awaiting_since_ns)
            self._run.lockstep_command = command
        return match

    def judge(self, pending_ns: int, command: Command, match: Match) -> None:
        """Lockstep: a stale or future command is judged (and refused) at the pending
        sample ``pending_ns`` [ns]; other matches do nothing here."""
        if match.judged and self._run.sample is not None:
            self.after_cycle(pending_ns, self._step(pending_ns, command), command)

    # ------------------------------------------------------------------ after a cycle
    def after_cycle(self, ns: int, cycle: Cycle, command: Command | None = None) -> None:
        """Book-keeping after the card was written: run record, outputs topic, events;
        a cycle ends a lockstep watchdog hold."""
        self._run.held = False
        if self.record.note_cycle(ns, cycle, command, self.hooks.wall_ns()):
            self._run.command_since_arm = True
        if cycle.error is not None:
            self.hooks.error(str(cycle.error))
        self.publish_outputs(ns)
        self.handle_events(cycle.events)

    def read_error(self, ns: int, err: DaqError) -> None:
        """The backend's read failed at sample ``ns`` [ns]: ``daq_fault`` trip (armed or
        disarmed), outputs published; the loop stops after ``MAX_READ_ERRORS`` in a row."""
        bridge, run = self.bridge, self._run
        self.record.counts["backend_errors"] += 1
        run.read_errors_in_row += 1
        self.hooks.error(str(err))
        events = [bridge.trip(ns, Reason.DAQ_FAULT, str(err))] \
            if bridge.supervisor.state in (State.ARMED, State.DISARMED) else []
        self.publish_outputs(ns)
        self.handle_events(events)
        if run.read_errors_in_row >= MAX_READ_ERRORS:
            self.hooks.log("error", f"{MAX_READ_ERRORS} read errors in a row, the loop stops "
                                    f"(outputs safe; cleanup and configure to restart): {err}")
            self.hooks.stop()
        else:
            self.hooks.pause(READ_ERROR_PAUSE_S)

    def publish_outputs(self, ns: int) -> None:
        """Publish the volts last written and the enable; note whether they are safe."""
        bridge = self.bridge
        volts = bridge.volts
        values = [volts[n] for n in self._output_names]
        values.append(1.0 if bridge.enabled else 0.0)
        self.hooks.publish_outputs(ns, values)
        self.record.note_outputs(bridge.outputs_safe, self.hooks.wall_ns())

    def handle_events(self, events: Iterable[Event]) -> None:
        """Record and log the supervisor's events; a new trip: :attr:`Hooks.new_trip`."""
        if not events:  # most cycles
            return
        trips = self.bridge.supervisor.counters["trips"]
        lines, new_trip = self.record.note_events(events, trips, self.hooks.wall_ns())
        for level, text in lines:
            self.hooks.log(level, text)
        if new_trip:
            self.hooks.new_trip()

    # ------------------------------------------------------------------ arming
    def arm(self, now_ns: int, source: Source | None = None) -> None:
        """Arm the bridge at sample time ``now_ns`` [ns] (acknowledging a trip), with
        ``source`` the one command publisher (:func:`~hydro_daq.sources.arming_source`;
        ``None``: any number of them, for tests of other rules).

        Raises
        ------
        SafetyError, DaqError
            From :meth:`~hydro_daq.bridge.Bridge.arm` (the outputs are published).
        """
        try:
            events = self.bridge.arm(now_ns)
        except Exception:
            self.publish_outputs(now_ns)
            raise
        self._run.command_since_arm = False
        self._run.held = False
        self.armed_once = True
        self.armed_source = source
        self.handle_events(events)
        self.publish_outputs(now_ns)

    def disarm(self, now_ns: int) -> None:
        """Safe values and enables off, the supervisor disarmed; published."""
        ev = self.bridge.disarm(now_ns)
        self.publish_outputs(now_ns)
        self.handle_events([ev] if ev else [])

    def trip(self, now_ns: int, reason: Reason, message: str) -> None:
        """Trip from outside at sample time ``now_ns`` [ns]: safe values, published."""
        events = [self.bridge.trip(now_ns, reason, message)]
        self.publish_outputs(now_ns)
        self.handle_events(events)

    # ------------------------------------------------------------------ lockstep watchdog
    def watchdog_step(self, k: int, *, running: bool, t0_ns: int = 0) -> int:
        """Ask the wall-clock watchdog and act (hold or trip) while the pending sample is
        ``k`` (stamped ``t0_ns + k * PERIOD_NS``); ``running``: the run is going. Returns
        the wait until the next ask [ns]."""
        bridge, run = self.bridge, self._run
        watching = running and bridge.supervisor.state == State.ARMED and run.command_since_arm
        self.watched = watching
        d = self.watchdog.decide(self.hooks.monotonic_ns(), run.awaiting_since_ns,
                                 watching=watching, held=run.held)
        if d.action == Action.NONE:
            return d.wait_ns
        ns = t0_ns + k * PERIOD_NS
        if d.action == Action.TRIP:
            clock = "lockstep" if self.lockstep else "realtime (the composed loop stalled)"
            self.trip(ns, Reason.COMMAND_TIMEOUT,
                      self.watchdog.trip_message(k, d.silent_ns, clock=clock))
            return d.wait_ns
        bridge.write_safe()  # hold: safe values and enables off, no trip yet
        run.held = True
        self.record.counts["watchdog_holds"] += 1
        self.publish_outputs(ns)
        return d.wait_ns

    # ------------------------------------------------------------------ command sources
    def graph_check(self, now_ns: int) -> None:
        """At most every ``GRAPH_CHECK_NS`` of wall clock ``now_ns`` (monotonic [ns]): the
        command topic's publishers from the ROS graph into ``command_sources``; armed, a
        publisher other than the armed one trips; after such a trip, a node the graph has
        named since is added to the trip message."""
        last = self._graph_checked_ns
        if last is not None and now_ns - last < GRAPH_CHECK_NS:
            return
        self._graph_checked_ns = now_ns
        publishers = self.hooks.command_publishers()
        armed, sup = self.armed_source, self.bridge.supervisor
        self.record.command_sources = ", ".join(
            s.name + (" (armed)" if armed is not None and s.gid == armed.gid else "")
            for s in publishers)
        if armed is None:
            return
        verdict = source_verdict(armed, publishers, topic=self.command_topic)
        if verdict is None:
            return
        if sup.state == State.ARMED:
            self.trip(self._run.last_ns, Reason.MULTIPLE_COMMAND_SOURCES, verdict)
        elif (sup.trip_reason == Reason.MULTIPLE_COMMAND_SOURCES
              and verdict != self.record.trip_info.get("message")):
            self.record.trip_info["message"] = sup.trip_message = verdict  # named now
            self.hooks.new_trip()

    def sources_counted(self, count: int) -> None:
        """The command topic's publishers counted in the ROS graph (the fast path of a
        composed graph, whose command input has no DDS subscription to count them): armed,
        more than the one it was armed with trips ``multiple_command_sources``, naming
        what the graph shows."""
        armed = self.armed_source
        if armed is not None and self.bridge.supervisor.state == State.ARMED and count > 1:
            self.trip(self._run.last_ns, Reason.MULTIPLE_COMMAND_SOURCES,
                      self._source_message(armed, count))

    def _source_message(self, armed: Source, matched: int | None = None) -> str:
        """The trip message of a second publisher the matched count showed: what the
        graph shows of it now (queried once, at the trip)."""
        publishers = self.hooks.command_publishers()
        matched = self.hooks.matched_publishers() if matched is None else matched
        return source_verdict(armed, publishers, matched, topic=self.command_topic) or (
            f"a second command source on {self.command_topic} (publishers: "
            f"{describe(publishers)})")

    # ------------------------------------------------------------------ simulated faults
    def set_sim_faults(self, faults: tuple[SimFault, ...]) -> None:
        """Replace the simulated faults: injected at the next sample (empty: cleared now)."""
        self._sim_faults = faults
        self._faults_due_ns = -1
        if not faults:
            self.bridge.apply_sim_faults(())
            self._faults_due_ns = None

    def maybe_inject(self, rel_ns: int) -> None:
        """Inject the simulated faults when due at ``rel_ns`` [ns] after the first sample."""
        due = self._faults_due_ns
        if due is None or rel_ns < due:
            return
        self.bridge.apply_sim_faults(self._sim_faults)
        self._faults_due_ns = None
        what = ", ".join(f"{f.kind}:{f.target}" for f in self._sim_faults) or "none"
        self.hooks.log("warning", f"sim faults injected at {rel_ns / 1e9:.3f} s: {what}")

    # ------------------------------------------------------------------ internals
    def _read(self) -> None:
        self._run.sample, self._run.units = self.bridge.read()
        self._run.read_errors_in_row = 0

    def _step(self, ns: int, command: Command | None) -> Cycle:
        """Step with the newest sample (every caller has read one); an armed bridge first
        checks that its command subscription has no second publisher."""
        self._run.last_ns = ns
        armed, tripped = self.armed_source, None
        if (armed is not None and self.bridge.supervisor.state == State.ARMED
                and self.hooks.matched_publishers() > 1):
            tripped = self.bridge.trip(ns, Reason.MULTIPLE_COMMAND_SOURCES,
                                       self._source_message(armed))
        cycle = self.bridge.step(ns, cast(Sample, self._run.sample), self._run.units, command)
        if tripped is None:
            return cycle
        return replace(cycle, decision=replace(cycle.decision,
                                               events=(tripped, *cycle.decision.events)))
