"""The DAQ bridge's per-sample loop without ROS (hydro_daq.cycle), driven on the simulated
card: good commands are written, bad ones write the safe values and trip, read errors
trip daq_fault, lockstep matching, the lockstep watchdog's hold and trip, sim faults."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import pytest

from hydro_daq.backends.base import Sample
from hydro_daq.backends.sim import SimBackend
from hydro_daq.bridge import Bridge, BridgeConfig, SimFault
from hydro_daq.calibration import default_calibration
from hydro_daq.channels import default_channel_map
from hydro_daq.cycle import (
    MAX_READ_ERRORS,
    PERIOD_NS,
    BridgeCycle,
    Hooks,
    LateSamples,
    command_values,
)
from hydro_daq.errors import DaqError
from hydro_daq.lockstep import Match
from hydro_daq.safety import Reason, State, default_safety_config
from hydro_daq.watchdog import LockstepWatchdog
from hydro_plant.params import RigParams

MS = 1_000_000
P1, P2 = "pump1_speed_command_rev_per_s", "pump2_speed_command_rev_per_s"
WATCHDOG = LockstepWatchdog(20 * MS, 2000 * MS)


class FailingReads(SimBackend):
    """The simulated card whose reads fail while ``failing`` is set."""

    failing = False

    def read(self) -> Sample:
        if self.failing:
            raise DaqError("read: card gone", code="io")
        return super().read()


class Recorder:
    """The node's side: what was published, logged, asked for."""

    def __init__(self) -> None:
        self.outputs: list[tuple[int, list[float]]] = []
        self.measurements: list[int] = []
        self.logs: list[tuple[str, str]] = []
        self.trips = self.stops = 0
        self.pauses: list[float] = []
        self.errors: list[str] = []
        self.mono_ns = 0

    def hooks(self) -> Hooks:
        def new_trip() -> None:
            self.trips += 1

        def stop() -> None:
            self.stops += 1

        return Hooks(publish_measurements=lambda ns, _u: self.measurements.append(ns),
                     publish_outputs=lambda ns, v: self.outputs.append((ns, v)),
                     log=lambda level, text: self.logs.append((level, text)),
                     new_trip=new_trip, error=self.errors.append, stop=stop,
                     wall_ns=lambda: 1, monotonic_ns=lambda: self.mono_ns,
                     pause=self.pauses.append)


def _cycle(*, lockstep: bool, faults: tuple[SimFault, ...] = (),
           fault_ns: int | None = None) -> tuple[BridgeCycle, Recorder]:
    rig = RigParams()
    cmap = default_channel_map("pump")
    cal = default_calibration(rig)
    bridge = Bridge(BridgeConfig(cmap, cal, default_safety_config(cmap, cal, rig)),
                    FailingReads(cmap, cal, rig, noise=False))
    bridge.open()
    rec = Recorder()
    cycle = BridgeCycle(bridge, lockstep=lockstep, watchdog=WATCHDOG, sim_faults=faults,
                        sim_fault_ns=fault_ns, hooks=rec.hooks())
    cycle.start()
    return cycle, rec


def _armed_realtime() -> tuple[BridgeCycle, Recorder]:
    cycle, rec = _cycle(lockstep=False)
    cycle.realtime_sample(0, 0)  # a checked sample: arming needs one
    cycle.arm(0)
    return cycle, rec


def _offer(cycle: BridgeCycle, ns: int, n1: float, n2: float) -> None:
    cycle.offer(cycle.receive(ns, {P1: n1, P2: n2}))


def test_the_cycle_imports_without_rclpy() -> None:
    code = "import sys, hydro_daq.cycle; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "False"


def test_a_good_realtime_command_is_written_from_the_next_sample() -> None:
    cycle, rec = _armed_realtime()
    _offer(cycle, 0, -1.0, 1.0)
    cycle.realtime_sample(MS, MS)
    assert rec.outputs[-1] == (MS, pytest.approx([-0.2, 0.2, 1.0], abs=1e-9))  # 0.2 V/(rev/s)
    assert cycle.record.counts["commands_applied"] == 1
    assert rec.measurements == [0, MS]


@pytest.mark.parametrize("n1, reason", [(float("nan"), Reason.COMMAND_NOT_FINITE),
                                        (100.0, Reason.COMMAND_OUT_OF_RANGE)])
def test_a_bad_command_writes_the_safe_values_and_trips(n1: float, reason: Reason) -> None:
    cycle, rec = _armed_realtime()
    _offer(cycle, 0, n1, 0.0)
    cycle.realtime_sample(MS, MS)
    assert rec.outputs[-1] == (MS, [0.0, 0.0, 0.0])
    assert cycle.bridge.supervisor.trip_reason == reason
    assert rec.trips == 1 and cycle.record.trip_info["reason"] == reason.value
    assert cycle.record.counts["commands_applied"] == 0


