"""The safety supervisor: states, trips, command checks, watchdog, limits."""

from __future__ import annotations

import math
from dataclasses import replace
from types import MappingProxyType

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from hydro_daq.calibration import default_calibration
from hydro_daq.channels import default_channel_map
from hydro_daq.errors import SafetyError
from hydro_daq.safety import (
    Command,
    OutputLimit,
    Reason,
    SafetyConfig,
    State,
    Supervisor,
    default_safety_config,
)
from hydro_plant.errors import HydroError

MS = 1_000_000
P1, P2 = "pump1_speed_command_rev_per_s", "pump2_speed_command_rev_per_s"
SAFE = {P1: 0.0, P2: 0.0}
RATE = 1000.0  # rev/s per s: 1 rev/s per 1 ms cycle
VOLTS = {"pressure_a": 1.0, "position": 5.0}
UNITS = {"pressure_a_MPa": 4.0, "pressure_b_MPa": 8.0, "position_mm": 50.0}


def _config(**changes: object) -> SafetyConfig:
    options: dict = dict(
        outputs=(OutputLimit(P1, valid=(-50.0, 50.0), limit=(-40.0, 40.0), max_rate_per_s=RATE),
                 OutputLimit(P2, valid=(-50.0, 50.0), limit=(-40.0, 40.0), max_rate_per_s=RATE,
                             extension_weight=1.0)),
        max_pressure_MPa=20.0, stroke_limits_mm=(2.0, 98.0),
        wire_break_V={"pressure_a": -0.5, "position": -0.5})
    options.update(changes)
    return SafetyConfig(**options)


def _armed(now: int = 0, **changes: object) -> Supervisor:
    sup = Supervisor(_config(**changes))
    sup.step(now, volts=VOLTS, units=UNITS)
    sup.arm(now)
    return sup


def _step(sup: Supervisor, now: int, values: dict | None = None, *, stamp: int | None = None,
          volts: dict | None = None, units: dict | None = None):
    cmd = None if values is None else Command(now if stamp is None else stamp, values)
    return sup.step(now, volts=volts or VOLTS, units=units or UNITS, command=cmd)


def test_safety_errors_are_hydro_errors() -> None:
    assert issubclass(SafetyError, HydroError)


def test_outputs_are_safe_and_disabled_until_armed() -> None:
    sup = Supervisor(_config())
    d = _step(sup, MS, {P1: 5.0, P2: 5.0})
    assert d.state == State.DISARMED and d.outputs == SAFE and not d.enable and not d.commanded


def test_unconfigured_supervisor_writes_nothing_and_cannot_arm() -> None:
    sup = Supervisor()
    assert _step(sup, 0, {P1: 1.0, P2: 1.0}).outputs == {}
    with pytest.raises(SafetyError, match="not allowed in state unconfigured"):
        sup.arm(0)


def test_arm_needs_a_checked_measurement() -> None:
    with pytest.raises(SafetyError, match="no measurement checked yet"):
        Supervisor(_config()).arm(0)


def test_arm_is_refused_while_a_check_fails() -> None:
    sup = Supervisor(_config())
    d = _step(sup, 0, volts={"pressure_a": -2.5, "position": 5.0})
    assert [e.kind for e in d.events] == ["fault"] and d.events[0].reason == Reason.WIRE_BREAK
    with pytest.raises(SafetyError, match="failed a check .*wire_break"):
        sup.arm(0)
    _step(sup, MS)
    assert sup.arm(MS).kind == "armed"


def test_arm_only_from_disarmed() -> None:
    sup = _armed()
    with pytest.raises(SafetyError, match="not allowed in state armed"):
        sup.arm(MS)


def test_a_trip_stays_until_reset_and_rearm() -> None:
    sup = _armed()
    assert _step(sup, MS, {P1: 1.0, P2: 1.0}).commanded
    d = _step(sup, 2 * MS, {P1: 1.0, P2: 1.0}, units={**UNITS, "pressure_b_MPa": 25.0})
    assert d.state == State.TRIPPED and d.outputs == SAFE and not d.enable
    assert [(e.kind, e.reason) for e in d.events] == [("trip", Reason.OVER_PRESSURE)]
    for k in range(3, 8):  # good commands and measurements do not un-trip
        d = _step(sup, k * MS, {P1: 1.0, P2: 1.0})
        assert d.state == State.TRIPPED and d.outputs == SAFE and not d.enable
    with pytest.raises(SafetyError, match=r"tripped \(over_pressure: .*call reset\(\) first"):
        sup.arm(8 * MS)
    assert sup.reset(8 * MS).kind == "reset" and sup.state == State.DISARMED
    _step(sup, 9 * MS)
    sup.arm(9 * MS)
    assert _step(sup, 10 * MS, {P1: 1.0, P2: 1.0}).commanded


