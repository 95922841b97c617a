"""The offline closed loop against the thesis' closed-loop results (chapter 5).

Shortened signals: a 60 s chirp instead of 100 s (the FFT ratio of a faster sweep
reads the bandwidth high: 5.8 Hz from 30 s, 5.3 Hz from 100 s, 5.0 Hz in (4.24)),
2-4 s of steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hydro_analysis.frequency import bandwidth_hz, fft_response, magnitude_at
from hydro_analysis.runconfig import run_config
from hydro_controller.design import design_pump
from hydro_experiments.cli import main
from hydro_experiments.simulate import load, simulate
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

QUIET = RigParams().with_values({"sensors": {
    "position_noise_variance_mm2": 0.0, "pressure_a_noise_variance_MPa2": 0.0,
    "pressure_b_noise_variance_MPa2": 0.0, "supply_pressure_noise_variance_MPa2": 0.0,
    "position_resolution_mm": 0.0, "pressure_resolution_MPa": 0.0}})


@pytest.fixture(scope="module")
def pump_chirp() -> dict:
    return simulate(run_config(mode="pump", reference="chirp", duration=60.0, bandwidth=5.0))


def test_pump_closed_loop_bandwidth_is_the_design_bandwidth(pump_chirp) -> None:
    r = pump_chirp
    h = fft_response(r["x_ref"], r["x"], f_start=0.1, f_stop=10.0)  # Appendix C
    assert magnitude_at(h, 1.0) == pytest.approx(0.0, abs=0.3)
    assert bandwidth_hz(h) == pytest.approx(5.0, rel=0.12)


def test_pump_chamber_pressures_settle_near_4_1_and_7_9_mpa(pump_chirp) -> None:
    r = pump_chirp
    first = slice(0, 3000)  # low frequencies: the dynamic pressure is small
    assert np.mean(r["p_a"][first]) / 1e6 == pytest.approx(4.1, abs=0.1)
    assert np.mean(r["p_b"][first]) / 1e6 == pytest.approx(7.9, abs=0.1)


def test_filtered_position_beats_the_measurement(pump_chirp) -> None:
    r = pump_chirp
    raw = np.sqrt(np.mean((r["x_meas"] - r["x"]) ** 2))
    filtered = np.sqrt(np.mean((r["x_hat"] - r["x"]) ** 2))
    assert filtered < 0.5 * raw
    velocity = np.sqrt(np.mean((r["v_hat"] - r["v"]) ** 2))
    assert velocity < 0.05 * np.std(r["v"])  # the velocity estimate tracks the motion


def _time_to_632(r: dict, edge_s: float) -> float:
    k0 = int(round(edge_s * 1000))
    x0, xf = r["x"][k0 - 1], r["x_ref"][k0]
    frac = (r["x"][k0:k0 + 1000] - x0) / (xf - x0)
    return float(np.argmax(frac >= 0.632)) * 1e-3


@pytest.mark.parametrize("bandwidth, amplitude", [(2.0, 0.010), (10.0, 0.0025)])
def test_step_reaches_63_percent_at_the_time_constant(bandwidth: float, amplitude: float) -> None:
    # 5.2: T = 1/(2 pi f). The poles at -600/-700 add to the dominant lag: the designed
    # closed loop (4.24) itself reaches 63.2 % at 1.04 T (2 Hz) and 1.20 T (10 Hz).
    design = "continuous" if bandwidth == 2.0 else "sampled"
    r = simulate(run_config(mode="pump", reference="step", duration=2.0, bandwidth=bandwidth,
                            amplitude=amplitude, design=design))
    T = 1.0 / (2 * math.pi * bandwidth)
    tf = design_pump(RigParams(), bandwidth_hz=bandwidth).feedback.closed_loop_tf()
    t = np.arange(0, 10 * T, 1e-5)
    _, y = signal.step(tf, T=t)
    t_model = t[np.argmax(y >= 0.632)]
    for edge in (1.0,):
        measured = _time_to_632(r, edge)
        assert measured == pytest.approx(t_model, rel=0.10)
        if bandwidth == 2.0:
            assert measured == pytest.approx(T, rel=0.10)


def test_no_steady_state_error_without_friction_or_noise() -> None:
    r = simulate(run_config(mode="pump", reference="step", duration=2.0, bandwidth=5.0,
                            params=QUIET))
    err = r["x"][1800:2000] - r["x_ref"][1800:2000]
    assert np.max(np.abs(err)) < 1e-6  # [m]


def test_valve_loop_is_stable_with_gain_switching() -> None:
    r = simulate(run_config(mode="valve", reference="step", duration=4.0, bandwidth=2.0))
    assert r["meta"]["law_status"]["switches"] >= 3
    assert r["meta"]["law_status"]["saturated"] == 0
    for end in (1.95, 2.95, 3.95):  # end of each half period
        k = int(end * 1000)
        assert abs(r["x"][k] - r["x_ref"][k]) < 0.5e-3  # [m]
    assert np.all(np.abs(r["v"]) < 0.5)  # [m/s]: no runaway


def test_valve_without_noise_settles_exactly() -> None:
    r = simulate(run_config(mode="valve", reference="step", duration=3.0, bandwidth=2.0,
                            params=QUIET))
    err = r["x"][2800:3000] - r["x_ref"][2800:3000]
    assert np.max(np.abs(err)) < 2e-6


def test_valve_chirp_tracks_with_the_designed_bandwidth() -> None:
    r = simulate(run_config(mode="valve", reference="chirp", duration=30.0, bandwidth=5.0))
    h = fft_response(r["x_ref"], r["x"], f_start=0.1, f_stop=10.0)
    assert magnitude_at(h, 1.0) == pytest.approx(0.0, abs=0.5)
    assert 3.0 < bandwidth_hz(h) < 8.0


def test_same_seed_same_result_other_seed_other_noise() -> None:
    a = simulate(run_config(mode="pump", reference="sine", duration=0.5, seed=7))
    b = simulate(run_config(mode="pump", reference="sine", duration=0.5, seed=7))
    c = simulate(run_config(mode="pump", reference="sine", duration=0.5, seed=8))
    np.testing.assert_array_equal(a["x_meas"], b["x_meas"])
    assert not np.array_equal(a["x_meas"], c["x_meas"])


@pytest.mark.parametrize("mode, extra", [("pump", {"n1", "n2"}), ("valve", {"p_s"})])
def test_hydro_simulate_writes_si_records(tmp_path, capsys, mode: str, extra: set) -> None:
    out = tmp_path / "run.npz"
    code = main(["simulate", "--mode", mode, "--reference", "step", "--duration", "0.3",
                 "--out", str(out)])
    assert code == 0
    r = load(out)
    keys = {"t", "x_ref", "x", "x_meas", "x_hat", "v", "v_hat", "p_a", "p_b", "p_a_meas",
            "p_b_meas", "p_a_hat", "p_b_hat", "u"} | extra
    assert keys <= set(r)
    assert all(r[k].shape == (300,) for k in keys)
    assert r["x"][0] == pytest.approx(0.05)  # metres
    assert 1e6 < np.mean(r["p_b"]) < 2e7  # pascals
    assert r["meta"]["mode"] == mode
    assert "\r" not in capsys.readouterr().err  # no progress bar when not on a terminal


def test_bad_options_are_refused() -> None:
    with pytest.raises(ParameterError, match="duration = -1.0 s is out of range"):
        run_config(mode="pump", reference="step", duration=-1.0)
    with pytest.raises(ParameterError, match="reference = 'ramp' is not allowed"):
        run_config(mode="pump", reference="ramp", duration=1.0)


@pytest.mark.parametrize("mode, options", [
    ("pump", {"reference": "chirp", "changes": ["0.7:oil.bulk_modulus_MPa=900"]}),
    ("pump", {"reference": "step", "amplitude": 0.3}),  # past the stroke: clamped, saturated
    ("pump", {"reference": "openloop"}),
    ("valve", {"reference": "chirp", "dead_band": 0.05,
               "changes": ["0.7:oil.bulk_modulus_MPa=900"]}),
    ("valve", {"reference": "step", "amplitude": 0.3}),
    ("valve", {"reference": "openloop"}),
])
def test_the_compiled_loop_is_the_python_loop_bit_for_bit(monkeypatch, mode: str,
                                                          options: dict) -> None:
    import hydro_experiments.simulate as sim

    compiled = []
    kernel = "pump_samples" if mode == "pump" else "valve_samples"
    original = getattr(sim, kernel)

    def counted(k: int, stop: int, *args: object) -> tuple:
        out = original(k, stop, *args)
        compiled.append(out[0] - k)
        return out

    monkeypatch.setattr(sim, kernel, counted)
    config = run_config(mode=mode, duration=1.5, **options)
    fast = simulate(config, progress=False)
    slow = simulate(config, progress=False, compiled_loop=False)
    assert sum(compiled) > 0.95 * config.steps  # the compiled calls ran almost every sample
    for name, values in slow.items():
        if name != "meta":
            assert np.array_equal(fast[name], values, equal_nan=True), name
    for key in ("law_status", "estimator_health"):
        assert fast["meta"][key] == slow["meta"][key]
    if options["reference"] == "step":
        assert slow["meta"]["law_status"]["reference_clamped"] > 0
        assert slow["meta"]["law_status"]["saturated"] > 0
