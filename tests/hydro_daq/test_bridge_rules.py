"""The DAQ bridge's rules without ROS: the lockstep command watchdog, which command applies
to which lockstep sample, arming and autostart, the configuration from the parameters and
the run record (hydro_daq.watchdog, .lockstep, .arming, .bridge_config, .health)."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from typing import Any

import pytest

from hydro_daq._files import shipped_config_path
from hydro_daq.arming import (
    AUTOSTART_STEADY_NS,
    SteadyCommands,
    autostart_ready,
    command_age_refusal,
)
from hydro_daq.bridge import Cycle
from hydro_daq.bridge_config import bridge_config, check_node_parameters, load_rig_files
from hydro_daq.errors import SafetyError
from hydro_daq.health import RunRecord, applied, diagnostic_status
from hydro_daq.lockstep import Match, match_command
from hydro_daq.safety import Command, Decision, Event, Reason, State, default_safety_config
from hydro_daq.watchdog import MIN_WAIT_NS, Action, LockstepWatchdog, run_watchdog
from hydro_plant.errors import ParameterError

MS = 1_000_000
TIMEOUT, TRIP = 20 * MS, 2000 * MS
WD = LockstepWatchdog(TIMEOUT, TRIP)


def node_params(**changes: Any) -> dict[str, Any]:
    """The daq node's parameters this module reads, at their schema defaults."""
    p = {"mode": "pump", "backend": "sim", "clock": "lockstep", "params_file": "",
         "channel_map_file": "", "calibration_file": "", "supply_pressure": 8.3,
         "watchdog_timeout": 0.020, "pump_rate_limit": 5000.0, "spool_rate_limit": 2000.0,
         "bad_command_limit": 0, "max_pressure": 0.0, "stroke_limits": [],
         "autostart": False, "allow_autostart_on_hardware": False, "sim_fault": "",
         "sim_noise": True}
    p.update(changes)
    return p