def test_a_read_error_trips_daq_fault_with_the_outputs_safe() -> None:
    cycle, rec = _armed_realtime()
    cycle.bridge.backend.failing = True  # type: ignore[attr-defined]
    cycle.realtime_sample(MS, MS)
    assert cycle.bridge.supervisor.trip_reason == Reason.DAQ_FAULT
    assert rec.outputs[-1] == (MS, [0.0, 0.0, 0.0])
    assert rec.errors == ["read: card gone"] and rec.pauses == [0.001]
    assert cycle.record.counts["backend_errors"] == 1 and rec.stops == 0


def test_read_errors_in_a_row_stop_the_loop() -> None:
    cycle, rec = _armed_realtime()
    cycle.bridge.backend.failing = True  # type: ignore[attr-defined]
    for k in range(1, MAX_READ_ERRORS + 1):
        cycle.realtime_sample(k * MS, k * MS)
    assert rec.stops == 1 and len(rec.pauses) == MAX_READ_ERRORS - 1
    assert rec.logs[-1][0] == "error" and "read errors in a row" in rec.logs[-1][1]


def test_commands_while_disarmed_are_counted_as_ignored_and_reach_nothing() -> None:
    cycle, rec = _cycle(lockstep=False)
    cycle.realtime_sample(0, 0)
    _offer(cycle, 0, -1.0, 1.0)
    cycle.realtime_sample(MS, MS)
    assert cycle.record.counts["commands_ignored"] == 1
    assert rec.outputs[-1] == (MS, [0.0, 0.0, 0.0])


def test_lockstep_the_current_command_steps_and_the_rig_advances() -> None:
    cycle, rec = _cycle(lockstep=True)
    cycle.arm(0)
    stamps = []
    for ns in (0, PERIOD_NS):  # armed at 0: the first step is rate limited from the arming
        stamps.append(cycle.sample.time_ns if cycle.sample is not None else None)
        command = cycle.receive(ns, {P1: -1.0, P2: 1.0})
        assert cycle.lockstep_command(command, ns, running=True, arrived_ns=0) == Match.CURRENT
        cycle.lockstep_apply(ns)
    assert rec.outputs[-1] == (PERIOD_NS, pytest.approx([-0.2, 0.2, 1.0], abs=1e-9))
    assert stamps[1] == stamps[0] + PERIOD_NS  # type: ignore[operator]


def test_lockstep_a_stale_command_is_judged_at_the_pending_sample_and_refused() -> None:
    cycle, rec = _cycle(lockstep=True)
    cycle.arm(0)
    pending = 500 * MS
    command = cycle.receive(100 * MS, {P1: -1.0, P2: 1.0})
    match = cycle.lockstep_command(command, pending, running=True, arrived_ns=0)
    cycle.judge(pending, command, match)
    assert match == Match.STALE
    assert cycle.bridge.supervisor.trip_reason == Reason.COMMAND_STALE
    assert rec.outputs[-1] == (pending, [0.0, 0.0, 0.0])


def _lockstep_commanded() -> tuple[BridgeCycle, Recorder]:
    cycle, rec = _cycle(lockstep=True)
    cycle.arm(0)
    cycle.lockstep_command(cycle.receive(0, {P1: -1.0, P2: 1.0}), 0, running=True,
                           arrived_ns=0)
    cycle.lockstep_apply(0)  # the pending sample (1) went out at monotonic 0
    return cycle, rec


def test_lockstep_watchdog_holds_the_outputs_safe_then_trips() -> None:
    cycle, rec = _lockstep_commanded()
    rec.mono_ns = 20 * MS
    cycle.watchdog_step(1, running=True)
    assert rec.outputs[-1] == (MS, [0.0, 0.0, 0.0])
    assert cycle.record.counts["watchdog_holds"] == 1
    assert cycle.bridge.supervisor.state == State.ARMED  # held, not tripped
    rec.mono_ns = 2000 * MS
    cycle.watchdog_step(1, running=True)
    assert cycle.bridge.supervisor.trip_reason == Reason.COMMAND_TIMEOUT
    assert "no command for sample 1" in cycle.bridge.supervisor.trip_message


def test_lockstep_watchdog_does_nothing_while_the_run_is_not_going() -> None:
    cycle, rec = _lockstep_commanded()
    published = len(rec.outputs)
    rec.mono_ns = 5000 * MS
    cycle.watchdog_step(1, running=False)
    assert len(rec.outputs) == published and cycle.bridge.supervisor.state == State.ARMED


