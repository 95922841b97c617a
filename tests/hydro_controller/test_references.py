"""Reference signals: shapes of the thesis' test signals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_controller.references import Reference, SampledReference, thesis_reference
from hydro_plant.errors import ParameterError

T = np.arange(0, 100, 1e-3)


def test_step_is_a_square_wave_around_the_offset() -> None:
    r = thesis_reference("step", "pump")  # 5.2: 10 mm at 0.5 Hz around 50 mm
    x = r(T[:4000])
    assert set(np.unique(x)) == {40.0, 60.0}
    edges = np.flatnonzero(np.diff(x)) + 1
    assert_allclose(edges[:3] * 1e-3, [1.0, 2.0, 3.0], atol=1e-9)  # a level every 1/(2 f)
    assert x[0] == 60.0


def test_chirp_sweeps_linearly_at_constant_amplitude() -> None:
    r = thesis_reference("chirp", "pump")  # 5.4.3: 4 mm, 0.1 -> 10 Hz over 100 s
    x = r(T) - 50.0
    assert np.max(np.abs(x)) == pytest.approx(4.0, rel=1e-4)
    crossings = np.flatnonzero(np.diff(np.signbit(x))) * 1e-3  # zero crossings
    f = 0.5 / np.diff(crossings)
    mid = 0.5 * (crossings[1:] + crossings[:-1])
    assert_allclose(f[mid > 5], 0.1 + (10 - 0.1) * mid[mid > 5] / 100, rtol=0.02)
    assert r(150.0) == 50.0  # holds the offset after the sweep


def test_step_chirp_is_the_step_plus_a_chirp_of_0p4_its_amplitude() -> None:
    t = np.arange(0, 20.0, 1e-3)
    ref = thesis_reference("step_chirp", "pump", duration=20.0)
    step = thesis_reference("step", "pump")
    chirp = Reference("chirp", 4.0, 0.0, f0=0.1, f1=5.0, duration=20.0)
    assert_allclose(ref(t), step(t) + chirp(t), rtol=0, atol=1e-12)
    assert ref.sample(0.25) == pytest.approx(float(step(0.25) + chirp(0.25)), abs=1e-12)
    assert ref.max_rate() == math.inf


def test_decaying_open_loop_sweep_of_5_4_2() -> None:
    r = thesis_reference("openloop", "pump")
    assert (r.unit, r.amplitude, r.tau, r.f0, r.f1, r.duration) == ("V", 10.0, 13.77, 10.0, 0.1, 70.0)
    t = np.arange(0, 70, 1e-3)
    u = r(t)
    envelope = 10 * np.exp(-t / 13.77)
    assert np.all(np.abs(u) <= envelope + 1e-9)
    assert np.max(np.abs(u[:2000])) == pytest.approx(10 * np.exp(-0.025 / 13.77), rel=0.01)


def test_valve_open_loop_sweep_of_5_4_4() -> None:
    r = thesis_reference("openloop", "valve")
    u = r(T)
    assert (r.unit, r.offset) == ("V", -0.1)
    assert np.max(u) == pytest.approx(0.9, abs=1e-3) and np.min(u) == pytest.approx(-1.1, abs=1e-3)


def test_friction_chirp_of_5_1_2() -> None:
    r = thesis_reference("friction", "pump")
    assert (r.amplitude, r.offset, r.f0, r.f1, r.duration) == (5.0, 50.0, 0.1, 4.0, 66.0)


@pytest.mark.parametrize("kind", ["step", "sine", "chirp", "friction", "openloop"])
def test_one_sample_equals_the_vectorised_signal(kind: str) -> None:
    r = thesis_reference(kind, "valve")
    t = np.linspace(0, 20, 97)
    assert_allclose([r.sample(ti) for ti in t], r(t), rtol=0, atol=0)


@pytest.mark.parametrize("kind", ["step", "sine", "chirp", "step_chirp", "openloop"])
def test_the_sampled_reference_is_the_offline_signal_on_the_grid_in_any_order(kind) -> None:
    r = thesis_reference(kind, "pump")
    offline = r(np.arange(3500) * 1e-3)  # as hydro simulate forms t_k = k dt
    grid = SampledReference(r, 1e-3, block=1000)
    # forwards over block ends, back to an earlier block (a resent window), a late start
    order = [*range(0, 1200), *range(990, 1010), 3499, *range(2000, 2100), 5, 999, 1000]
    values = [grid.at(k) for k in order]
    assert values == offline[order].tolist()  # bit for bit
    assert all(type(v) is float for v in values)


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="ramp"), "kind = 'ramp' is not allowed"),
    (dict(kind="step", amplitude=-1.0), "amplitude = -1.0 is out of range"),
    (dict(kind="sine", amplitude=1.0, frequency=0.0), "frequency = 0.0 Hz is out of range"),
    (dict(kind="chirp", amplitude=1.0, f0=0.0), "f0 = 0.0"),
    (dict(kind="chirp", amplitude=1.0, duration=math.nan), "duration = nan is not finite"),
])
def test_invalid_signals_are_refused(kwargs, match) -> None:
    with pytest.raises(ParameterError, match=match):
        Reference(**kwargs)
