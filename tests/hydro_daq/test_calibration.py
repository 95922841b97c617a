"""Calibration of the DAQ bridge: conversions, the card's quantisation, validation of files."""

from __future__ import annotations

import bisect
import copy
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from hydro_daq.calibration import (
    ChannelCalibration,
    _pwl_function,
    _pwl_scalar,
    calibration_from_dict,
    calibration_to_dict,
    default_calibration,
    load_calibration,
    loop_current_to_volts,
    lsb_volts,
    quantise_volts,
    quantiser,
)
from hydro_daq.errors import CalibrationError
from hydro_plant.errors import HydroError
from hydro_plant.params import PumpCircuit, RigParams

LSB = 20.0 / 4096.0  # NI 6025E: 12 bits over +-10 V (section 3.1)


def _shipped() -> dict:
    return calibration_to_dict(load_calibration())


def test_lsb_is_twenty_over_4096_volts() -> None:
    assert lsb_volts() == LSB


@pytest.mark.parametrize(("volts", "expected"), [
    (5.0, 5.0),                        # exactly a code
    (1.0, 1.0 + 0.2 * LSB),            # code 2253: 1 V is 0.2 LSB below it
    (10.0, 10.0 - LSB),                # the top code is one LSB below +10 V
    (-12.0, -10.0),                    # clipped to the range
])
def test_quantise_volts_rounds_to_the_card_codes(volts: float, expected: float) -> None:
    assert_allclose(quantise_volts(volts), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(load_calibration().channels))
def test_round_trip_through_the_card_is_within_one_lsb(name: str) -> None:
    cal = default_calibration()[name]
    rng = np.random.default_rng(7)
    lo, hi = cal.range
    values = np.concatenate([rng.uniform(lo, hi, 4000), [lo, hi]])
    volts = cal.to_volts(values)
    err = np.abs(cal.to_units(quantise_volts(volts)) - values)
    one_lsb = LSB * cal.max_slope
    assert np.max(err) <= one_lsb * (1 + 1e-9)
    # below the top code (+10 V - 1 LSB) the card rounds: half an LSB, and no better
    inner = volts <= 10.0 - LSB
    assert np.max(err[inner]) <= 0.5 * one_lsb * (1 + 1e-9)
    assert np.max(err[inner]) > 0.45 * one_lsb


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.05, 3.0), min_size=1, max_size=6),
       st.lists(st.floats(0.05, 20.0), min_size=7, max_size=7), st.booleans())
def test_round_trip_of_any_monotonic_table_is_within_one_lsb(
        dv: list[float], du: list[float], decreasing: bool) -> None:
    volts = np.concatenate([[-10.0], -10.0 + np.cumsum(dv)])
    volts = -10.0 + (volts + 10.0) * 20.0 / (volts[-1] + 10.0)  # span exactly -10..10 V
    steps = np.asarray(du[: len(volts) - 1])
    values = np.concatenate([[0.0], np.cumsum(steps)]) * (-1.0 if decreasing else 1.0)
    cal = ChannelCalibration(name="pump1_speed", unit="rev/s",
                             range=(float(values.min()), float(values.max())),
                             signal_V=(-10.0, 10.0), volts=tuple(volts), values=tuple(values))
    x = np.linspace(values.min(), values.max(), 501)
    volts_x = cal.to_volts(x)
    err = np.abs(cal.to_units(quantise_volts(volts_x)) - x)
    one_lsb = LSB * cal.max_slope
    assert np.max(err) <= one_lsb * (1 + 1e-9) + 1e-12
    inner = volts_x <= 10.0 - LSB
    assert np.max(err[inner]) <= 0.5 * one_lsb * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize(("name", "volts", "value"), [
    ("position", 5.0, 50.0),          # Balluff 0-10 V over 0-100 mm
    ("pressure_a", 1.0, 4.0),         # 0-400 bar over 0-10 V: 4 MPa per volt
    ("pressure_b", 10.0, 40.0),
    ("pressure_s", -2.5, -10.0),      # broken loop: extrapolated, never clamped
    ("pump2_speed_command", 10.0, 50.0),  # 10 V = 3000 rpm
    ("spool_command", -7.5, -7.5),
])
def test_thesis_rig_conversions(name: str, volts: float, value: float) -> None:
    cal = default_calibration()[name]
    assert_allclose(cal.to_units(volts), value, rtol=0, atol=1e-12)
    assert_allclose(cal.to_volts(value), volts, rtol=0, atol=1e-12)


