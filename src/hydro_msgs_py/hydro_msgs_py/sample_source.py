"""What the simulated plant and the DAQ bridge share: they are the graph's sample source.

A *sample source* publishes the rig's measurements at 1 kHz and applies the actuator
command the controller sends back for each sample. :class:`MeasurementPublisher` holds
the measurement publishers; :class:`SampleLoop` is the timing protocol of both clocks
(see ``plant_node``'s documentation) as a plain object the node owns:

* ``lockstep``: :meth:`SampleLoop.start` (from a 10 ms timer) sends sample 0 once
  the graph is connected and resends the current sample when no command comes;
  :meth:`SampleLoop.on_command` applies the command stamped with the current sample,
  advances and sends the next one — or, on the fast path of a composed graph
  (``defer_next``), marks it due, and the node's loop sends it (:meth:`SampleLoop.send_due`):
  the command comes back by a direct call from within the sending of the sample, and
  the next sample must not go out from inside that call (the estimator would take
  sample k+1 before the command of sample k, and the stack would grow with every sample).
* ``realtime``: :meth:`SampleLoop.run_realtime` ticks at 1 kHz on the wall clock,
  applies the newest command that arrived for the previous sample (or holds the last
  one), and sends the new sample; latency from the sample's stamp to the command's
  arrival and missed deadlines are counted: a deadline is missed when the command of a
  sample has not arrived by the time the next sample is due (its stamp + 1 ms), also
  when the loop, itself late, still finds it there. The loop thread's CPU time is
  counted too (``loop_cpu_fraction``: per sample, as a fraction of the period; both
  clocks: ``loop_cpu_us_per_sample``). It runs
  in its own thread
  and sleeps between samples, or (a composed graph) in the executor's thread, spinning
  the executor while it waits (``wait_until``).

The node supplies three callables: ``send(k, ns)`` publishes sample k, ``apply(command)``
advances its plant (or writes its outputs) with a command, and ``finish()`` ends the run.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import interface as hi

__all__ = ["MeasurementPublisher", "SampleLoop", "set_timer_slack_ns"]

PERIOD_NS = hi.SAMPLE_PERIOD_NS
RECENT_LATENCIES = 1000  # commands (1 s at 1 kHz) the periodic diagnostics' latency covers
# realtime on the executor: housekeeping (diagnostics) runs once the sample's command is
# in and at least this much time is left before the next sample
HOUSEKEEPING_SLACK_NS = 500_000
# lockstep on the fast path: how long the loop waits for a command from another process
LOCKSTEP_WAIT_S = 0.01
LOCKSTEP_SPIN_NS = 5_000_000  # ... and how often it lets the executor run meanwhile

READY_SLICE_S = 0.0002  # [s] card-paced on the executor: the longest spin between polls
SpinOnce = Callable[[float], None]


def _nothing() -> None:
    """No publications to flush (no fast path)."""


def set_timer_slack_ns(ns: int) -> None:
    """Linux: tighten this thread's timer slack (prctl PR_SET_TIMERSLACK) so that sleeps
    wake within about ``ns``; a no-op elsewhere."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(29, ns, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _sleep_until(ns: int) -> None:
    remaining = (ns - time.time_ns()) * 1e-9
    if remaining > 0:
        time.sleep(remaining)