@pytest.mark.parametrize("lockstep", [True, False])
def test_sim_faults_are_injected_when_due(lockstep: bool) -> None:
    fault: Any = SimFault("broken_wire", "pressure_a")
    cycle, rec = _cycle(lockstep=lockstep, faults=(fault,), fault_ns=3 * MS)
    cycle.maybe_inject(2 * MS)
    assert not any("injected" in text for _, text in rec.logs)
    cycle.maybe_inject(3 * MS)
    assert [text for _, text in rec.logs if "injected" in text] == [
        "sim faults injected at 0.003 s: broken_wire:pressure_a"]
    cycle.maybe_inject(4 * MS)  # once
    assert sum("injected" in text for _, text in rec.logs) == 1


# --------------------------------------------------------------------------- the fast path
def test_fast_path_the_command_offered_between_read_and_step_is_written_in_the_same_cycle(
        ) -> None:
    """Composed on the fast path the chain runs within the sample's publication, between
    :meth:`realtime_read` and :meth:`realtime_step`: its command is written at once."""
    cycle, rec = _armed_realtime()
    assert cycle.realtime_read(MS)
    _offer(cycle, MS, -1.0, 1.0)  # what the controller answers to sample 1
    cycle.realtime_step(MS, MS)
    assert rec.outputs[-1] == (MS, pytest.approx([-0.2, 0.2, 1.0], abs=1e-9))
    assert cycle.record.counts["commands_applied"] == 1


def test_fast_path_a_read_error_leaves_nothing_to_publish_or_step() -> None:
    cycle, rec = _armed_realtime()
    cycle.bridge.backend.failing = True  # type: ignore[attr-defined]
    assert not cycle.realtime_read(MS)
    assert cycle.bridge.supervisor.trip_reason == Reason.DAQ_FAULT


def test_fast_path_realtime_watchdog_holds_at_the_stalled_samples_stamp() -> None:
    """Realtime on the fast path the loop runs the chain: a stall in it leaves the sample
    unanswered, and the wall-clock watchdog holds and trips at its stamp."""
    cycle, rec = _armed_realtime()
    t0 = 1_000_000 * MS  # the realtime stamps: wall-clock time of sample 0
    rec.mono_ns = 0
    assert cycle.realtime_read(t0 + MS)  # sample 1 goes out at monotonic 0
    _offer(cycle, t0 + MS, -1.0, 1.0)
    cycle.realtime_step(t0 + MS, MS)
    assert cycle.realtime_read(t0 + 2 * MS)  # sample 2: the chain stalls in it
    rec.mono_ns = 20 * MS
    cycle.watchdog_step(2, running=True, t0_ns=t0)
    assert rec.outputs[-1] == (t0 + 2 * MS, [0.0, 0.0, 0.0])
    assert cycle.record.counts["watchdog_holds"] == 1
    rec.mono_ns = 2000 * MS
    cycle.watchdog_step(2, running=True, t0_ns=t0)
    assert cycle.bridge.supervisor.trip_reason == Reason.COMMAND_TIMEOUT
    assert cycle.bridge.supervisor.trip_message.startswith("realtime")


@pytest.mark.parametrize("wall_ms, backlog, paced, late", [
    (1.5, 0, False, False),  # within its period: on time
    (2.5, 0, False, True),  # its deadline passed
    (9.0, 0, True, False),  # the card: the wall clock says nothing
    (1.0, 2, True, True),  # the card: more samples wait
])
def test_a_late_sample_skips_the_chain(wall_ms: float, backlog: int, paced: bool,
                                       late: bool) -> None:
    sample = Sample(index=1, time_ns=MS, volts={}, backlog=backlog)
    skip = LateSamples().skip(MS, sample, paced=paced, wall_ns=lambda: int(wall_ms * MS))
    assert skip == late


def test_a_loop_that_stays_behind_still_runs_every_tenth_sample_through_the_chain() -> None:
    late = LateSamples(max_skipped=9)
    skips = [late.skip(k * MS, None, paced=False, wall_ns=lambda: 10 ** 12)
             for k in range(30)]
    assert [i for i, s in enumerate(skips) if not s] == [9, 19, 29]
    assert late.skipped == 27


@pytest.mark.parametrize("mode, position, velocity, values, pair", [
    ("pump", [], [2 * 3.141592653589793, -4 * 3.141592653589793],
     {"pump1_speed_command_rev_per_s": 1.0, "pump2_speed_command_rev_per_s": -2.0},
     (1.0, -2.0)),
    ("valve", [2.5], [], {"spool_command_V": 2.5}, (2.5, 0.0)),
])
def test_command_values_from_the_joint_state_arrays(mode, position, velocity, values,
                                                    pair) -> None:
    got, got_pair = command_values(mode, position, velocity)
    assert got == pytest.approx(values) and got_pair == pytest.approx(pair)


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_a_command_without_its_values_has_no_keys(mode: str) -> None:
    values, pair = command_values(mode, [], [1.0])
    assert values == {} and all(v != v for v in pair)  # NaN: the loop counts it invalid
