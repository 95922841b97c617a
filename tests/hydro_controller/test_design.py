"""Pole placement: gains against the thesis' tables, and closed-loop eigenvalues."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from hydro_controller.design import default_poles, design_pump, design_valve, validate_poles
from hydro_plant.errors import DesignError
from hydro_plant.params import RigParams

P = RigParams()


@pytest.mark.parametrize("bandwidth, published", [
    (5.0, [0.2404, -0.0601, 1.6191]),  # (4.44); Table 5-5 prints K3 with a minus sign (typo)
    (2.0, [0.0962, -0.0604, 1.5912]),  # Table 5-1
    (10.0, [0.4809, -0.0595, 1.6657]),  # Table 5-2
])
def test_pump_gains_reproduce_the_thesis(bandwidth: float, published: list[float]) -> None:
    K = design_pump(P, bandwidth_hz=bandwidth).K[0]
    # printed with 4 decimals: half a unit of the last digit, plus rounding of K2
    assert_allclose(K, published, atol=1.1e-4)


def test_default_poles_are_those_of_4_37() -> None:
    assert default_poles(5.0) == pytest.approx([-5 * 2 * math.pi, -600, -700])
    assert np.poly(default_poles(5.0)) == pytest.approx([1, 1.33e3, 4.61e5, 1.32e7], rel=3e-3)


@settings(max_examples=40, deadline=None)
@given(bandwidth=st.floats(0.2, 60.0),
       fast=st.tuples(st.floats(-3000, -100), st.floats(-3000, -100)).filter(
           lambda t: abs(t[0] - t[1]) > 5))
def test_closed_loop_eigenvalues_equal_the_requested_poles(bandwidth, fast) -> None:
    poles = [-2 * math.pi * bandwidth, *fast]
    if min(abs(poles[0] - f) for f in fast) < 5:
        return
    d = design_pump(P, bandwidth_hz=bandwidth, poles=poles)
    assert_allclose(np.sort(d.feedback.closed_loop_poles.real), np.sort(poles), rtol=1e-6)
    v = design_valve(P, bandwidth_hz=bandwidth, poles=poles)
    for direction in (v.extension, v.retraction):
        assert_allclose(np.sort(direction.closed_loop_poles.real), np.sort(poles), rtol=1e-6)


def test_complex_pole_pair_is_placed() -> None:
    poles = [-40 + 30j, -40 - 30j, -700]
    d = design_pump(P, bandwidth_hz=5, poles=poles)
    assert_allclose(np.sort_complex(d.feedback.closed_loop_poles), np.sort_complex(poles),
                    rtol=1e-8)


@pytest.mark.parametrize("poles, match", [
    ([1.0, -600, -700], "negative real part"),
    ([0.0, -600, -700], "negative real part"),
    ([-10, -600], "three poles"),
    ([-10 + 5j, -600, -700], "conjugate pairs"),
    ([-10, -10, -700], "repeated"),
    ([float("nan"), -600, -700], "negative real part"),
])
def test_invalid_poles_are_refused(poles, match) -> None:
    with pytest.raises(DesignError, match=match):
        validate_poles(poles)


@pytest.mark.parametrize("bandwidth", [0.0, -1.0, float("inf")])
def test_invalid_bandwidth_is_refused(bandwidth: float) -> None:
    with pytest.raises(DesignError, match=r"bandwidth = .* Hz is out of range \(allowed: > 0\)"):
        design_pump(P, bandwidth_hz=bandwidth)
