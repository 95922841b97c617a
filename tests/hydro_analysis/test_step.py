"""Step metrics on first- and second-order responses with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import optimize, signal

from hydro_analysis.step import TIME_CONSTANT_LEVEL, find_edges, step_response
from hydro_plant.errors import HydroError

FS = 1000.0
DT = 1.0 / FS
T_2HZ = 1.0 / (2 * math.pi * 2.0)  # (5.9): 0.0795 s for the 2 Hz design of Table 5-1


def _square(duration: float = 4.0, amplitude: float = 0.01, offset: float = 0.05,
            frequency: float = 0.5) -> np.ndarray:
    """Square-wave reference [m], 5.2: 10 mm at 0.5 Hz around 50 mm; low first."""
    t = np.arange(int(duration * FS)) * DT
    return offset - amplitude * signal.square(2 * math.pi * frequency * t)


def _respond(system: signal.StateSpace, reference: np.ndarray) -> np.ndarray:
    """Zero-order-hold response starting at rest at the first reference level."""
    t = np.arange(reference.size) * DT
    x0 = np.linalg.solve(-system.A, system.B[:, 0]) * reference[0]  # static state
    _, y, _ = signal.lsim(system, reference, t, X0=x0, interp=False)
    return np.asarray(y)


def _first_order(tau: float) -> signal.StateSpace:
    return signal.StateSpace([[-1 / tau]], [[1 / tau]], [[1.0]], [[0.0]])  # (5.8)


def _second_order(omega: float, zeta: float) -> signal.StateSpace:
    return signal.StateSpace([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]],
                             [[0.0], [omega ** 2]], [[1.0, 0.0]], [[0.0]])


def test_edges_of_a_square_wave_are_found_at_every_half_period() -> None:
    assert_allclose(find_edges(_square()), [1000, 2000, 3000])


def test_a_ramped_edge_counts_once_at_its_first_sample() -> None:
    r = np.r_[np.zeros(50), 0.25, 0.5, 0.75, np.ones(50)]
    assert find_edges(r).tolist() == [50]


@pytest.mark.parametrize("tau", [T_2HZ, 1.0 / (2 * math.pi * 10.0)])  # Tables 5-1, 5-2
def test_first_order_metrics(tau: float) -> None:
    r = _square()
    result = step_response(r, _respond(_first_order(tau), r), fs=FS)
    assert len(result.edges) == 3
    for edge in result.edges:
        # interpolation between 1 ms samples: errors well below a sample
        assert edge.time_constant_s == pytest.approx(tau, abs=2e-5)  # (5.9)
        assert edge.rise_time_s == pytest.approx(tau * math.log(9), abs=5e-5)
        # 1 s segments are 12.6 T at 2 Hz: the final value is 2e-5 of the change short of
        # settled, which moves the slow 2 % crossing by a tenth of a sample
        assert edge.settling_time_s == pytest.approx(tau * math.log(50), abs=1e-4)
        assert edge.overshoot_percent == pytest.approx(0.0, abs=5e-3)  # same 2e-5 shortfall
        assert edge.steady_state_error == pytest.approx(0.0, abs=1e-6)  # 1 um
        assert abs(edge.change) == pytest.approx(0.02, rel=1e-4)


def _second_order_answers(omega: float, zeta: float) -> dict[str, float]:
    """Metrics of the unit step response y(t) of omega^2/(s^2 + 2 zeta omega s + omega^2)."""
    wd = omega * math.sqrt(1 - zeta ** 2)
    phi = math.acos(zeta)

    def y(t: float) -> float:
        return 1 - math.exp(-zeta * omega * t) * math.sin(wd * t + phi) / math.sqrt(1 - zeta ** 2)

    t_peak = math.pi / wd

    def first(level: float) -> float:
        return optimize.brentq(lambda t: y(t) - level, 0.0, t_peak)

    # last time |y - 1| = 2 %: the envelope bounds it; search the last crossing backwards
    t = np.arange(0.0, 10.0 / (zeta * omega), 1e-6)
    distance = np.exp(-zeta * omega * t) * np.abs(np.sin(wd * t + phi)) / math.sqrt(1 - zeta ** 2)
    outside = np.flatnonzero(distance > 0.02)
    return {"tau": first(TIME_CONSTANT_LEVEL), "rise": first(0.9) - first(0.1),
            "settling": float(t[outside[-1]]),
            "overshoot": 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))}


@pytest.mark.parametrize("omega, zeta", [(60.0, 0.4), (120.0, 0.7)])
def test_second_order_metrics(omega: float, zeta: float) -> None:
    r = _square()
    result = step_response(r, _respond(_second_order(omega, zeta), r), fs=FS)
    expected = _second_order_answers(omega, zeta)
    for edge in result.edges:
        assert edge.time_constant_s == pytest.approx(expected["tau"], abs=1e-4)
        assert edge.rise_time_s == pytest.approx(expected["rise"], abs=1e-4)
        assert edge.settling_time_s == pytest.approx(expected["settling"], abs=1e-3)
        # the sampled peak misses the true one by less than the curvature over half a sample
        assert edge.overshoot_percent == pytest.approx(expected["overshoot"], abs=0.05)


def test_rising_and_falling_edges_are_aggregated_separately() -> None:
    r = _square(duration=12.0, frequency=0.25)  # 2 s segments: both lags settle fully
    up, down = 0.05, 0.12  # extension faster than retraction, as a valve drive may be
    y_up, y_down = _respond(_first_order(up), r), _respond(_first_order(down), r)
    rising = np.r_[False, np.diff(r) > 0]
    # piecewise: each segment follows the lag of its direction from its own start
    y = np.empty_like(r)
    edges = np.r_[0, find_edges(r), r.size]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        y[a:b] = (y_up if rising[a] else y_down)[a:b]
    result = step_response(r, y, fs=FS)
    assert result.rising.count == 3 and result.falling.count == 2
    assert result.rising.time_constant_s == pytest.approx(up, abs=2e-5)
    assert result.falling.time_constant_s == pytest.approx(down, abs=2e-5)
    assert result.overall.time_constant_s == pytest.approx((3 * up + 2 * down) / 5, abs=2e-5)


def test_steady_state_error_is_the_final_offset_from_the_reference() -> None:
    r = _square(duration=8.0, frequency=0.25)
    offset = 0.15e-3  # 0.15 mm, as Figure 5-9 shows
    result = step_response(r, _respond(_first_order(T_2HZ), r) + offset, fs=FS)
    assert result.overall.steady_state_error == pytest.approx(offset, rel=1e-4)
    assert result.overall.max_abs_steady_state_error == pytest.approx(offset, rel=1e-4)
    # the time constant is measured on the change, unaffected by the offset
    assert result.overall.time_constant_s == pytest.approx(T_2HZ, abs=2e-5)


def test_an_undamped_response_never_settles() -> None:
    r = _square()
    result = step_response(r, _respond(_second_order(40.0, 0.0), r), fs=FS)
    assert all(math.isnan(e.settling_time_s) for e in result.edges)
    assert math.isnan(result.overall.settling_time_s)
    assert result.overall.max_overshoot_percent > 90.0


def test_settling_band_is_configurable() -> None:
    r = _square()
    y = _respond(_first_order(T_2HZ), r)
    five = step_response(r, y, fs=FS, settling_band=0.05)
    assert five.overall.settling_time_s == pytest.approx(T_2HZ * math.log(20), abs=5e-5)


def test_a_reference_without_edges_is_refused() -> None:
    with pytest.raises(HydroError, match="no step edges"):
        step_response(np.full(100, 0.05), np.zeros(100))


def test_a_smooth_reference_has_no_edges_above_min_jump() -> None:
    r = 0.05 + 0.005 * np.sin(np.linspace(0, 2 * math.pi, 1000))
    with pytest.raises(HydroError, match="square-wave"):
        find_edges(r)


def test_records_of_different_lengths_are_refused() -> None:
    with pytest.raises(HydroError, match="same length"):
        step_response(_square(), np.zeros(10))


@pytest.mark.parametrize("option, value", [("tail_fraction", 0.0), ("settling_band", 1.5)])
def test_options_out_of_range_are_refused(option: str, value: float) -> None:
    r = _square()
    with pytest.raises(HydroError, match=option):
        step_response(r, r, **{option: value})