class MeasurementPublisher:
    """The measurement topics of one drive on ``node``, published from model units.

    ``publish(ns, z, truth=None)`` takes the measured channels
    ``z = [x mm, p_a MPa, p_b MPa, p_s MPa, aux0, aux1]`` (aux: pump speeds rev/s, or the
    spool position V and 0) and, optionally, a true model state row.

    With ``clock``, ``/clock`` goes out every ``clock_period_ns`` of sample time (and
    again whenever a sample is repeated or time goes back): enough for sim-time timers
    and tools, without a ``/clock`` callback in every node at every sample — the graph's
    nodes take their timing from the samples' stamps, not from ``/clock``.
    """

    def __init__(self, node: Node, mode: str, msgs: hi.Messages, *, clock: bool,
                 truth: bool, clock_period_ns: int = hi.CLOCK_PERIOD_NS) -> None:
        self.mode = mode
        self.msgs = msgs
        self.clock_period_ns = clock_period_ns
        self._last_clock_ns: int | None = None
        self.pub_clock = hi.publisher(node, Clock, hi.CLOCK, hi.CLOCK_QOS) if clock else None
        self.pub_x = hi.publisher(node, JointState, hi.ROD_POSITION, hi.DATA_QOS)
        self.pub_pa = hi.publisher(node, FluidPressure, hi.PRESSURE_A, hi.DATA_QOS)
        self.pub_pb = hi.publisher(node, FluidPressure, hi.PRESSURE_B, hi.DATA_QOS)
        if mode == "pump":
            self.pub_drive = hi.publisher(node, JointState, hi.PUMP_SPEED, hi.DATA_QOS)
            self.pub_ps = None
        else:
            self.pub_ps = hi.publisher(node, FluidPressure, hi.PRESSURE_SUPPLY,
                                       hi.DATA_QOS)
            self.pub_drive = hi.publisher(node, JointState, hi.SPOOL_POSITION, hi.DATA_QOS)
        self.pub_truth = hi.publisher(node, JointState, hi.SIM_STATE, hi.DATA_QOS) \
            if truth else None

    def publishers(self) -> list[Any]:
        """Every publisher (``None`` where the drive or the options have none)."""
        return [self.pub_clock, self.pub_x, self.pub_pa, self.pub_pb, self.pub_ps,
                self.pub_drive, self.pub_truth]

    def subscribers(self) -> int:
        """Subscribers of the rod position (the estimator, a recorder, ...)."""
        return self.pub_x.get_subscription_count()

    def publish(self, ns: int, z: Any, truth: Any = None) -> None:
        """Publish sample ``ns``. Every message is built before the first goes out: on
        the fast path publishing the estimator's inputs runs the whole chain, which
        applies the sample's command to the plant (``truth`` changes in place)."""
        m = self.msgs
        # the estimator's inputs first: they start the loop's critical path
        out = [(self.pub_x, m.rod_position(ns, z[0])),
               (self.pub_pa, m.pressure(ns, z[1], key="chamber_a")),
               (self.pub_pb, m.pressure(ns, z[2], key="chamber_b"))]
        if self.pub_clock is not None:
            last = self._last_clock_ns
            if last is None or ns <= last or ns - last >= self.clock_period_ns:
                out.append((self.pub_clock, m.clock(ns)))
                self._last_clock_ns = ns
        if self.mode == "pump":
            out.append((self.pub_drive, m.pump_speeds(ns, z[4], z[5])))
        else:
            out.append((self.pub_ps, m.pressure(ns, z[3], key="supply")))
            out.append((self.pub_drive, m.spool(ns, z[4])))
        if self.pub_truth is not None and truth is not None:
            out.append((self.pub_truth, m.sim_state(ns, self.mode, truth)))
        for pub, msg in out:
            pub.publish(msg)


