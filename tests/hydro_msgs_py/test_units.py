"""The one home of unit conversions: factors, and conversions that keep their arithmetic."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hydro_msgs_py import units
from hydro_msgs_py.interface import Messages


def test_rpm_to_rev_s_of_the_data_sheet_speeds() -> None:
    # Table 3-2: 3900 rpm = 65 rev/s; the drive scale 300 rpm/V = 5 rev/s per V
    assert units.rpm_to_rev_s(3900.0) == 65.0
    assert units.rpm_to_rev_s(300.0) == 5.0


def test_rpm_to_rev_s_divides_bit_for_bit() -> None:
    # a lockstep graph stays bit-identical to ``hydro simulate`` only if every conversion
    # keeps the division the modules did by hand; x * (1 / 60) differs for many x
    x = np.random.default_rng(7).uniform(-5000.0, 5000.0, 10_000)
    assert np.array_equal(units.rpm_to_rev_s(x), x / 60.0)


@pytest.mark.parametrize("name, literal", [
    ("MM_PER_M", 1e3), ("MPA_PER_PA", 1e-6), ("M2_PER_MM2", 1e-6), ("M3_PER_MM3", 1e-9),
    ("TWO_PI", 2 * np.pi), ("RAD_S_PER_REV_S", 2 * np.pi), ("NS_PER_S", 1_000_000_000),
    ("SAMPLE_PERIOD_NS", 1_000_000),
])
def test_factors_equal_the_literals_the_modules_used(name: str, literal: float) -> None:
    assert getattr(units, name) == literal


def test_rad_s_and_rev_s_divide_and_multiply_by_two_pi() -> None:
    w = np.random.default_rng(8).uniform(-400.0, 400.0, 10_000)  # [rad/s]
    assert np.array_equal(units.rad_s_to_rev_s(w), w / (2 * np.pi))
    assert np.array_equal(units.rev_s_to_rad_s(w), w * (2 * np.pi))


_VALUES = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(x=_VALUES, v=_VALUES, p=_VALUES, load=_VALUES)
def test_the_wire_trips_are_the_messages_trips_bit_for_bit(x: float, v: float, p: float,
                                                           load: float) -> None:
    # ``hydro simulate`` applies Wire where the graph encodes and decodes a message; the
    # two agree bit for bit or a lockstep graph drifts from the offline simulator
    area_b = 1963.4954084936207  # mm^2, a 50 mm bore's
    msgs, wire, ns = Messages(area_b_mm2=area_b), units.Wire, 123_000_000
    assert msgs.stamped_rod_position(msgs.rod_position(ns, x)) == (ns, wire.length_mm(x))
    assert (msgs.stamped_pressure(msgs.pressure(ns, p, key="chamber_a"))
            == (ns, wire.pressure_mpa(p)))
    assert (msgs.stamped_pump_speeds(msgs.pump_speeds(ns, x, v))
            == (ns, wire.speed_rev_s(x), wire.speed_rev_s(v)))
    assert msgs.stamped_estimate(msgs.estimate(ns, x, v, load)) == (
        ns, wire.length_mm(x), wire.length_mm(v), wire.load_pressure_mpa(load, area_b))
