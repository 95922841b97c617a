"""A sensor stuck at one value: the repeat limit from noise and resolution, and the
supervisor's trip (``sensor_stuck``) within 50 ms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydro_daq.backends.sim import SimBackend
from hydro_daq.calibration import default_calibration, lsb_volts, quantise_volts
from hydro_daq.channels import default_channel_map
from hydro_daq.errors import SafetyError
from hydro_daq.safety import (
    OutputLimit,
    Reason,
    SafetyConfig,
    State,
    Supervisor,
    default_safety_config,
)
from hydro_daq.stuck import StuckDetector, repeat_limit

MS = 1_000_000
LSB = lsb_volts()  # 20/4096 V
VOLTS = {"pressure_a": 1.0, "position": 5.0}
UNITS = {"pressure_a_MPa": 4.0, "pressure_b_MPa": 8.0, "position_mm": 50.0}


def _config(**changes: object) -> SafetyConfig:
    return SafetyConfig(outputs=(OutputLimit("pump2_speed_command_rev_per_s", valid=(-50.0, 50.0),
                                             limit=(-40.0, 40.0)),),
                        max_pressure_MPa=20.0, stroke_limits_mm=(2.0, 98.0), **changes)


@pytest.mark.parametrize(("sigma_lsb", "false_alarm", "expected"), [
    (3.155, 1e-12, 15),  # the position of the thesis rig: 15.4 mV of noise
    (3.0, 1e-6, 1 + math.ceil(math.log(1e-6) / math.log(1 / (3.0 * math.sqrt(2 * math.pi))))),
    (0.5, 1e-12, None),  # below one code: repeats are legitimate, no check
    (1.0, 1e-300, None),  # would need more than 50 samples
])
def test_the_repeat_limit_follows_from_noise_and_resolution(sigma_lsb, false_alarm,
                                                            expected) -> None:
    assert repeat_limit(sigma_lsb * LSB, LSB, false_alarm=false_alarm) == expected


def test_a_live_quantised_channel_repeats_less_often_than_the_bound() -> None:
    # the bound p_code^(N-1) on N equal codes in a row, checked by counting runs of a
    # seeded noisy constant at the worst place (the middle of a code)
    rng = np.random.default_rng(7)
    sigma, n = 1.0 * LSB, 3
    codes = quantise_volts(2.0 + sigma * rng.standard_normal(400_000))
    runs = np.lib.stride_tricks.sliding_window_view(codes, n)
    rate = np.mean(np.all(runs == runs[:, :1], axis=1))
    assert rate <= (1 / math.sqrt(2 * math.pi)) ** (n - 1)


def test_the_default_limits_cover_the_noisy_inputs_within_50_samples() -> None:
    cfg = default_safety_config(default_channel_map("pump"), default_calibration())
    assert cfg.stuck_repeats == {"position": 15, "pressure_a": 14, "pressure_b": 13,
                                 "pressure_s": 13}  # pump speed feedback: below one code
    none = default_safety_config(default_channel_map("pump"), default_calibration(),
                                 stuck_false_alarm=None)
    assert none.stuck_repeats == {}


def test_the_detector_counts_exact_repeats_only() -> None:
    det = StuckDetector({"position": 3})
    assert det.check({"position": 1.0}) == [] and det.check({"position": 1.0}) == []
    assert det.check({"position": 1.0 + LSB}) == []  # one code different: live
    det.check({"position": 1.0 + LSB})
    (message,) = det.check({"position": 1.0 + LSB})
    assert "read 1.0049 V 3 times in a row" in message and "stuck" in message
    assert det.check({"position": math.nan}) == [] and det.repeats["position"] == 0


def test_one_sample_judged_again_is_not_counted_again() -> None:
    det = StuckDetector({"position": 3})
    det.check({"position": 1.0}, 0)
    for _ in range(10):  # a lockstep bridge judging stale commands at its pending sample
        assert det.check({"position": 1.0}, MS) == []
    assert det.repeats["position"] == 2
    (message,) = det.check({"position": 1.0}, 2 * MS)
    assert "3 times in a row" in message
    assert det.check({"position": 1.0}, 2 * MS) == [message]  # still stuck, not 4 times


def test_the_supervisor_counts_a_sample_stepped_again_once() -> None:
    sup = Supervisor(_config(stuck_repeats={"position": 4}))
    rng = np.random.default_rng(1)
    for k in range(20):
        sup.step(k * MS, volts={**VOLTS, "position": 5.0 + 0.01 * rng.standard_normal()},
                 units=UNITS)
    sup.arm(20 * MS)
    for k in range(21, 24):  # three equal readings, each judged five times: no trip
        states = {sup.step(k * MS, volts=VOLTS, units=UNITS).state for _ in range(5)}
        assert states == {State.ARMED}
    assert sup.step(24 * MS, volts=VOLTS, units=UNITS).state == State.TRIPPED


def test_a_stuck_input_trips_sensor_stuck_after_its_repeats_and_refuses_arming() -> None:
    sup = Supervisor(_config(stuck_repeats={"position": 4}))
    rng = np.random.default_rng(1)
    for k in range(20):  # a live channel: every reading a new value
        sup.step(k * MS, volts={**VOLTS, "position": 5.0 + 0.01 * rng.standard_normal()},
                 units=UNITS)
    sup.arm(20 * MS)
    states = [sup.step(k * MS, volts=VOLTS, units=UNITS).state for k in range(21, 25)]
    assert states == [State.ARMED] * 3 + [State.TRIPPED]  # the 4th equal reading trips
    assert sup.trip_reason == Reason.SENSOR_STUCK
    sup.reset(25 * MS)
    with pytest.raises(SafetyError, match="sensor_stuck"):
        sup.arm(25 * MS)


def test_invalid_repeat_limits_are_refused() -> None:
    with pytest.raises(SafetyError, match=r"stuck_repeats.position = 1 is out of range"):
        _config(stuck_repeats={"position": 1})


def test_a_frozen_simulated_input_trips_within_50_ms_and_a_live_one_never() -> None:
    cmap, cal = default_channel_map("pump"), default_calibration()
    cfg = default_safety_config(cmap, cal)
    sim = SimBackend(cmap, cal, seed=4)
    sim.open()
    sup = Supervisor(cfg)
    fault_k = 2000  # 2 s of a live, noisy rig at rest first: no false alarm
    for k in range(fault_k + 100):
        if k == fault_k:
            sim.inject_fault("pressure_a", "stuck", math.nan)  # frozen at its last reading
        sample = sim.read()
        units = cal.to_units(sample.volts)
        d = sup.step(sample.time_ns, volts=sample.volts, units=units)
        if k < fault_k:
            assert sup.measurement_faults == (), (k, d.events)
        elif sup.measurement_faults:
            break
    assert sup.measurement_faults == (Reason.SENSOR_STUCK,)
    assert (k - fault_k + 1) * 1.0 <= 50.0  # [ms] at 1 kHz, counted from the frozen reading
    assert k - fault_k + 1 == cfg.stuck_repeats["pressure_a"] - 1  # the last live one repeats


def test_readings_at_the_end_of_the_signal_span_are_not_judged() -> None:
    det = StuckDetector({"position": 2}, {"position": (0.0 + LSB, 10.0 - LSB)})
    for _ in range(5):  # a rod resting on the end stop: the transducer at 0 V
        assert det.check({"position": 0.0}) == []
    assert det.check({"position": 1.0}) == [] and det.check({"position": 1.0}) != []


def test_the_default_span_is_the_signal_range_less_one_code() -> None:
    cfg = default_safety_config(default_channel_map("pump"), default_calibration())
    assert cfg.stuck_span_V["position"] == pytest.approx((LSB, 10.0 - LSB), abs=1e-12)
