"""The voltage-level simulated rig: transducers, current loops, drives, faults, watchdog."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_daq.backends import make_backend
from hydro_daq.backends.sim import SimBackend, Transducer
from hydro_daq.calibration import default_calibration
from hydro_daq.channels import default_channel_map
from hydro_daq.errors import DaqError
from hydro_daq.safety import Command, Reason, State, Supervisor, default_safety_config
from hydro_plant.errors import ParameterError

LSB = 20.0 / 4096.0
HALF_LSB = 0.5 * LSB + 1e-12


def _sim(circuit: str = "pump", **options: object) -> SimBackend:
    options.setdefault("noise", False)
    sim = SimBackend(default_channel_map(circuit), **options)  # type: ignore[arg-type]
    sim.open()
    return sim


def _at_rest(sim: SimBackend, x: float, pa: float, pb: float, ps: float = 0.0) -> None:
    state = np.zeros(7)
    state[[0, 2, 3, 4]] = x, pa, pb, ps
    sim.plant.set_state(state)


def test_make_backend_builds_the_sim() -> None:
    assert isinstance(make_backend("sim", default_channel_map("pump")), SimBackend)


def test_at_rest_the_card_reads_the_transducer_volts() -> None:
    sim = _sim()
    _at_rest(sim, x=50.0, pa=4.0, pb=8.0)
    volts = sim.read().volts
    assert_allclose(volts["position"], 5.0, rtol=0, atol=HALF_LSB)      # 50 mm of 0-100 mm
    assert_allclose(volts["pressure_a"], 1.0, rtol=0, atol=HALF_LSB)    # 4 MPa of 0-40 MPa
    assert_allclose(volts["pressure_b"], 2.0, rtol=0, atol=HALF_LSB)
    assert_allclose(volts["pressure_s"], 0.0, rtol=0, atol=HALF_LSB)
    assert_allclose(volts["pump2_speed"], 0.0, rtol=0, atol=HALF_LSB)


def test_readings_are_on_the_card_grid() -> None:
    sim = _sim(noise=True, seed=3)
    for _ in range(5):
        v = np.array(list(sim.read().volts.values()))
        assert_allclose((v + 10.0) / LSB, np.round((v + 10.0) / LSB), rtol=0, atol=1e-9)


def test_samples_count_on_the_1khz_grid() -> None:
    sim = _sim()
    samples = [sim.read() for _ in range(3)]
    assert [s.index for s in samples] == [0, 1, 2]
    assert [s.time_ns for s in samples] == [0, 1_000_000, 2_000_000]
    assert_allclose(sim.plant.time, 2e-3, rtol=0, atol=1e-15)


def test_noise_is_seeded() -> None:
    a = [_sim(noise=True, seed=5).read().volts for _ in range(1)]
    b = [_sim(noise=True, seed=5).read().volts for _ in range(1)]
    c = [_sim(noise=True, seed=6).read().volts for _ in range(1)]
    assert a == b
    assert a != c


def test_broken_pressure_wire_reads_minus_2_5_volts() -> None:
    sim = _sim()
    sim.inject_fault("pressure_b", "broken_wire")
    assert_allclose(sim.read().volts["pressure_b"], -2.5, rtol=0, atol=HALF_LSB)


def test_pressure_loop_saturates_at_20_5_mA() -> None:
    sim = _sim()
    sim.set_pressure("a", 60.0)
    # 20.5 mA -> (20.5 - 4) / 16 * 10 V = 10.3125 V, clipped by the card at +10 V - 1 LSB
    assert_allclose(sim.read().volts["pressure_a"], 10.0 - LSB, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("kind", "value", "expected"), [
    ("stuck", 3.3, 3.3),
    ("offset", 10.0, 6.0),  # +10 mm on 50 mm -> 6 V
])
def test_stuck_and_offset_faults(kind: str, value: float, expected: float) -> None:
    sim = _sim()
    _at_rest(sim, x=50.0, pa=4.0, pb=8.0)
    sim.inject_fault("position", kind, value)
    assert_allclose(sim.read().volts["position"], expected, rtol=0, atol=HALF_LSB)
    sim.clear_faults("position")
    assert_allclose(sim.read().volts["position"], 5.0, rtol=0, atol=0.01)


def test_drive_follows_the_command_only_when_enabled() -> None:
    sim = _sim()
    cmd = {"pump1_speed_command": 1.0, "pump2_speed_command": 2.0}
    sim.write(cmd)
    sim.read()
    sim.read()
    assert_allclose(sim.plant.state[5:7], [0.0, 0.0], rtol=0, atol=0)   # enable off
    sim.set_enable(True)
    sim.pet_watchdog()
    volts = sim.read().volts
    drive_scale = 300.0 / 60.0  # pump_circuit.drive_command_rpm_per_V = 300 rpm/V
    assert_allclose(sim.plant.state[5:7], [1.0 * drive_scale, 2.0 * drive_scale], rtol=1e-12)
    assert_allclose(volts["pump2_speed"], 2.0, rtol=0, atol=HALF_LSB)   # feedback 10 rev/s


def test_valve_spool_follows_command_when_the_driver_is_enabled() -> None:
    sim = _sim("valve")
    sim.write({"spool_command": 2.5, "supply_speed_command": 3.0})
    sim.set_enable(True)
    sim.read()
    sim.pet_watchdog()
    volts = sim.read().volts
    assert_allclose(volts["spool_position"], 2.5, rtol=0, atol=HALF_LSB)
    sim.set_enable(False)
    sim.read()
    assert_allclose(sim.read().volts["spool_position"], 0.0, rtol=0, atol=HALF_LSB)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 10.5])
def test_write_refuses_bad_volts_and_leaves_the_outputs_safe(bad: float) -> None:
    sim = _sim()
    sim.write({"pump1_speed_command": 1.0, "pump2_speed_command": 1.0})
    sim.set_enable(True)
    with pytest.raises(DaqError, match="write refused, safe values written"):
        sim.write({"pump1_speed_command": bad, "pump2_speed_command": 1.0})
    assert sim.outputs == {"pump1_speed_command": 0.0, "pump2_speed_command": 0.0}
    assert sim.enabled is False


def test_write_needs_every_output() -> None:
    sim = _sim()
    with pytest.raises(DaqError, match="output 'pump2_speed_command' is missing"):
        sim.write({"pump1_speed_command": 1.0})


def test_watchdog_drops_the_enable_when_not_petted() -> None:
    sim = _sim()
    sim.set_enable(True)
    timeout_samples = int(round(sim.channel_map.watchdog.timeout_s * 1000))
    for _ in range(timeout_samples + 1):  # sample 0 .. timeout: still within the timeout
        sim.read()
    assert sim.enabled and not sim.watchdog_expired
    sim.read()
    assert not sim.enabled and sim.watchdog_expired
    with pytest.raises(DaqError, match="watchdog expired"):
        sim.set_enable(True)
    sim.clear_watchdog_expiration()
    sim.set_enable(True)
    assert sim.enabled


def test_close_writes_the_safe_values() -> None:
    sim = _sim()
    sim.write({"pump1_speed_command": 4.0, "pump2_speed_command": -4.0})
    sim.set_enable(True)
    sim.close()
    assert sim.outputs == {"pump1_speed_command": 0.0, "pump2_speed_command": 0.0}
    assert not sim.enabled and not sim.is_open
    with pytest.raises(DaqError, match="not open"):
        sim.read()


# ---------------------------------------------------------------- with the supervisor
CAL = default_calibration()


def _armed(circuit: str = "pump") -> tuple[SimBackend, Supervisor]:
    sim = _sim(circuit)
    cal = CAL
    # noise-free transducers repeat their readings exactly: no stuck-sensor check
    sup = Supervisor(default_safety_config(sim.channel_map, cal, stuck_false_alarm=None))
    s = sim.read()
    sup.step(s.time_ns, volts=s.volts, units=cal.to_units(s.volts))
    sup.arm(s.time_ns)
    return sim, sup


def _cycle(sim: SimBackend, sup: Supervisor, command: dict | None):
    cal = CAL
    s = sim.read()
    cmd = None if command is None else Command(s.time_ns, command)
    d = sup.step(s.time_ns, volts=s.volts, units=cal.to_units(s.volts), command=cmd)
    sim.write(cal.to_volts(d.outputs))
    sim.set_enable(d.enable)
    sim.pet_watchdog()
    return d


HOLD = {"pump1_speed_command_rev_per_s": 0.0, "pump2_speed_command_rev_per_s": 0.0}


def test_wire_break_trips_the_supervisor_with_its_reason() -> None:
    sim, sup = _armed()
    assert _cycle(sim, sup, HOLD).state == State.ARMED
    sim.inject_fault("pressure_a", "broken_wire")
    d = _cycle(sim, sup, HOLD)
    assert d.state == State.TRIPPED and sup.trip_reason == Reason.WIRE_BREAK
    assert "pressure_a reads -2.500 V" in sup.trip_message
    assert not d.enable and d.outputs == HOLD and not sim.enabled


def test_over_pressure_trips() -> None:
    sim, sup = _armed()
    _cycle(sim, sup, HOLD)
    sim.set_pressure("b", 24.0, hold=True)
    d = _cycle(sim, sup, HOLD)
    assert d.state == State.TRIPPED and sup.trip_reason == Reason.OVER_PRESSURE
    assert "pressure_b_MPa" in sup.trip_message


def test_closed_loop_through_the_sim_moves_the_rod_and_trips_at_the_soft_limit() -> None:
    sim, sup = _armed()
    x0 = sim.plant.state[0]
    extend = {"pump1_speed_command_rev_per_s": 9.0, "pump2_speed_command_rev_per_s": 10.0}
    d = None
    for _ in range(3000):
        d = _cycle(sim, sup, extend)
        if d.state != State.ARMED:
            break
    assert sim.plant.state[0] > x0 + 40.0
    assert d is not None and sup.trip_reason == Reason.STROKE_LIMIT


@pytest.mark.parametrize(("kind", "code", "number"), [("read_timeout", "timeout", "-200284"),
                                                      ("overrun", "overrun", "-200279")])
def test_a_read_fault_fails_every_read_with_the_cards_error_until_cleared(
        kind: str, code: str, number: str) -> None:
    sim = _sim()
    sim.set_enable(True)
    sim.write({"pump1_speed_command": 1.0, "pump2_speed_command": 2.0})
    index = sim.read().index
    sim.fail_reads(kind)
    for _ in range(2):
        with pytest.raises(DaqError, match=f"NI-DAQmx error {number}") as err:
            sim.read()
        assert err.value.code == code
    assert not sim.enabled and sim.outputs == sim.channel_map.safe_volts  # safe first
    sim.clear_faults()
    assert sim.read().index == index + 1  # no sample was taken meanwhile


def test_an_unknown_read_fault_is_refused() -> None:
    with pytest.raises(ParameterError, match="read fault 'late' is not allowed"):
        _sim().fail_reads("late")


def test_a_stuck_input_without_a_value_repeats_its_last_reading() -> None:
    sim = _sim(noise=True, seed=2)
    last = sim.read().volts["pressure_a"]
    sim.inject_fault("pressure_a", "stuck", math.nan)
    assert {sim.read().volts["pressure_a"] for _ in range(20)} == {last}


class _Fixed(Transducer):
    """A transducer of its own: reads 1.25 V whatever the rod does."""

    def volts(self, true_value: float, noise: float = 0.0) -> float:
        return 1.25


def test_a_transducer_with_its_own_volts_is_the_one_read() -> None:
    cal = default_calibration()
    backend = SimBackend(default_channel_map("pump"), cal,
                         transducers={"position": _Fixed(cal["position"])})
    backend.open()
    volts = backend.read().volts
    assert volts["position"] == 1.25
    assert volts["pressure_a"] != 1.25