def test_the_rules_import_without_rclpy() -> None:
    """In a fresh interpreter (the suite's conftest imports rclpy itself)."""
    code = ("import sys, hydro_daq.watchdog, hydro_daq.lockstep, hydro_daq.arming, "
            "hydro_daq.bridge_config, hydro_daq.health; print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------------- lockstep watchdog
@pytest.mark.parametrize(("silent_ns", "held", "action"), [
    (TIMEOUT - 1, False, Action.NONE),
    (TIMEOUT, False, Action.HOLD),  # exactly at the timeout: held
    (TIMEOUT, True, Action.NONE),  # one hold per silence
    (TRIP - 1, True, Action.NONE),
    (TRIP, True, Action.TRIP),  # exactly at the trip timeout: tripped
    (TRIP, False, Action.TRIP),
])
def test_watchdog_holds_then_trips_at_its_timeouts(silent_ns: int, held: bool,
                                                   action: Action) -> None:
    since = 7 * MS
    assert WD.decide(since + silent_ns, since, watching=True, held=held).action == action


@pytest.mark.parametrize("silent_ns", [0, TIMEOUT, TRIP, 10 * TRIP])
def test_watchdog_does_nothing_while_not_watching(silent_ns: int) -> None:
    """No command yet after arming (or not armed, or not running): no hold, no trip."""
    assert WD.decide(silent_ns, 0, watching=False, held=False).action == Action.NONE


@pytest.mark.parametrize(("silent_ns", "wait_ns"), [
    (0, TIMEOUT), (TIMEOUT - 3 * MS, 3 * MS), (TIMEOUT - 1, MIN_WAIT_NS),
    (TRIP - 5 * MS, 5 * MS)])
def test_watchdog_sleeps_until_the_next_deadline(silent_ns: int, wait_ns: int) -> None:
    assert WD.decide(silent_ns, 0, watching=True, held=True).wait_ns == wait_ns


def test_watchdog_never_sleeps_longer_than_its_timeout() -> None:
    wd = LockstepWatchdog(2 * MS, TRIP)
    waits = [wd.decide(s, 0, watching=w, held=True).wait_ns
             for s in (0, 3 * MS, TRIP) for w in (True, False)]
    assert max(waits) == 2 * MS


def test_a_command_between_hold_and_trip_is_applied_and_releases_the_hold() -> None:
    """The hold does not latch: the command of the pending sample applies as usual, the
    next sample goes out (the node resets ``held`` and the wall time it waits since) and
    the watchdog stays quiet until a new silence reaches the timeout."""
    sent = 0
    hold = WD.decide(sent + TIMEOUT + 5 * MS, sent, watching=True, held=False)
    assert hold.action == Action.HOLD
    arrived = sent + TIMEOUT + 30 * MS  # before the trip
    assert match_command(4 * MS, 4 * MS, running=True,
                         duplicate_window_ns=TIMEOUT) == Match.CURRENT
    after = WD.decide(arrived + TIMEOUT - 1, arrived, watching=True, held=False)
    assert after.action == Action.NONE
    assert WD.decide(arrived + TIMEOUT, arrived, watching=True, held=False).action == Action.HOLD


def test_watchdog_trip_message_names_the_sample_and_limits() -> None:
    text = WD.trip_message(42, TRIP + 3 * MS)
    assert "sample 42" in text and "2003 ms" in text and "< 2000 ms" in text


def test_a_late_watchdog_step_is_reported_with_what_held_it_up() -> None:
    """The watchdog thread reports a step that ended ``late_ns`` after it was due (on a
    clock of the test's: steps 3, 5 and 7 take 80 ms, as a lock held elsewhere would, and
    the wait before step 9 ends 60 ms late), up to ``reports`` times; steps on time, and
    late ones while nothing is watched, are not reported."""
    now = [0]
    stop, steps, warnings = threading.Event(), [], []

    def step() -> int:
        steps.append(len(steps))
        if len(steps) in (3, 5, 7):
            now[0] += 80 * MS
        if len(steps) == 30:
            stop.set()
        return MS

    def wait(seconds: float) -> None:
        now[0] += round(seconds * 1e9) + (60 * MS if len(steps) == 8 else 0)

    def run(**kw: Any) -> None:
        now[0] = 0
        steps.clear()
        warnings.clear()
        stop.clear()
        run_watchdog(step, stop, warn=warnings.append, late_ns=50 * MS, clock=lambda: now[0],
                     wait=wait, **kw)

    run(reports=5)
    assert len(steps) == 30
    assert [(float(m.group(1)), float(m.group(2))) for m in
            (re.search(r"woke ([0-9.]+) ms late.*took ([0-9.]+) ms", w) for w in warnings)] \
        == [(0.0, 80.0)] * 3 + [(60.0, 0.0)]
    run(reports=2)
    assert len(warnings) == 2 and "no more of these" in warnings[1] \
        and "no more" not in warnings[0]
    run(watched=lambda: False)
    assert len(steps) == 30 and warnings == []  # nothing watched: nothing depended on it


@pytest.mark.parametrize(("timeout", "trip"), [(0, TRIP), (TIMEOUT, -1), (1.5, TRIP)])
def test_watchdog_refuses_bad_timeouts(timeout: Any, trip: Any) -> None:
    with pytest.raises(SafetyError, match="out of range"):
        LockstepWatchdog(timeout, trip)


def test_watchdog_from_the_node_parameters_in_seconds() -> None:
    assert LockstepWatchdog.from_seconds(0.020, 2.0) == WD


# ---------------------------------------------------------------------- lockstep matching
K_NS = 100 * MS  # the pending sample


@pytest.mark.parametrize(("stamp_ns", "match"), [
    (K_NS, Match.CURRENT),
    (K_NS - 1 * MS, Match.DUPLICATE),  # the previous sample's command again
    (K_NS - TIMEOUT, Match.DUPLICATE),  # the edge of the window
    (K_NS - TIMEOUT - 1 * MS, Match.STALE),
    (K_NS + 1 * MS, Match.FUTURE),
])
def test_lockstep_command_matching(stamp_ns: int, match: Match) -> None:
    assert match_command(stamp_ns, K_NS, running=True, duplicate_window_ns=TIMEOUT) == match


@pytest.mark.parametrize("stamp_ns", [K_NS, K_NS - 1 * MS, 0, K_NS + 1 * MS])
def test_lockstep_commands_before_the_run_are_idle(stamp_ns: int) -> None:
    assert match_command(stamp_ns, K_NS, running=False,
                         duplicate_window_ns=TIMEOUT) == Match.IDLE


@pytest.mark.parametrize(("match", "judged"), [
    (Match.STALE, True), (Match.FUTURE, True), (Match.CURRENT, False),
    (Match.DUPLICATE, False), (Match.IDLE, False)])
def test_only_stale_and_future_commands_are_judged(match: Match, judged: bool) -> None:
    assert match.judged is judged


# ---------------------------------------------------------------------- arming, autostart
@pytest.mark.parametrize(("newest", "refused"), [
    (None, True), (1000 * MS - TIMEOUT, False), (1000 * MS - TIMEOUT - 1, True),
    (1000 * MS, False)])
def test_activation_refused_for_an_old_or_missing_command(newest: int | None,
                                                          refused: bool) -> None:
    reason = command_age_refusal(1000 * MS, newest, TIMEOUT)
    assert (reason is not None) is refused
    if refused:
        assert reason is not None and "arm() refused" in reason and "< 20 ms" in reason


def test_steady_commands_need_no_gap_of_half_the_watchdog_time() -> None:
    steady = SteadyCommands(TIMEOUT // 2)
    for k in range(0, 300):
        steady.note(k * MS, taken=k % 5 == 0)  # a command every 5 ms
    assert steady.since_ns == 0
    assert steady.steady(299 * MS) and not steady.steady(AUTOSTART_STEADY_NS - 1)


def test_a_gap_of_half_the_watchdog_time_restarts_the_steady_run() -> None:
    steady = SteadyCommands(TIMEOUT // 2)
    steady.note(0, taken=True)
    for k in range(1, TIMEOUT // 2 // MS + 1):
        steady.note(k * MS, taken=False)
    assert steady.since_ns is None
    steady.note(11 * MS, taken=True)
    steady.note(12 * MS, taken=False)
    assert steady.since_ns == 11 * MS


def test_no_command_is_never_steady() -> None:
    steady = SteadyCommands(TIMEOUT // 2)
    steady.note(0, taken=False)
    assert steady.since_ns is None and not steady.steady(10**12)


@pytest.mark.parametrize(("kw", "ready"), [
    ({}, True),
    ({"inactive": False}, False),
    ({"publishers": 0}, False),
    ({"lockstep": False}, False),  # realtime: not yet steady
    ({"lockstep": False, "running": True, "steady": True}, True),
    ({"lockstep": False, "running": False, "steady": True}, False),
])
def test_autostart_ready(kw: dict[str, Any], ready: bool) -> None:
    args = {"inactive": True, "publishers": 1, "lockstep": True, "running": False,
            "steady": False, **kw}
    assert autostart_ready(**args) is ready


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize(("changes", "match"), [
    ({"backend": "nidaqmx", "clock": "lockstep"}, "'clock' = 'lockstep'"),
    ({"backend": "nidaqmx", "clock": "realtime", "autostart": True}, "'autostart' = true"),
    ({"backend": "nidaqmx", "clock": "realtime", "sim_fault": "stuck:position=1"},
     "'sim_fault'"),
])
def test_parameter_combinations_refused_with_the_card(changes: dict[str, Any],
                                                      match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        check_node_parameters(node_params(**changes))


def test_parameter_combinations_allowed() -> None:
    check_node_parameters(node_params())
    check_node_parameters(node_params(backend="nidaqmx", clock="realtime", autostart=True,
                                      allow_autostart_on_hardware=True))


def test_a_bad_sim_fault_is_refused_early() -> None:
    with pytest.raises(SafetyError, match="kind 'melted'"):
        check_node_parameters(node_params(sim_fault="melted:position"))


def test_a_channel_map_of_the_other_circuit_is_refused() -> None:
    with pytest.raises(ParameterError, match="a valve circuit map"):
        load_rig_files(node_params(channel_map_file=shipped_config_path("valve_channels.yaml")))


@pytest.mark.parametrize("mode", ["pump", "valve"])
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_limits_from_the_default_parameters(mode: str, clock: str) -> None:
    p = node_params(mode=mode, clock=clock, supply_pressure=7.5)
    rig, cmap, cal = load_rig_files(p)
    config = bridge_config(p, rig, cmap, cal)
    s = config.safety
    base = default_safety_config(cmap, cal, rig)
    max_speed = rig.pump_circuit.max_speed_rpm / 60.0
    for out, ref in zip(s.outputs, base.outputs, strict=True):
        assert out.limit == ref.limit and out.safe == ref.safe
        if out.key.endswith("_rev_per_s"):  # valid up to the controller's saturation
            cal_range = cal[out.key.removesuffix("_rev_per_s")].range
            assert out.valid == (min(cal_range[0], -max_speed), max(cal_range[1], max_speed))
        else:
            assert out.valid == ref.valid
    expected_p = 20.0 if mode == "pump" else 7.5 + 1.0  # the relief set to supply_pressure
    assert s.max_pressure_MPa == pytest.approx(expected_p, abs=1e-12)
    assert s.stroke_limits_mm == (2.0, rig.cylinder.stroke_mm - 2.0)
    assert s.command_timeout_ns == s.max_command_age_ns == TIMEOUT
    assert s.max_command_lead_ns == (0 if clock == "lockstep" else base.max_command_lead_ns)
    assert s.bad_command_limit == 0
    if mode == "valve":
        assert config.fixed_commands == {
            "supply_speed_command_rev_per_s": rig.valve_circuit.supply_pump_speed_rpm / 60.0}
    else:
        assert config.fixed_commands == {}


@pytest.mark.parametrize(("changes", "checked"), [
    ({}, True), ({"sim_noise": False}, False),
    ({"backend": "nidaqmx", "clock": "realtime", "sim_noise": False}, True)])
def test_stuck_sensors_are_checked_unless_the_simulation_is_noise_free(changes, checked) -> None:
    p = node_params(**changes)
    rig, cmap, cal = load_rig_files(p)
    repeats = bridge_config(p, rig, cmap, cal).safety.stuck_repeats
    assert bool(repeats) == checked and set(repeats) <= {"position", "pressure_a",
                                                         "pressure_b", "pressure_s"}


def test_limits_from_set_parameters() -> None:
    p = node_params(watchdog_timeout=0.05, pump_rate_limit=100.0, bad_command_limit=3,
                    max_pressure=15.0, stroke_limits=[10.0, 90.0])
    rig, cmap, cal = load_rig_files(p)
    s = bridge_config(p, rig, cmap, cal).safety
    assert (s.command_timeout_ns, s.max_command_age_ns) == (50 * MS, 50 * MS)
    assert {o.max_rate_per_s for o in s.outputs} == {100.0}
    assert (s.bad_command_limit, s.max_pressure_MPa, s.stroke_limits_mm) == \
        (3, 15.0, (10.0, 90.0))


# ---------------------------------------------------------------------- run record
def _cycle(*events: Event, commanded: bool = True) -> Cycle:
    return Cycle(Decision({}, True, State.ARMED, events, commanded), {}, True)


def test_a_command_counts_as_applied_only_when_it_reached_the_outputs() -> None:
    cmd = Command(5 * MS, {})
    bad = Event(5 * MS, "bad_command", Reason.COMMAND_STALE)
    assert applied(_cycle(), cmd)
    assert not applied(_cycle(), None)
    assert not applied(_cycle(commanded=False), cmd)
    assert not applied(_cycle(bad), cmd)


def test_record_counts_applied_commands_and_their_times() -> None:
    rec = RunRecord()
    assert rec.note_cycle(5 * MS, _cycle(), Command(4 * MS, {}), wall_ns=123)
    assert not rec.note_cycle(6 * MS, _cycle(), None, wall_ns=456)
    assert rec.counts["commands_applied"] == 1
    assert (rec.last_command_sample_ns, rec.last_command_wall_ns) == (5 * MS, 123)


def test_record_keeps_a_trip_once_and_counts_refusals() -> None:
    rec = RunRecord()
    trip = Event(9 * MS, "trip", Reason.OVER_PRESSURE, "p_a 30 MPa")
    bad = Event(8 * MS, "bad_command", Reason.COMMAND_STALE)
    lines, new = rec.note_events([bad, trip], trips=1, wall_ns=77)
    assert new and lines[0][0] == "error" and "TRIP over_pressure" in lines[0][1]
    assert rec.trip_info == {"reason": "over_pressure", "message": "p_a 30 MPa",
                             "sample_ns": 9 * MS, "wall_ns": 77}
    lines, new = rec.note_events([trip], trips=1, wall_ns=88)  # the latched trip again
    assert not new and lines == [] and rec.trip_info["wall_ns"] == 77
    assert rec.stats()["rejected_command_stale"] == 1 and rec.stats()["trip_reason"] == \
        "over_pressure"


def test_record_safe_since_is_the_first_safe_write() -> None:
    rec = RunRecord()
    rec.note_outputs(False, wall_ns=10)
    rec.note_outputs(True, wall_ns=20)
    rec.note_outputs(True, wall_ns=30)
    assert rec.safe_since_wall_ns == 20 and rec.counts["outputs_published"] == 3
    rec.note_outputs(False, wall_ns=40)
    assert rec.safe_since_wall_ns == 0


@pytest.mark.parametrize(("state", "configured", "error", "level", "message"), [
    ("tripped", True, "", "error", "tripped: stroke_limit: at 98 mm"),
    ("unconfigured", False, "", "warn", "unconfigured"),
    ("unconfigured", False, "no driver", "error", "unconfigured: no driver"),
    ("armed", True, "", "ok", "armed"),
    ("disarmed", True, "", "warn", "disarmed (measurement faults: wire_break)"),
])
def test_diagnostic_status(state: str, configured: bool, error: str, level: str,
                           message: str) -> None:
    trip = {"reason": "stroke_limit", "message": "at 98 mm"}
    assert diagnostic_status(state, configured=configured, trip=trip, faults="wire_break",
                             last_error=error) == (level, message)
