"""The DAQ bridge's loop on the fast path of a composed graph (plain Python, no rclpy).

In a composed graph with direct delivery (``composed_node --delivery direct``,
:mod:`hydro_msgs_py.intra_process`) the bridge's loop is the graph's, as the simulated
plant's is (:mod:`hydro_plant.node`), and the ros2_control pattern holds: each sample is
read from the card, published (which calls the estimator, the estimator the controller,
the controller the bridge's command input, in order), and the command is written in the
same cycle. :class:`DirectLoop` is the part of :class:`hydro_daq.node.DaqNode` that does
it:

* **lockstep** (:meth:`DirectLoop._drive_lockstep`): the loop runs in the executor's
  thread (:meth:`~hydro_msgs_py.sample_source.SampleLoop.drive_lockstep`); a command
  marks the next sample due, and the loop, not the command's delivery, sends it. The
  same seed gives the same run bit for bit, as over DDS.
* **realtime** (:meth:`DirectLoop._drive_realtime`): the 1 kHz loop runs in the
  executor's thread and spins the executor while it waits, so parameter and lifecycle
  services (``hydro daq arm|disarm|status``) and the diagnostics timers keep working:
  on the wall clock with the sim backend, and with a card until it *has* the next sample
  (``samples_available``), which is then read without blocking. A sample that goes out
  past its deadline (the loop fell behind: the wall clock with the sim backend, a
  backlog on the card) goes to DDS only (``LocalBus.remote_only``): the chain skips it,
  at most ``LateSamples.max_skipped`` in a row (:class:`~hydro_daq.cycle.LateSamples`).
* **the lock**: the node's lock (the cycle: backend, supervisor) is not held while the
  measurements are published, i.e. while the estimator and the controller run, so the
  wall-clock watchdog thread (:mod:`hydro_daq.watchdog`, lockstep and realtime on this
  path) still drives the outputs safe within ``watchdog_timeout`` when the loop stalls in
  them (or dies); the card's own watchdog covers a process that stops.
* **one command source**: the in-process controller is the armed source, and a
  publisher of the command topic in another process is a second one. Its commands never
  reach the bridge (an input fed by direct calls has no DDS subscription); it is found
  by counting the topic's publishers in the ROS graph, in the loop's slack every
  ``SOURCE_CHECK_SAMPLES`` (realtime; :meth:`BridgeCycle.sources_counted`), and by the
  10 Hz graph check (both clocks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from hydro_daq.cycle import SOURCE_CHECK_SAMPLES, LateSamples
from hydro_msgs_py import intra_process

if TYPE_CHECKING:
    from hydro_msgs_py.sample_source import SampleLoop

__all__ = ["DirectLoop"]


def _nothing() -> None:
    """Nothing to flush (no bus)."""


class DirectLoop:
    """The fast path's half of :class:`hydro_daq.node.DaqNode` (a mixin; see the module
    docstring). The node provides ``_lock``, ``cycle``, ``loop``, ``bridge``, ``lockstep``,
    ``hardware``, ``mode``, ``_publish_measurements(ns, units)``, ``command_topic()``,
    ``count_publishers(topic)`` (rclpy's) and ``housekeeping()`` (the queued diagnostics,
    :func:`hydro_msgs_py.node_support.run_housekeeping`)."""

    _lock: Any
    cycle: Any
    loop: Any
    bridge: Any
    lockstep: bool
    hardware: bool
    _sources_k: int
    late: LateSamples
    _publish_measurements: Callable[..., None]
    housekeeping: Callable[[], bool]
    command_topic: Callable[[], str]
    count_publishers: Callable[[str], int]

    def _send_direct(self, ns: int) -> None:
        """``send`` of the sample stamped ``ns`` [ns] on the fast path: read (realtime),
        publish without the lock (the chain runs and offers its command), step and write
        with it (realtime; lockstep: the command input steps)."""
        with self._lock:
            cycle, loop = self.cycle, self.loop
            if cycle is None or loop is None:
                return
            if not (cycle.sample is not None if self.lockstep else cycle.realtime_read(ns)):
                return
            units, sample = cycle.units, cycle.sample
        bus = intra_process.current()
        if bus is not None and not self.lockstep and self.late.skip(ns, sample,
                                                                    paced=self.hardware):
            with bus.remote_only():  # the loop fell behind: the chain skips this sample
                self._publish_measurements(ns, units)
        else:
            self._publish_measurements(ns, units)
        if not self.lockstep:
            with self._lock:
                if self.cycle is cycle:
                    cycle.realtime_step(ns, ns - loop.t0)

    def _drive_lockstep(self, spin_once: Callable[[float], None],
                        stopped: Callable[[], bool]) -> None:
        """Lockstep: :meth:`SampleLoop.drive_lockstep` in the executor's thread."""
        loop, bus = self.loop, intra_process.current()
        if loop is not None and bus is not None:
            loop.drive_lockstep(spin_once, stopped, flush=bus.flush,
                                housekeeping=self.housekeeping)

    def _drive_realtime(self, loop: SampleLoop, spin_once: Callable[[float], None],
                        stopped: Callable[[], bool], *, paced: bool) -> None:
        """Realtime: the 1 kHz loop in the executor's thread (see the module docstring);
        ``paced``: by the card (samples available, then read)."""
        backend = self.bridge.backend if self.bridge is not None else None

        def ready() -> bool:  # None: the card cannot tell, the read will (and blocks)
            n = None if backend is None else backend.samples_available()
            return n is None or n > 0

        bus = intra_process.current()
        loop.run_realtime(delay_s=0.0 if paced else 0.2, wait_until=loop.spinning_wait(
            spin_once, lambda: stopped() or loop.stop_event.is_set(),
            housekeeping=lambda: self._slack(loop), ready=ready if paced else None,
            flush=bus.flush if bus is not None else _nothing,
            quiet=bus is not None and not bus.dds_inputs()))

    def _slack(self, loop: SampleLoop) -> bool:
        """Realtime, the sample's command is in: count the command topic's publishers
        every ``SOURCE_CHECK_SAMPLES``, else the queued housekeeping; whether it did
        anything."""
        cycle = self.cycle
        if cycle is None or loop.k - self._sources_k < SOURCE_CHECK_SAMPLES:
            return self.housekeeping()
        self._sources_k = loop.k
        count = self.count_publishers(self.command_topic())  # the graph cache: ~50 us
        with self._lock:
            cycle.sources_counted(count)
        return True