def test_external_trip_while_disarmed_latches() -> None:
    sup = Supervisor(_config())
    _step(sup, 0)
    event = sup.trip(0, Reason.DAQ_FAULT, "read timed out")
    assert event.reason == Reason.DAQ_FAULT and sup.state == State.TRIPPED
    with pytest.raises(SafetyError, match="call reset"):
        sup.arm(MS)


@pytest.mark.parametrize("timeout_ms", [20, 5])
def test_watchdog_makes_the_output_safe_exactly_at_the_timeout(timeout_ms: int) -> None:
    sup = _armed(command_timeout_ns=timeout_ms * MS, max_command_age_ns=timeout_ms * MS)
    t0 = 10
    for k in range(1, t0 + 1):
        d = _step(sup, k * MS, {P1: 0.5, P2: 0.5})
    assert d.commanded
    for k in range(t0 + 1, t0 + timeout_ms):  # held while younger than the timeout
        d = _step(sup, k * MS)
        assert d.state == State.ARMED and d.outputs == {P1: 0.5, P2: 0.5}
    d = _step(sup, (t0 + timeout_ms) * MS)
    assert d.state == State.TRIPPED and d.outputs == SAFE and not d.enable
    assert sup.trip_reason == Reason.COMMAND_TIMEOUT


def test_watchdog_runs_from_arming_when_no_command_comes() -> None:
    sup = _armed(now=0)
    assert _step(sup, 19 * MS).state == State.ARMED
    assert _step(sup, 20 * MS).state == State.TRIPPED


def test_a_repeated_command_is_not_fresh() -> None:
    sup = _armed()
    cmd = Command(MS, {P1: 0.5, P2: 0.5})
    for k in range(1, 21):
        d = sup.step(k * MS, volts=VOLTS, units=UNITS, command=cmd if k < 5 else None)
    d = sup.step(21 * MS, volts=VOLTS, units=UNITS, command=cmd)  # same stamp: ignored
    assert d.state == State.TRIPPED and sup.trip_reason == Reason.COMMAND_TIMEOUT


def test_rate_limit_bounds_the_change_per_cycle() -> None:
    sup = _armed()
    outs = [_step(sup, k * MS, {P1: 40.0, P2: -40.0}) for k in range(1, 61)]
    p1 = [d.outputs[P1] for d in outs]
    steps = [b - a for a, b in zip([0.0, *p1[:-1]], p1, strict=True)]
    assert max(abs(s) for s in steps) <= RATE * 1e-3 + 1e-12
    assert_allclose(p1[:3], [1.0, 2.0, 3.0], rtol=0, atol=1e-12)
    assert p1[-1] == 40.0 and outs[-1].outputs[P2] == -40.0


def test_magnitude_limit_clips_valid_commands() -> None:
    sup = _armed(outputs=(OutputLimit(P1, valid=(-50.0, 50.0), limit=(-40.0, 40.0)),
                          OutputLimit(P2, valid=(-50.0, 50.0), limit=(-10.0, 10.0))))
    d = _step(sup, MS, {P1: 45.0, P2: -49.0})
    assert d.commanded and d.outputs == {P1: 40.0, P2: -10.0}


@pytest.mark.parametrize(("values", "stamp_offset", "reason"), [
    ({P1: math.nan, P2: 0.0}, 0, Reason.COMMAND_NOT_FINITE),
    ({P1: 0.0, P2: math.inf}, 0, Reason.COMMAND_NOT_FINITE),
    ({P1: -math.inf, P2: 0.0}, 0, Reason.COMMAND_NOT_FINITE),
    ({P1: 50.5, P2: 0.0}, 0, Reason.COMMAND_OUT_OF_RANGE),
    ({P1: 1.0, P2: 1.0}, -21 * MS, Reason.COMMAND_STALE),     # older than 20 ms
    ({P1: 1.0, P2: 1.0}, 2 * MS, Reason.COMMAND_STALE),       # from the future
    ({P1: 1.0, P2: 1.0}, -6 * MS, Reason.COMMAND_STALE),      # before the previous stamp
    ({P1: 1.0}, 0, Reason.COMMAND_MALFORMED),
    ({P1: 1.0, P2: 1.0, "spool_command_V": 0.0}, 0, Reason.COMMAND_MALFORMED),
    ({P1: "fast", P2: 1.0}, 0, Reason.COMMAND_MALFORMED),
])
def test_bad_commands_never_reach_the_output_and_trip(values: dict, stamp_offset: int,
                                                      reason: Reason) -> None:
    sup = _armed()
    for k in range(1, 6):
        assert _step(sup, k * MS, {P1: 3.0, P2: 3.0}).commanded  # last stamp 5 ms
    now = 10 * MS
    d = _step(sup, now, values, stamp=now + stamp_offset)
    assert d.outputs == SAFE and not d.enable and not d.commanded
    assert d.state == State.TRIPPED and sup.trip_reason == reason
    assert [e.kind for e in d.events] == ["bad_command", "trip"]