def test_conversions_are_vectorised() -> None:
    cal = default_calibration()["pressure_a"]
    v = np.linspace(-2.0, 10.0, 12).reshape(3, 4)
    out = cal.to_units(v)
    assert isinstance(out, np.ndarray) and out.shape == (3, 4)
    assert_allclose(out, 4.0 * v, rtol=0, atol=1e-12)
    assert isinstance(cal.to_units(1.0), float)


def test_rig_calibration_keys_name_the_unit() -> None:
    cal = default_calibration()
    units = cal.to_units({"position": 5.0, "pump1_speed": 2.0})
    assert units == {"position_mm": 50.0, "pump1_speed_rev_per_s": 10.0}
    assert cal.to_volts({"spool_command_V": 3.0, "pump2_speed_command_rev_per_s": 5.0}) == {
        "spool_command": 3.0, "pump2_speed_command": 1.0}


def test_unknown_engineering_key_is_refused_by_name() -> None:
    with pytest.raises(CalibrationError, match="unknown engineering key 'spool_command_mm'"):
        default_calibration().to_volts({"spool_command_mm": 1.0})


def test_shipped_command_scale_is_the_params_default() -> None:
    shipped = load_calibration()["pump1_speed_command"].gain
    assert shipped == RigParams().pump_circuit.drive_command_rpm_per_V / 60.0


def test_default_calibration_takes_the_drive_scale_from_params() -> None:
    params = RigParams().replace(pump_circuit=PumpCircuit(drive_command_rpm_per_V=240.0))
    cal = default_calibration(params)
    for name in ("pump1_speed_command", "pump2_speed_command", "supply_speed_command"):
        assert_allclose(cal[name].gain, 4.0, rtol=1e-15)


def test_decreasing_table_converts_both_ways() -> None:
    cal = ChannelCalibration(name="position", unit="mm", range=(0.0, 100.0),
                             signal_V=(0.0, 10.0), volts=(0.0, 4.0, 10.0),
                             values=(100.0, 50.0, 0.0))
    assert_allclose(cal.to_units([2.0, 7.0]), [75.0, 25.0], rtol=0, atol=1e-12)
    assert_allclose(cal.to_volts([75.0, 25.0]), [2.0, 7.0], rtol=0, atol=1e-12)


def test_to_dict_round_trips() -> None:
    cal = load_calibration()
    again = calibration_from_dict(calibration_to_dict(cal))
    for name, c in cal.channels.items():
        assert_allclose(again[name].volts, c.volts, rtol=0, atol=1e-12)
        assert_allclose(again[name].values, c.values, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("current", "volts"), [(4.0, 0.0), (20.0, 10.0), (12.0, 5.0),
                                                (0.0, -2.5)])
def test_was4_current_loop_conversion(current: float, volts: float) -> None:
    assert_allclose(loop_current_to_volts(current), volts, rtol=0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(current=st.floats(-5.0, 30.0))
def test_one_loop_reading_converts_as_an_array_of_them_bit_for_bit(current: float) -> None:
    one = loop_current_to_volts(current)
    assert type(one) is float
    assert one == loop_current_to_volts(np.array([current]))[0]


def _edit(path: list[str], value: object) -> dict:
    data = copy.deepcopy(_shipped())
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(("path", "value", "match"), [
    (["channels", "pump1_speed", "table", "values"], [-50.0, 10.0, 5.0],
     r"channels\.pump1_speed\.table\.values .* is not monotonic"),
    (["channels", "pump1_speed", "table", "volts"], [-10.0, 0.0, 0.0],
     r"channels\.pump1_speed\.table\.volts is not strictly increasing at index 2"),
    (["channels", "pump1_speed", "table", "values"], [-50.0, float("nan"), 50.0],
     r"channels\.pump1_speed\.table\.values\[1\] = nan is not finite"),
    (["channels", "pump1_speed", "table", "values"], [-40.0, 0.0, 40.0],
     r"channels\.pump1_speed\.table\.values span \[-40, 40\] rev/s does not cover range"),
    (["channels", "pump1_speed", "table", "colour"], 1,
     r"unknown key channels\.pump1_speed\.table\.colour"),
    (["channels", "position", "linear", "gian"], 10.0,
     r"unknown key channels\.position\.linear\.gian"),
    (["channels", "position", "offset_mm"], 1.0, r"unknown key channels\.position\.offset_mm"),
    (["channels", "position", "range"], [0.0, 150.0],
     r"channels\.position: range = \[0, 150\] mm maps to \[0, 15\] V, out of range"),
    (["channels", "position", "unit"], "m", r"channels\.position\.unit = 'm' is not allowed"),
    (["channels", "position", "signal_V"], [0.0, 12.0],
     r"channels\.position\.signal_V = \[0, 12\] V is out of range"),
    (["channels", "position", "table"], {"volts": [0, 10], "values": [0, 100]},
     r"channels\.position: give exactly one of 'linear' and 'table'"),
    (["channels", "position", "linear", "gain"], "ten",
     r"channels\.position\.linear\.gain = 'ten' is not a number"),
    (["channels", "flow_a"], {"unit": "mm"}, r"unknown channel channels\.flow_a"),
    (["calibrated_by"], "me", r"unknown key 'calibrated_by'"),
    (["channels", "position", "range"], KeyError, r"channels\.position\.range is missing"),
])
def test_validation_errors_name_the_key(path: list[str], value: object, match: str) -> None:
    data = _edit(path, value)
    with pytest.raises(CalibrationError, match=match):
        calibration_from_dict(data, source="rig.yaml")


def test_calibration_errors_are_hydro_errors() -> None:
    assert issubclass(CalibrationError, HydroError)


def test_missing_file_is_a_calibration_error(tmp_path) -> None:
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "nope.yaml")


