"""The experiments' analysis (``hydro_analysis.evaluate``) on offline simulations.

The offline simulator runs the same step functions as the node graph (the lockstep
graph reproduces it sample for sample, tests/test_graph.py), so these tests check the
identification and the metrics quickly, with parameter sets other than the thesis'.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_analysis.evaluate import RunResult, analyse_run, clean_json, summarise
from hydro_analysis.runspec import (
    ExperimentError,
    ExperimentPlan,
    RunSpec,
    infer_run_spec,
    parse_gains,
)
from hydro_experiments.experiments import plan_experiment
from hydro_experiments.simulate import simulate
from hydro_plant.params import RigParams, params_to_yaml

FINE = {"sensors": {"pressure_resolution_MPa": 0.02}}  # the 12-bit card's resolution


def _run(analysis: str, *, params: RigParams | None = None, **options: object) -> RunResult:
    spec = RunSpec(analysis, analysis, "bag", dict(options),
                   params_to_yaml(params or RigParams()))
    return analyse_run(spec, simulate(spec.config(), progress=False))


def _leakage(params: RigParams, *, duration: float = 4.0) -> dict:
    holds = [_run("hold", params=params, mode="pump", reference="hold", duration=duration,
                  p_sum=p_sum, bandwidth=2.0) for p_sum in (8.0, 12.0, 16.0)]
    return summarise("leakage", holds)


def _with_leakage(c_i: float, c_e: float, extra: dict | None = None) -> RigParams:
    values = {"pump_circuit": {"internal_leakage_mm3_per_s_MPa": c_i,
                               "external_leakage_a_mm3_per_s_MPa": c_e,
                               "external_leakage_b_mm3_per_s_MPa": c_e}}
    return RigParams().with_values({**values, **(extra or {})})


@pytest.mark.parametrize("c_i, c_e", [(700.0, 250.0), (1500.0, 60.0)])
@pytest.mark.parametrize("resolution", [0.4, 0.02])
def test_leakage_identification_recovers_the_simulated_coefficients(c_i, c_e,
                                                                    resolution) -> None:
    params = _with_leakage(c_i, c_e, {"sensors": {"pressure_resolution_MPa": resolution}})
    m = _leakage(params)
    # the flow balance (3.31)/(3.35) over three points: a few per mille from the pump
    # speeds' scatter, a per cent more from the 0.4 MPa quantisation
    assert_allclose(m["c_i"], c_i, rtol=0.02)
    assert_allclose(m["c_e"], c_e, rtol=0.05)
    assert m["parameters"] == {"c_i": c_i, "c_e": c_e}


def test_speed_ratio_method_is_exact_without_a_static_load() -> None:
    params = _with_leakage(900.0, 150.0, {"load": {"gravity_m_per_s2": 0.0}})
    m = _leakage(params)["methods"]["speed_ratio"]
    assert_allclose([m["c_i"], m["c_e"]], [900.0, 150.0], rtol=0.02)


def test_speed_ratio_method_is_biased_by_the_weight_of_a_vertical_load() -> None:
    m = _leakage(RigParams())["methods"]["speed_ratio"]
    # (5.1)-(5.4) neglect m g / A_B = 0.12 MPa: C_e comes out well above 120
    assert m["c_e"] > 130.0
    assert m["c_i"] < 1097.0 * 0.97


@pytest.mark.parametrize("b, coulomb", [(4.0, 40.0), (3.2, 0.0)])
def test_friction_identification_recovers_the_simulated_coefficients(b, coulomb) -> None:
    params = RigParams().with_values({
        "load": {"viscous_friction_N_s_per_mm": b, "coulomb_friction_N": coulomb}, **FINE})
    res = _run("friction", params=params, mode="pump", reference="friction", duration=66.0,
               law="proportional", proportional_gain=1.0, p_sum=12.0)
    f = res.metrics["friction"]
    truth = f["by_signal"]["truth"]  # (5.7) on the true pressures: the method itself
    assert_allclose(truth["b"], b, rtol=0.015)
    assert_allclose([truth["coulomb_extension_N"], -truth["coulomb_retraction_N"]],
                    [coulomb, coulomb], atol=3.0)
    # the thesis' way, on measured pressures at the card's 0.02 MPa: noise-limited
    assert_allclose(f["b"], b, rtol=0.08)
    assert_allclose([f["coulomb_extension_N"], -f["coulomb_retraction_N"]], [coulomb, coulomb],
                    atol=12.0)


def test_the_0p4_mpa_transducer_resolution_biases_the_friction_identification() -> None:
    res = _run("friction", mode="pump", reference="friction", duration=30.0,
               law="proportional", proportional_gain=1.0, p_sum=12.0)
    f = res.metrics["friction"]
    assert f["force_quantum_N"]["chamber_a"] == pytest.approx(785.4, abs=0.1)
    bias = f["measurement_bias"]
    # a static offset of more than 100 N on both Coulomb levels, from rounding the pressures
    assert bias["coulomb_extension_N"] < -100 and bias["coulomb_retraction_N"] < -100
    assert f["by_signal"]["truth"]["b"] == pytest.approx(2.6, rel=0.01)


@pytest.mark.parametrize("mode, tolerance", [("pump", 0.12), ("valve", 0.12)])
def test_closed_loop_bandwidth_is_near_the_design(mode, tolerance) -> None:
    res = _run("closedloop", mode=mode, reference="chirp", duration=20.0, bandwidth=5.0)
    fr = res.metrics["frequency_response"]
    assert_allclose(fr["bandwidth_hz"], 5.0, rtol=tolerance)
    assert_allclose(fr["bandwidth_h1_hz"], 5.0, rtol=tolerance)
    assert_allclose(fr["model_bandwidth_hz"], 5.0, rtol=0.02)  # (4.24)/(4.45): pole -2 pi 5
    assert fr["coherence_min"] > 0.9


def test_step_time_constant_is_the_design_time_constant_of_the_pump_drive() -> None:
    res = _run("step", mode="pump", reference="step", duration=4.0, bandwidth=2.0)
    s = res.metrics["step"]
    assert s["design_time_constant_s"] == pytest.approx(1 / (2 * math.pi * 2.0))
    assert_allclose(s["time_constant_s"], s["design_time_constant_s"], rtol=0.08)
    assert abs(s["steady_state_error_m"]) < 1e-4  # 0.1 mm
    assert s["rising"]["edges"] + s["falling"]["edges"] == 3  # edges at 1, 2, 3 s


def test_open_loop_response_is_an_integrator_matching_the_model() -> None:
    res = _run("openloop", mode="pump", reference="openloop", duration=30.0)
    o = res.metrics["open_loop"]
    assert_allclose(o["low_frequency_slope_db_per_decade"], -20.0, atol=1.0)
    assert o["model_error_db_rms"]["model"] < 1.0  # [dB]
    assert o["model_natural_frequency_hz"]["model"] == pytest.approx(299.0, abs=1.0)  # ~295


@pytest.fixture(scope="module")
def compare_results() -> list[RunResult]:
    out = []
    for mode in ("pump", "valve"):
        out.append(_run("step", mode=mode, reference="step", duration=3.0, bandwidth=2.0))
        out.append(_run("closedloop", mode=mode, reference="chirp", duration=10.0,
                        bandwidth=5.0))
    return out


def test_valve_drive_needs_more_energy_than_the_pump_drive(compare_results) -> None:
    m = summarise("compare", compare_results)
    assert m["valve"]["energy"]["input_j"] > 10 * m["pump"]["energy"]["input_j"]
    assert m["valve"]["energy"]["efficiency"] < m["pump"]["energy"]["efficiency"]
    assert m["valve_to_pump_energy_ratio"] > 10


def test_compare_metrics_hold_the_constant_pressure_maximum(compare_results) -> None:
    m = summarise("compare", compare_results)
    assert m["cp_valve_limit"]["max_efficiency"] == pytest.approx(0.385, abs=5e-4)  # (2.10)
    assert m["valve"]["energy"]["cp_max_efficiency"] == pytest.approx(0.385, abs=5e-4)
    for mode in ("pump", "valve"):
        assert set(m[mode]) >= {"bandwidth_hz", "step", "energy"}
        assert set(m[mode]["step"]) >= {"time_constant_s", "overshoot_pct",
                                        "steady_state_error_m"}
        assert set(m[mode]["energy"]) >= {"input_j", "efficiency"}


def test_a_dropped_reference_sample_is_restored_from_the_known_signal() -> None:
    spec = RunSpec("step", "step", "bag", {"mode": "pump", "reference": "step", "duration": 3.0,
                                            "bandwidth": 2.0}, params_to_yaml(RigParams()))
    records = simulate(spec.config(), progress=False)
    full = analyse_run(spec, records).metrics["step"]["time_constant_s"]
    gappy = dict(records)
    for key in ("x_ref", "x_hat"):  # the closed loop's reference is x_ref
        gappy[key] = records[key].copy()
        gappy[key][990:1300] = np.nan  # 0.3 s lost around the first edge
    res = analyse_run(spec, gappy)
    assert np.all(np.isfinite(res.records["x_ref"]))
    assert res.metrics["step"]["time_constant_s"] == pytest.approx(full, rel=1e-9)


def test_an_edge_whose_measurements_were_dropped_is_left_out() -> None:
    spec = RunSpec("step", "step", "bag", {"mode": "pump", "reference": "step", "duration": 4.0,
                                            "bandwidth": 2.0}, params_to_yaml(RigParams()))
    records = simulate(spec.config(), progress=False)
    records["x_meas"] = records["x_meas"].copy()
    records["x_meas"][2500:2700] = np.nan  # 20 % of the segment after the edge at 2 s
    s = analyse_run(spec, records).metrics["step"]
    assert s["edges_skipped_for_dropped_samples"] == 1
    assert [e["time_s"] for e in s["edges"]] == [1.0, 3.0]


@pytest.mark.parametrize("analysis, options, expected", [
    ("step", {"reference": "step", "duration": 3.0, "bandwidth": 2.0}, "step"),
    ("closedloop", {"reference": "chirp", "duration": 6.0, "bandwidth": 5.0}, "closedloop"),
    ("hold", {"reference": "hold", "duration": 1.0, "bandwidth": 2.0}, "hold"),
    ("openloop", {"reference": "openloop", "duration": 6.0}, "openloop"),
])
def test_a_foreign_bag_s_kind_is_inferred_from_its_reference(analysis, options,
                                                             expected) -> None:
    spec = RunSpec(analysis, analysis, "bag", {"mode": "valve", **options},
                   params_to_yaml(RigParams()))
    records = simulate(spec.config(), progress=False)
    records["meta"] = {"mode": "valve", "open_loop": analysis == "openloop"}
    inferred = infer_run_spec(records, bag="rig")
    assert inferred.analysis == expected
    assert "kind" in inferred.inferred
    if expected == "closedloop":
        assert inferred.options["f0"] == pytest.approx(0.1, rel=0.3)
        assert inferred.options["f1"] == pytest.approx(10.0, rel=0.1)


def test_the_bandwidth_of_a_foreign_bag_comes_from_the_recorded_gains() -> None:
    spec = RunSpec("cl", "closedloop", "bag", {"mode": "pump", "reference": "chirp",
                                                "duration": 4.0, "bandwidth": 5.0},
                   params_to_yaml(RigParams()))
    records = simulate(spec.config(), progress=False)
    records["meta"] = {"mode": "pump", "open_loop": False}
    diag = {"hydro/controller": {"gains": "[0.2404, -0.0601, 1.6191]"}}
    assert infer_run_spec(records, bag="rig", diagnostics=diag).options["bandwidth"] == 5.0
    proportional = {"hydro/controller": {"gains": "[1.0000, 0.0000, 0.0000]"}}
    assert infer_run_spec(records, bag="rig", diagnostics=proportional).analysis == "friction"


@pytest.mark.parametrize("text, expected", [
    ("[0.2404, -0.0601, 1.6191]", {"pump": [0.2404, -0.0601, 1.6191]}),
    ("ext [0.1141, -0.0320, 0.7839], ret [0.1597, -0.0448, 1.0952]",
     {"extension": [0.1141, -0.032, 0.7839], "retraction": [0.1597, -0.0448, 1.0952]}),
    ("", {}), ("[1.0, 2.0]", {}),
])
def test_controller_gains_are_parsed_from_the_diagnostics(text, expected) -> None:
    assert parse_gains(text) == expected


def test_metrics_are_plain_json() -> None:
    assert clean_json({"a": np.float64("nan"), "b": np.arange(2), "c": (np.int32(3),)}) == \
        {"a": None, "b": [0, 1], "c": [3]}


@pytest.mark.parametrize("kind, options, match", [
    ("step", {}, "needs --mode"),
    ("leakage", {"mode": "valve"}, "pump drive"),
    ("closedloop", {"mode": "pump", "duration": -1.0}, "duration"),
    ("nonsense", {"mode": "pump"}, "not allowed"),
])
def test_bad_experiment_options_are_refused(kind, options, match) -> None:
    with pytest.raises(ExperimentError, match=match):
        plan_experiment(kind, **options)


def test_compare_plan_runs_both_drives_with_a_short_chirp_by_default() -> None:
    plan = plan_experiment("compare")
    assert [r.name for r in plan.runs] == ["pump_step", "pump_closedloop", "valve_step",
                                           "valve_closedloop"]
    assert [r.bag for r in plan.runs][0] == "bag_pump_step"
    chirp = plan.runs[1].config()
    assert chirp.duration == 30.0 and chirp.law.bandwidth_hz == 5.0
    assert plan.runs[0].config().law.bandwidth_hz == 2.0
    assert any("100 s" in n for n in plan.settings["notes"])
    assert ExperimentPlan.from_dict(plan.to_dict()) == plan


def test_analyze_refuses_a_path_that_is_neither_bag_nor_experiment(tmp_path, capsys) -> None:
    from hydro_experiments.cli import main

    assert main(["analyze", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "neither an experiment directory" in capsys.readouterr().err


def test_dropped_samples_are_counted_within_the_run_only() -> None:
    spec = RunSpec("step", "step", "bag", {"mode": "pump", "reference": "step", "duration": 2.0,
                                            "bandwidth": 2.0}, params_to_yaml(RigParams()))
    records = simulate(spec.config(), progress=False)
    ms = 1_000_000
    records["meta"] = {"first_stamp_ns": 0, "stamps": {
        "/hydro/estimate": {"period_ns": ms, "missing": 250, "n_gaps": 2,
                            "gaps": [[100 * ms, 50], [2000 * ms, 200]]},  # 2nd: past the end
        "/hydro/reference": {"period_ns": ms, "missing": 0, "n_gaps": 0, "gaps": []}}}
    q = analyse_run(spec, records).metrics["data_quality"]
    assert q["dropped_samples"] == 50
    assert q["dropped_by_topic"] == {"/hydro/estimate": 50}