def test_bad_commands_below_the_limit_give_safe_outputs_without_a_trip() -> None:
    sup = _armed(bad_command_limit=2)
    _step(sup, MS, {P1: 0.5, P2: 0.5})
    for k in (2, 3):
        d = _step(sup, k * MS, {P1: math.nan, P2: 0.0})
        assert d.state == State.ARMED and d.outputs == SAFE and not d.commanded
    d = _step(sup, 4 * MS, {P1: 0.5, P2: 0.5})  # a good one resets the count
    assert d.commanded and d.outputs == {P1: 0.5, P2: 0.5}
    for k in (5, 6):
        assert _step(sup, k * MS, {P1: math.nan, P2: 0.0}).state == State.ARMED
    assert _step(sup, 7 * MS, {P1: math.nan, P2: 0.0}).state == State.TRIPPED
    assert sup.counters["bad_commands"] == 5


@pytest.mark.parametrize(("x", "p2", "trips"), [
    (99.0, 5.0, True),    # beyond the upper limit, extending further
    (99.0, -5.0, False),  # beyond it, but retracting
    (1.0, -5.0, True),    # below the lower limit, retracting further
    (1.0, 0.0, False),    # below it, standing
    (50.0, 40.0, False),
])
def test_stroke_soft_limits(x: float, p2: float, trips: bool) -> None:
    sup = _armed(outputs=(OutputLimit(P1, valid=(-50.0, 50.0), limit=(-40.0, 40.0)),
                          OutputLimit(P2, valid=(-50.0, 50.0), limit=(-40.0, 40.0),
                                      extension_weight=1.0)))
    d = _step(sup, MS, {P1: 0.0, P2: p2}, units={**UNITS, "position_mm": x})
    assert (d.state == State.TRIPPED) == trips
    if trips:
        assert sup.trip_reason == Reason.STROKE_LIMIT and d.outputs == SAFE


@pytest.mark.parametrize(("volts", "units", "reason"), [
    ({"pressure_a": -2.5, "position": 5.0}, UNITS, Reason.WIRE_BREAK),
    ({"pressure_a": 1.0, "position": -0.6}, UNITS, Reason.WIRE_BREAK),
    ({"position": 5.0}, UNITS, Reason.SENSOR_INVALID),
    (VOLTS, {**UNITS, "pressure_b_MPa": math.nan}, Reason.SENSOR_INVALID),
    (VOLTS, {**UNITS, "pressure_a_MPa": 20.5}, Reason.OVER_PRESSURE),
])
def test_measurement_checks_trip_with_their_reason(volts: dict, units: dict,
                                                   reason: Reason) -> None:
    sup = _armed()
    d = _step(sup, MS, {P1: 1.0, P2: 1.0}, volts=volts, units=units)
    assert d.state == State.TRIPPED and sup.trip_reason == reason and d.outputs == SAFE


def test_a_position_jump_trips_wire_break_and_stays_lost_until_it_jumps_back() -> None:
    # a broken wire of the 0-10 V position transducer reads the open input (0 V = 0 mm):
    # no threshold sees it, but no rod moves 50 mm in 1 ms
    sup = _armed(max_position_step_mm=5.0)
    assert _step(sup, MS, {P1: 1.0, P2: 1.0}, units={**UNITS, "position_mm": 51.0}).commanded
    d = _step(sup, 2 * MS, {P1: 1.0, P2: 1.0}, units={**UNITS, "position_mm": 0.0})
    assert d.state == State.TRIPPED and d.outputs == SAFE and not d.enable
    assert [(e.kind, e.reason) for e in d.events] == [("trip", Reason.WIRE_BREAK)]
    assert "jumped from 51.00 to 0.00 mm" in d.events[0].message
    for k in range(3, 6):  # a steady 0 mm reading stays a lost signal: no re-arming
        _step(sup, k * MS, units={**UNITS, "position_mm": 0.0})
        assert sup.measurement_faults == (Reason.WIRE_BREAK,)
    sup.reset(6 * MS)
    with pytest.raises(SafetyError, match="failed a check .*wire_break"):
        sup.arm(6 * MS)
    _step(sup, 7 * MS, units={**UNITS, "position_mm": 48.0})  # repaired: the reading is back
    assert sup.measurement_faults == ()
    assert sup.arm(7 * MS).kind == "armed"