@pytest.mark.parametrize("name", list(load_calibration().channels))
def test_scalar_and_array_conversions_agree(name: str) -> None:
    cal = default_calibration()[name]
    volts = np.linspace(-12.0, 12.0, 97)
    lo, hi = cal.range
    values = np.linspace(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo), 97)
    assert_allclose([cal.to_units(float(v)) for v in volts], cal.to_units(volts),
                    rtol=0, atol=1e-12)
    assert_allclose([cal.to_volts(float(u)) for u in values], cal.to_volts(values),
                    rtol=0, atol=1e-12)
    assert_allclose([quantise_volts(float(v)) for v in volts], quantise_volts(volts),
                    rtol=0, atol=0)


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _search(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    """The table's segment by search, end segments extended: the reference."""
    i = min(max(bisect.bisect_right(xp, x) - 1, 0), len(xp) - 2)
    return fp[i] + (fp[i + 1] - fp[i]) * (x - xp[i]) / (xp[i + 1] - xp[i])


_READINGS = st.floats(-1e4, 1e4) | st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-100.0, 100.0), min_size=2, max_size=6, unique=True),
       st.lists(st.floats(0.01, 50.0), min_size=5, max_size=5), st.booleans(),
       st.lists(_READINGS, min_size=1, max_size=8))
def test_a_table_s_one_float_function_is_its_search_bit_for_bit(
        xs: list[float], steps: list[float], falling: bool, readings: list[float]) -> None:
    xp = tuple(sorted(xs))
    fp = [0.0]
    for s in steps[:len(xp) - 1]:
        fp.append(fp[-1] + (-s if falling else s))
    fn = _pwl_function(xp, tuple(fp))
    for x in readings:
        assert _bits(fn(x)) == _bits(_search(x, xp, tuple(fp)))
        assert _bits(_pwl_scalar(xp, tuple(fp), x)) == _bits(_search(x, xp, tuple(fp)))


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(sorted(load_calibration().channels)), st.lists(_READINGS, max_size=8))
def test_a_channel_s_one_float_conversions_are_its_tables_bit_for_bit(
        name: str, readings: list[float]) -> None:
    cal = default_calibration()[name]
    xp, fp = cal.values, cal.volts
    if xp[0] > xp[-1]:
        xp, fp = xp[::-1], fp[::-1]
    for x in readings:
        assert _bits(cal.units_of(x)) == _bits(_search(x, cal.volts, cal.values))
        assert _bits(cal.to_units(x)) == _bits(cal.units_of(x))
        assert _bits(cal.volts_of(x)) == _bits(_search(x, xp, fp))
        assert _bits(cal.to_volts(x)) == _bits(cal.volts_of(x))


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e4, 1e4) | st.floats(-12.0, 12.0) | st.just(math.nan),
       st.sampled_from([(12, (-10.0, 10.0)), (16, (-5.0, 5.0)), (8, (0.0, 10.0))]))
def test_one_quantised_reading_is_an_array_s_bit_for_bit(volts: float, card: tuple) -> None:
    bits, range_V = card
    one = quantiser(bits=bits, range_V=range_V)(volts)
    assert type(one) is float
    assert _bits(one) == _bits(float(quantise_volts(np.array([volts]), bits=bits,
                                                    range_V=range_V)[0]))
    assert _bits(quantise_volts(volts, bits=bits, range_V=range_V)) == _bits(one)
