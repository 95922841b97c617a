"""The online identifier (augmented-state UKF, hydro_estimator.identify) on short
simulated closed-loop runs of rigs that differ from the thesis' in every identified
parameter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_analysis.runconfig import run_config
from hydro_estimator.identify import (
    IdentifierConfig,
    ParameterIdentifier,
    expected_reading,
    identify_records,
    parameter_values,
    starting_params,
)
from hydro_experiments.simulate import simulate
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams, load_params

CARD = {"pressure_resolution_MPa": 0.02}  # the 12-bit card's step (sensors.py)
RIG = RigParams().with_values({
    "pump_circuit": {"internal_leakage_mm3_per_s_MPa": 1400.0,
                     "external_leakage_a_mm3_per_s_MPa": 90.0,
                     "external_leakage_b_mm3_per_s_MPa": 90.0},
    "valve_circuit": {"flow_gain_mm3_per_s_V_sqrtMPa": 18000.0},
    "load": {"viscous_friction_N_s_per_mm": 3.5}, "oil": {"bulk_modulus_MPa": 1100.0},
    "sensors": CARD})


def _run(mode: str, duration: float = 10.0) -> tuple[dict, np.ndarray, np.ndarray]:
    r = simulate(run_config(mode=mode, reference="step", duration=duration, bandwidth=2.0,
                            params=RIG), progress=False)
    z = np.column_stack([r["x_meas"] * 1e3, r["p_a_meas"] * 1e-6, r["p_b_meas"] * 1e-6])
    u = (np.column_stack([r["n1_cmd"], r["n2_cmd"]]) / (2 * np.pi) if mode == "pump"
         else r["u"])
    return r, z, u


def test_expected_reading_is_the_mean_of_noisy_rounded_readings() -> None:
    rng = np.random.default_rng(1)
    p = np.linspace(4.0, 4.4, 9)  # one 0.4 MPa step [MPa]
    readings = np.round((p[:, None] + 0.076 * rng.standard_normal((9, 200_000))) / 0.4) * 0.4
    # Monte Carlo standard error of a mean: about 0.1 / sqrt(2e5) = 2e-4 MPa
    assert_allclose(expected_reading(p, 0.4, 0.076), readings.mean(axis=1), atol=1e-3)
    assert_allclose(expected_reading(p, 0.0, 0.076), p, rtol=0)


def test_starting_values_are_the_thesis_values_and_nothing_else_changes() -> None:
    start = starting_params(RIG, "pump")
    assert parameter_values(start, "pump") == parameter_values(RigParams(), "pump")
    assert start.sensors == RIG.sensors and start.cylinder == RIG.cylinder
    assert parameter_values(starting_params(RIG, "valve"), "valve")["k_v"] == 21380.0


def test_configuration_out_of_range_is_refused() -> None:
    with pytest.raises(ParameterError, match="random_walk_std"):
        IdentifierConfig(random_walk_std=0.0)
    with pytest.raises(ParameterError, match="supply_q"):
        IdentifierConfig(supply_q=0.0)
    with pytest.raises(ParameterError, match="supply_dynamic"):
        IdentifierConfig(supply_dynamic=1)  # type: ignore[arg-type]


def test_pump_drive_parameters_are_tracked_from_the_thesis_values() -> None:
    r, z, u = _run("pump")
    rec = identify_records(z, u, starting_params(RIG, "pump"), "pump")
    truth = parameter_values(RIG, "pump")
    final = {k: v for k, (v, _) in rec.final().items()}
    # C_e too: the held piston's creep tells it from C_i (the position's Q, Q_STATE)
    for name in ("c_i", "c_e", "b", "bulk_modulus"):
        assert final[name] == pytest.approx(truth[name], rel=0.05), name
    # the state estimate is no worse than the plain filter's (with the true parameters)
    x = r["x"] * 1e3
    rms_ident = np.sqrt(np.mean((rec.state[:, 0] - x) ** 2))
    rms_plain = np.sqrt(np.mean((r["x_hat"] * 1e3 - x) ** 2))
    assert rms_ident <= 1.1 * rms_plain


def test_valve_drive_parameters_are_tracked_from_the_thesis_values() -> None:
    _, z, u = _run("valve")
    rec = identify_records(z, u, starting_params(RIG, "valve"), "valve")
    truth = parameter_values(RIG, "valve")
    final = {k: v for k, (v, _) in rec.final().items()}
    assert final["bulk_modulus"] == pytest.approx(truth["bulk_modulus"], rel=0.05)
    assert final["k_v"] == pytest.approx(truth["k_v"], rel=0.05)
    assert final["b"] == pytest.approx(truth["b"], rel=0.10)
    assert rec.detected == ()  # the change detector watches the pump drive only


def test_the_valve_filter_models_the_supply_pressure_and_its_innovations_are_white() -> None:
    """The rig's supply sags while the piston moves; with p_s a state the change
    detector's statistic (the innovations' 0.5 s mean, whitened) is about chi-square(3)
    on the valve drive too, and held constant (supply_dynamic false) it is not."""
    _, z, u = _run("valve", duration=4.0)
    medians = {}
    for dynamic in (True, False):
        ident = ParameterIdentifier(starting_params(RIG, "valve"), "valve",
                                    IdentifierConfig(supply_dynamic=dynamic))
        assert ident.dim_state == (5 if dynamic else 4)
        statistic = np.zeros(len(z))
        u_prev = 0.0
        for k in range(len(z)):
            ident.step(z[k], u_prev)
            u_prev = u[k]
            statistic[k] = ident.detector_statistic
        medians[dynamic] = np.median(statistic[1000:])
    assert medians[True] < 5.0 < medians[False]  # measured: 1.4 and 53.5


def test_a_sample_without_measurements_only_predicts() -> None:
    ident = ParameterIdentifier(RigParams(), "pump")
    ident.step(np.array([50.0, 4.4, 7.6]), np.zeros(2))
    before = ident.P.trace()
    ident.step(np.full(3, np.nan), np.zeros(2))
    assert ident.health.skipped_updates == 1 and ident.P.trace() > before


def test_estimator_node_publishes_the_identified_parameters_in_si() -> None:
    rclpy = pytest.importorskip("rclpy")
    from hydro_estimator.assembler import Sample
    from hydro_estimator.identify import SI
    from hydro_estimator.node import EstimatorNode

    rclpy.init(args=[])
    try:
        node = EstimatorNode(cli_args=["--ros-args", "-p", "identify:=true"])
        sent: list = []
        node.pub_ident.publish = sent.append  # type: ignore[method-assign]
        z, speeds = np.array([50.0, 4.4, 7.6]), np.zeros(2)
        for k in range(5):
            node.filter_sample(Sample(ns=k * 1_000_000, z=z, command=speeds, complete=True))
        node.publish_identified()
        msg = sent[-1]
        ident = node.identifier
        assert list(msg.name) == [SI[n][0] for n in ("c_i", "c_e", "b", "bulk_modulus")]
        assert_allclose(msg.position, [v * SI[n][1] for n, v in ident.parameters.items()],
                        rtol=1e-12)
        assert_allclose(msg.velocity, [v * SI[n][1] for n, v in ident.parameter_std.items()],
                        rtol=1e-12)
        assert all(s > 0 for s in msg.velocity)
        assert msg.header.stamp.nanosec == 4_000_000  # the last filtered sample's time
        assert ident.health.steps == 5
        node.destroy_node()
    finally:
        rclpy.shutdown()


# RIG on the thesis' 0.4 MPa transducers, the file docs/experiments.md checks with
WORN = load_params(Path(__file__).parent / "rigs" / "ident_rig_a.yaml")


def _online(z: np.ndarray, u: np.ndarray, params: RigParams, config: IdentifierConfig
            ) -> tuple[ParameterIdentifier, np.ndarray, np.ndarray]:
    """The identifier sample by sample, as the node runs it: (identifier, C_i estimate
    and detector statistic per sample)."""
    ident = ParameterIdentifier(starting_params(params, "pump"), "pump", config)
    c_i, statistic = np.empty(len(z)), np.empty(len(z))
    u_prev = np.zeros(2)
    for k in range(len(z)):
        ident.step(z[k], u_prev)
        u_prev = u[k]
        c_i[k] = ident.parameters["c_i"]
        statistic[k] = ident.detector_statistic
    return ident, c_i, statistic


@pytest.mark.parametrize("name", ["ident_rig_a.yaml", "ident_rig_b.yaml"])
def test_the_rig_files_differ_from_the_thesis_rig_in_every_identified_parameter(name) -> None:
    params = load_params(Path(__file__).parent / "rigs" / name)
    for mode in ("pump", "valve"):
        rig, thesis = parameter_values(params, mode), parameter_values(RigParams(), mode)
        assert all(abs(rig[k] / thesis[k] - 1) >= 0.15 for k in rig), mode
    assert params.sensors == RigParams().sensors  # the thesis' 0.4 MPa transducers


def test_a_doubled_internal_leakage_is_detected_and_followed() -> None:
    change = "3:pump_circuit.internal_leakage_mm3_per_s_MPa=2800"  # C_i doubled at 3 s
    r = simulate(run_config(mode="pump", reference="step", duration=6.0, bandwidth=2.0,
                            params=WORN, changes=[change]), progress=False)
    z = np.column_stack([r["x_meas"] * 1e3, r["p_a_meas"] * 1e-6, r["p_b_meas"] * 1e-6])
    u = np.column_stack([r["n1_cmd"], r["n2_cmd"]]) / (2 * np.pi)
    # the start-up hold-off is shortened to fit the change into a short run
    ident, c_i, _ = _online(z, u, WORN, IdentifierConfig(holdoff_s=2.0))
    # declared after the change and before the pressures have settled (0.1 s); the
    # shortened hold-off lets it fire once more 2 s later, when the re-learnt estimates
    # of this short run still misfit (E +190 %, C_e -91 %: the statistic up to 74)
    assert 1 <= len(ident.changes_detected) <= 2
    assert 3.0 <= ident.changes_detected[0] <= 3.1
    t = np.arange(len(z)) * 1e-3
    before = c_i[t < 3.0][-1]
    # half way to the new truth within 1 s, and nearer to it than to the old one at the end
    assert np.any(c_i[(t >= 3.0) & (t <= 4.0)] >= before + 0.5 * (2800.0 - before))
    assert abs(c_i[-1] - 2800.0) < abs(c_i[-1] - 1400.0)


def test_without_a_change_nothing_is_detected_and_the_statistic_stays_small() -> None:
    _, z, u = _run("pump", duration=4.0)
    ident, _, statistic = _online(z, u, RIG, IdentifierConfig(holdoff_s=0.5))
    assert ident.changes_detected == []
    # about chi-square(3) (mean 3) with the right parameters, far below the threshold
    assert np.median(statistic[500:]) < 10.0 < ident.config.detector_threshold


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_the_compiled_sigma_propagation_is_the_model_with_each_points_parameters(
        mode: str) -> None:
    """f[] of the augmented filter, against its definition in plain Python: each sigma
    point's state through rig_step with the model's coefficients, the identified ones
    ``initial * exp(theta)`` (C_e in both chamber slots), its parameters unchanged; the
    valve drive's supply pressure a state (the point's own p_s, the supply pumps at
    their speed)."""
    from hydro_estimator.identify import _FIELDS
    from hydro_plant.model import make_workspace, rig_step

    ident = ParameterIdentifier(WORN, mode)
    DIM_STATE = ident.dim_state
    assert DIM_STATE == (4 if mode == "pump" else 5)
    rng = np.random.default_rng(4)
    ident.initialise(np.array([50.0, 4.0, 7.9]) if mode == "pump" else np.array([50.0, 1, 1.9]))
    ident.P[DIM_STATE:, DIM_STATE:] *= 0.5
    ident.x[DIM_STATE:] = rng.normal(0.0, 0.2, len(ident.names))
    u = np.array([3.0, -2.5]) if mode == "pump" else 0.3
    ident.compute_process_sigmas(1e-3, u=u)
    sigmas = ident.points_fn.sigma_points(ident.x, ident.P)
    for i, s in enumerate(sigmas):
        values = dict(zip(ident.names, (ident.initial * np.exp(s[DIM_STATE:])).tolist(),
                          strict=True))
        c = ident.coeffs._replace(**{f: values[name] for name in ident.names
                                     for f in _FIELDS[name]})
        row = np.zeros((1, ident._one.shape[1]))
        row[0, :DIM_STATE] = s[:DIM_STATE]
        U = np.zeros(2)
        if mode == "pump":
            U[:] = u
            row[0, 5:] = U
        else:
            U[:] = (u, ident.coeffs.supply_speed)
            row[0, 5] = u
        rig_step(row, U, c, 1e-3, ident.config.substeps, make_workspace(1))
        assert_allclose(ident.sigmas_f[i, :DIM_STATE], row[0, :DIM_STATE], rtol=1e-13,
                        atol=1e-12)
        assert np.array_equal(ident.sigmas_f[i, DIM_STATE:], s[DIM_STATE:])