@pytest.mark.parametrize("x", [52.9, 47.1, 50.0])
def test_position_steps_within_the_limit_are_motion(x: float) -> None:
    sup = _armed(max_position_step_mm=3.0)
    _step(sup, MS, {P1: 1.0, P2: 1.0})
    d = _step(sup, 2 * MS, {P1: 1.0, P2: 1.0}, units={**UNITS, "position_mm": x})
    assert d.commanded and d.state == State.ARMED


def test_the_default_position_step_limit_is_five_times_the_fastest_rod() -> None:
    cfg = default_safety_config(default_channel_map("pump"), default_calibration())
    # 65 rev/s x 15600 mm^3/rev / 1001.4 mm^2 = 1.013 mm per 1 ms sample (Table 3-2, 3-3)
    assert_allclose(cfg.max_position_step_mm, 5 * 65 * 15600 / (math.pi / 4 * (50**2 - 35**2))
                    * 1e-3, rtol=1e-9)


def test_time_going_backwards_trips() -> None:
    sup = _armed(now=5 * MS)
    d = _step(sup, 4 * MS, {P1: 1.0, P2: 1.0})
    assert d.state == State.TRIPPED and sup.trip_reason == Reason.CLOCK


@pytest.mark.parametrize(("changes", "match"), [
    ({"outputs": (OutputLimit(P1, valid=(-50.0, 50.0), limit=(-40.0, 40.0)),) * 2},
     "name a key twice"),
    ({"max_pressure_MPa": -1.0}, r"max_pressure_MPa = -1.0 is out of range"),
    ({"stroke_limits_mm": (90.0, 10.0)}, "stroke_limits_mm"),
    ({"command_timeout_ns": 0}, r"command_timeout_ns = 0 ns is out of range"),
    ({"command_timeout_ns": 0.02}, "not an integer number of nanoseconds"),
    ({"max_position_step_mm": 0.0}, r"max_position_step_mm = 0.0 is out of range"),
])
def test_invalid_configs_are_refused(changes: dict, match: str) -> None:
    with pytest.raises(SafetyError, match=match):
        _config(**changes)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"valid": (-10.0, 10.0), "limit": (-20.0, 10.0)}, "limit .* inside valid"),
    ({"valid": (-10.0, 10.0), "limit": (1.0, 10.0)}, r"safe = 0.0 is out of range"),
    ({"valid": (-10.0, 10.0), "limit": (-10.0, 10.0), "max_rate_per_s": 0.0},
     "max_rate_per_s = 0.0"),
])
def test_invalid_output_limits_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(SafetyError, match=match):
        OutputLimit("spool_command_V", **kwargs)


def test_default_config_of_the_valve_circuit() -> None:
    cfg = default_safety_config(default_channel_map("valve"), default_calibration())
    assert [o.key for o in cfg.outputs] == ["spool_command_V", "supply_speed_command_rev_per_s"]
    spool = cfg.outputs[0]
    assert spool.limit == (-10.0, 10.0) and spool.extension_weight == 1.0 and spool.safe == 0.0
    assert_allclose(cfg.max_pressure_MPa, 8.3 + 1.0, rtol=1e-12)  # relief setting + margin
    assert cfg.wire_break_V == {"pressure_a": -0.5, "pressure_b": -0.5, "pressure_s": -0.5,
                                "position": -0.5}
    assert cfg.pressure_keys == ("pressure_a_MPa", "pressure_b_MPa", "pressure_s_MPa")
    assert cfg.command_timeout_ns == 20 * MS and cfg.stroke_limits_mm == (2.0, 98.0)


# ---------------------------------------------------------------- property
KINDS = ["good", "none", "nan", "inf", "range", "stale", "future", "backwards", "missing"]
BAD = {"nan", "inf", "range", "stale", "future", "backwards", "missing"}


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(KINDS), st.floats(-60.0, 60.0),
                          st.floats(-60.0, 60.0)), min_size=1, max_size=80),
       st.integers(0, 3))