class SampleLoop:
    """The lockstep / realtime protocol of a sample source (see the module docstring).

    Parameters
    ----------
    lockstep
        The clock.
    send, apply, finish
        The node's callables (see the module docstring).
    duration_ns
        End of the run (0: run until stopped).
    resend_ns
        Lockstep: resend the current sample after this silence.
    """

    def __init__(self, *, lockstep: bool, send: Callable[[int, int], None],
                 apply: Callable[[np.ndarray], None], finish: Callable[[], None],
                 duration_ns: int = 0, resend_ns: int = 500_000_000,
                 defer_next: bool = False) -> None:
        self.lockstep = lockstep
        self.defer_next = defer_next
        self.due = False  # lockstep, defer_next: the current sample waits to be sent
        self.send_sample = send
        self.apply = apply
        self.finish = finish
        self.duration_ns = duration_ns
        self.resend_ns = resend_ns
        self.k = 0  # the current sample (whose command is awaited)
        self.t0 = 0  # realtime: stamp of sample 0
        self.state = "waiting"
        self.command = np.zeros(2)
        self.counts = {"stale_commands": 0, "future_commands": 0, "invalid_commands": 0,
                       "resends": 0, "missed_deadlines": 0, "max_consecutive_misses": 0}
        self.latencies = np.zeros(1 << 20)  # ring buffer [ns]
        self.n_latency = 0
        self.last_sent = time.monotonic_ns()
        self.running_since: float | None = None
        self.ended: float | None = None
        self._arrived_for = -1
        self._arrival_latency_ns = 0  # of the newest command that arrived
        self._misses_in_row = 0
        self.loop_cpu_ns = 0  # the loop thread's CPU time (realtime: so far)
        self._cpu0: int | None = None  # lockstep: the thread's CPU time at the start
        self._lock = threading.Lock()
        self.stop_event = threading.Event()

    # ------------------------------------------------------------------ common
    def send(self, k: int) -> None:
        ns = self.t0 + k * PERIOD_NS
        self.send_sample(k, ns)
        self.last_sent = time.monotonic_ns()

    def start(self) -> None:
        """Begin the run (lockstep: sample 0 goes out now, and the CPU time of the
        thread that runs the loop is counted from here to :meth:`end`)."""
        self.state = "running"
        self.running_since = time.monotonic()
        if self.lockstep:
            self._cpu0 = time.thread_time_ns()
            self.send(0)

    def end(self) -> None:
        """Mark the run ended (the node's ``finish`` follows)."""
        if self.state != "done":
            self.state = "done"
            self.ended = time.monotonic()
            if self.lockstep and self._cpu0 is not None:
                self.loop_cpu_ns = time.thread_time_ns() - self._cpu0
            self.stop_event.set()

    def on_command(self, ns: int, command: np.ndarray | None) -> None:
        """A command stamped ``ns`` (None: not finite/complete, counted and ignored;
        after the end of the run: ignored)."""
        if self.state == "done":
            return
        if command is None:
            self.counts["invalid_commands"] += 1
            return
        if self.lockstep:
            self._lockstep_command(ns, command)
        else:
            self._realtime_command(ns, command)

    # ------------------------------------------------------------------ lockstep
    def resend_if_quiet(self) -> None:
        """Lockstep: send the current sample again after ``resend_ns`` of silence."""
        if self.state == "running" and time.monotonic_ns() - self.last_sent > self.resend_ns:
            self.counts["resends"] += 1
            self.send(self.k)

    def _lockstep_command(self, ns: int, command: np.ndarray) -> None:
        expected = self.k * PERIOD_NS
        if self.state != "running" or ns < expected:
            self.counts["stale_commands"] += 1
            return
        if ns > expected:
            self.counts["future_commands"] += 1
            return
        self.command[:] = command
        self.apply(self.command)
        self.k += 1
        last = bool(self.duration_ns and self.k * PERIOD_NS >= self.duration_ns)
        if self.defer_next and not last:
            self.due = True
            return
        if last:  # before the last sample goes out: its command is after the run
            self.end()
        self.send(self.k)
        if last:
            self.finish()

    def send_due(self) -> bool:
        """Lockstep, ``defer_next``: send the current sample if it is due; whether it was."""
        if not self.due or self.state != "running":
            return False
        self.due = False
        self.send(self.k)
        return True

    def drive_lockstep(self, spin_once: SpinOnce, stopped: Callable[[], bool], *,
                       flush: Callable[[], Any], housekeeping: Callable[[], Any]) -> None:
        """Lockstep on the fast path (``defer_next``), in the executor's thread (a driver of
        :func:`hydro_msgs_py.node_support.drive_executor`): send each sample once its
        predecessor's command was applied; after each sample its publications go to DDS
        (``flush``). The executor runs one ready event (a sim-time timer, diagnostics, a
        parameter or lifecycle service) every ``LOCKSTEP_SPIN_NS`` while the samples come
        back by direct calls (a ``spin_once`` of the events executor costs 0.1 ms even
        when idle, more than a sample's numerical work), and waits when no sample is due
        (a command over DDS from a controller in another process); a sample is resent
        after silence from here (:meth:`resend_if_quiet`)."""
        spun = time.monotonic_ns()
        while not stopped() and self.state == "running":
            self.send_due()
            now = time.monotonic_ns()
            if not self.due or now - spun >= LOCKSTEP_SPIN_NS:
                spin_once(0.0 if self.due else LOCKSTEP_WAIT_S)
                housekeeping()  # diagnostics (queued while the loop runs)
                self.resend_if_quiet()
                spun = now
            else:
                flush()  # what spin_once does first

    # ------------------------------------------------------------------ realtime
    def _realtime_command(self, ns: int, command: np.ndarray) -> None:
        now = time.time_ns()
        k = (ns - self.t0) // PERIOD_NS
        with self._lock:
            if self.state != "running" or k < self._arrived_for or k > self.k:
                self.counts["stale_commands"] += 1
                return
            self.command[:] = command
            self._arrived_for = int(k)
            self._arrival_latency_ns = now - ns
        self.latencies[self.n_latency % self.latencies.size] = now - ns
        self.n_latency += 1

    def begin_realtime(self, delay_s: float = 0.2) -> None:
        """Fix the stamp of sample 0 on the 1 ms grid, ``delay_s`` from now."""
        self.t0 = (time.time_ns() // PERIOD_NS + int(delay_s * 1000)) * PERIOD_NS
        self.state = "running"
        self.running_since = time.monotonic() + delay_s

    def answered(self) -> bool:
        """Realtime: the command for the newest sample sent has arrived."""
        return self._arrived_for >= self.k

    def realtime_sample(self, k: int) -> bool:
        """Sample k is due: apply the command that arrived for sample k-1 (or hold the
        last one and count a missed deadline), send sample k; True when the run ended."""
        if k > 0:
            with self._lock:
                on_time = (self._arrived_for >= k - 1
                           and self._arrival_latency_ns <= PERIOD_NS)
                command = self.command.copy()
            if not on_time and self._arrived_for >= 0:  # from the first command on
                self.counts["missed_deadlines"] += 1
                self._misses_in_row += 1
                self.counts["max_consecutive_misses"] = max(
                    self.counts["max_consecutive_misses"], self._misses_in_row)
            else:
                self._misses_in_row = 0
            self.apply(command)
        self.k = k
        last = bool(self.duration_ns and k * PERIOD_NS >= self.duration_ns)
        if last:  # before the last sample goes out: its command (which may come back
            self.end()  # by a direct call, within send) is after the run
        self.send(k)
        if last:
            self.finish()
        return last

    def run_realtime(self, *, delay_s: float = 0.2, paced: bool = False,
                     wait_until: Callable[[int], None] | None = None) -> None:
        """The 1 kHz loop (call it in a thread, after :meth:`start` conditions are met).

        ``paced``: ``send`` itself blocks until its sample is taken (a hardware-timed
        read, the DAQ bridge on a card), so the loop never sleeps; stamps stay
        ``t0 + k * 1 ms`` on the sample clock's grid. ``wait_until(ns)``: how to pass
        the time until a sample is due (default: sleep); a composed graph spins its
        executor there, so the whole loop runs in one thread.
        """
        set_timer_slack_ns(10_000)
        if wait_until is None:
            # this thread shares the GIL with the executor's: at the default 5 ms switch
            # interval a busy callback thread would hold it past this loop's deadline
            sys.setswitchinterval(1e-4)
        self.begin_realtime(delay_s)
        wait = wait_until or _sleep_until
        k = 0
        cpu0 = 0
        while not self.stop_event.is_set():
            if not paced:
                wait(self.t0 + k * PERIOD_NS)
                if self.stop_event.is_set():
                    return
            if k == 0:  # from sample 0 on (not the wait for it)
                cpu0 = time.thread_time_ns()
            ended = self.realtime_sample(k)
            self.loop_cpu_ns = time.thread_time_ns() - cpu0
            if ended:
                return
            k += 1

    def spinning_wait(self, spin_once: SpinOnce, stopped: Callable[[], bool], *,
                      housekeeping: Callable[[], bool], flush: Callable[[], Any] = _nothing,
                      poll: bool = False, ready: Callable[[], bool] | None = None,
                      quiet: bool = False) -> Callable[[int], None]:
        """A ``wait_until`` for :meth:`run_realtime` in the executor's thread: the graph's
        callbacks run (``spin_once``) while the loop waits for the next sample, and once
        the sample's command is in and ``HOUSEKEEPING_SLACK_NS`` are left, the queued
        ``housekeeping`` (diagnostics). ``poll``: never block in the executor (a vCPU that
        idles between samples ran the next sample's chain about 1.5x slower, woken cold;
        p50 530-655 against 350-400 us in 10 s runs). ``ready``: the sample is there when
        it says so (a card's hardware-timed sample, *available then read*), not at its
        time on the wall clock: the executor is spun in slices of at most
        ``READY_SLICE_S`` until then, expecting it a period after the previous one.
        ``quiet``: no input of the loop comes through the executor (every one is a direct
        call of the fast path), so the loop sleeps instead of blocking in the executor
        (9 against 28 us of CPU for a 0.7 ms wait of the events executor) after
        ``flush`` ing, and lets the executor run one ready event (timers, services) once
        every ``LOCKSTEP_SPIN_NS``, as a loop that is behind does.

        A loop that is behind (the next sample due at once) does not wait, but still
        spins the executor once and runs one housekeeping callback every
        ``LOCKSTEP_SPIN_NS`` (services, diagnostics and the publications to DDS must not
        starve), and otherwise ``flush`` es the sample's publications to DDS."""
        expected = [0]
        spun = [time.monotonic_ns()]

        def behind() -> None:
            now = time.monotonic_ns()
            if now - spun[0] >= LOCKSTEP_SPIN_NS:
                spin_once(0.0)
                housekeeping()
                spun[0] = now
            else:
                flush()

        def wait_until(ns: int) -> None:
            if ready is not None:
                ns = expected[0] or time.time_ns()
            waited = False
            while not stopped():
                now = time.time_ns()
                if ready is not None and ready():
                    expected[0] = now + PERIOD_NS
                    if not waited:
                        behind()
                    return
                left = ns - now
                if ready is None and left <= 0:
                    if not waited:
                        behind()
                    return
                if left > HOUSEKEEPING_SLACK_NS and self.answered() and housekeeping():
                    continue  # the sample's command is in: time for diagnostics
                timeout = 0.0 if poll else max(0.0, left * 1e-9)
                if ready is not None:
                    timeout = min(timeout, READY_SLICE_S)
                if quiet and timeout > 0.0 and time.monotonic_ns() - spun[0] < LOCKSTEP_SPIN_NS:
                    flush()
                    time.sleep(timeout)
                else:
                    spin_once(0.0 if quiet else timeout)
                    spun[0] = time.monotonic_ns()
                waited = True
            self.stop_event.set()

        return wait_until

    # ------------------------------------------------------------------ report
    def stats(self, recent: int = 0) -> dict[str, Any]:
        """Counters; realtime: the latency distribution [us] and the missed ratio.

        ``recent``: the latency figures of the newest ``recent`` commands only (what
        the periodic diagnostics publish: a percentile of the whole run would cost the
        loop milliseconds when the run is long); 0: of the whole run.
        """
        out: dict[str, Any] = {"clock": "lockstep" if self.lockstep else "realtime",
                               "samples": self.k, "state": self.state, **self.counts}
        if self.running_since is not None:
            wall = (self.ended or time.monotonic()) - self.running_since
            out["running_wall_s"] = wall
            out["steps_per_s"] = self.k / wall if wall > 0 else 0.0
        size = self.latencies.size
        n = min(self.n_latency, size)
        if recent and n > recent:
            n = recent
            end = self.n_latency % size or size
            lat = (self.latencies[end - n:end] if end >= n else
                   np.concatenate((self.latencies[end - n:], self.latencies[:end])))
        else:
            lat = self.latencies[:n]
        if n:
            p50, p99 = np.percentile(lat, (50, 99)) * 1e-3
            out.update(latency_p50_us=float(p50), latency_p99_us=float(p99),
                       latency_max_us=float(np.max(lat)) * 1e-3, latency_count=n,
                       missed_ratio=self.counts["missed_deadlines"] / max(self.k, 1))
        if self.loop_cpu_ns:
            out["loop_cpu_fraction"] = self.loop_cpu_ns / (max(self.k, 1) * PERIOD_NS)
            out["loop_cpu_us_per_sample"] = self.loop_cpu_ns * 1e-3 / max(self.k, 1)
        return out