def test_random_command_sequences_never_produce_an_unsafe_output(
        seq: list[tuple[str, float, float]], limit: int) -> None:
    sup = _armed(bad_command_limit=limit)
    prev, last_stamp = dict(SAFE), None
    for k, (kind, a, b) in enumerate(seq, start=1):
        now = k * MS
        stamp = now
        values: dict = {P1: min(max(a, -50.0), 50.0), P2: min(max(b, -50.0), 50.0)}
        if kind == "backwards" and last_stamp is None:
            kind = "none"
        if kind == "nan":
            values[P1] = math.nan
        elif kind == "inf":
            values[P2] = -math.inf
        elif kind == "range":
            values[P2] = 50.0 + abs(b) + 0.1
        elif kind == "stale":
            stamp = now - 21 * MS
        elif kind == "future":
            stamp = now + 2 * MS
        elif kind == "backwards":
            stamp = last_stamp - 1
        elif kind == "missing":
            del values[P2]
        d = _step(sup, now, None if kind == "none" else values, stamp=stamp)
        out = d.outputs
        assert set(out) == {P1, P2}
        for v in out.values():
            assert math.isfinite(v) and -40.0 <= v <= 40.0
        if kind in BAD or d.state != State.ARMED:
            assert out == SAFE and not d.commanded
        if d.commanded:
            assert all(abs(out[key] - prev[key]) <= RATE * 1e-3 + 1e-9 for key in out)
        assert d.enable == (d.state == State.ARMED)
        prev = out
        if kind == "good":
            last_stamp = now


_VALUE = st.floats(-60.0, 60.0) | st.sampled_from([math.nan, math.inf, "2", "two", None])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.dictionaries(st.sampled_from([P1, P2, "spool_command_V"]), _VALUE,
                                max_size=3), min_size=1, max_size=30))
def test_a_command_dict_is_judged_as_any_other_mapping_of_its_values(seq: list[dict]) -> None:
    as_dict, as_mapping = _armed(), _armed()
    for k, values in enumerate(seq, start=1):
        assert _step(as_dict, k * MS, values) == \
            _step(as_mapping, k * MS, MappingProxyType(values))  # type: ignore[arg-type]


def test_a_config_replaced_without_configure_is_the_one_judged() -> None:
    sup = _armed()
    narrow = OutputLimit(P1, valid=(-5.0, 5.0), limit=(-4.0, 4.0), max_rate_per_s=RATE, safe=1.0)
    sup.config = replace(sup.config, outputs=(narrow,))  # type: ignore[arg-type]
    d = _step(sup, MS, {P1: 6.0})
    assert d.outputs == {P1: 1.0} and d.state == State.TRIPPED
    assert d.events[-1].reason == Reason.COMMAND_OUT_OF_RANGE


def _limited_reference(sup: Supervisor, now_ns: int) -> dict[str, float]:
    """The held command clipped and rate limited with min / max: the reference."""
    cfg = sup.config
    assert cfg is not None
    held = sup._held or cfg.safe_outputs
    dt = max(0, now_ns - (sup._prev_now if sup._prev_now is not None else now_ns)) * 1e-9
    out: dict[str, float] = {}
    for o in cfg.outputs:
        target = min(max(held[o.key], o.limit[0]), o.limit[1])
        prev = sup._prev.get(o.key, o.safe)
        if math.isfinite(o.max_rate_per_s):
            step = o.max_rate_per_s * dt
            target = min(max(target, prev - step), prev + step)
        out[o.key] = min(max(target, o.limit[0]), o.limit[1])
    return out


_LEVEL = st.floats(-60.0, 60.0) | st.sampled_from([0.0, -0.0, 40.0, -40.0, 1e-300])


@settings(max_examples=300, deadline=None)
@given(st.tuples(_LEVEL, _LEVEL), st.tuples(_LEVEL, _LEVEL) | st.none(),
       st.integers(-3 * MS, 50 * MS), st.sampled_from([RATE, 1e-3, 1e9, math.inf]))
def test_the_limited_output_is_min_max_clipping_bit_for_bit(
        held: tuple[float, float], prev: tuple[float, float] | None, dt_ns: int,
        rate: float) -> None:
    outputs = tuple(replace(o, max_rate_per_s=rate) for o in _config().outputs)
    sup = _armed(outputs=outputs)
    sup._held = {P1: held[0], P2: held[1]}
    sup._prev = {} if prev is None else {P1: prev[0], P2: prev[1]}
    now = 10 * MS
    sup._prev_now = now - dt_ns
    assert sup._limits is not None
    got, expected = sup._limited(now, sup._limits), _limited_reference(sup, now)
    assert list(got) == list(expected)
    assert [math.copysign(1.0, v) for v in got.values()] == \
        [math.copysign(1.0, v) for v in expected.values()]
    assert got == expected
