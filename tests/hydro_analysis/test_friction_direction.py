"""Friction per direction (5.1.2) through the 0.4 MPa pressure resolution: sweeps at
dithered pressure sums, pooled."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_analysis.identification import (
    dithered_pressure_sums,
    friction_from_chirp,
    pooled_friction,
)
from hydro_analysis.runconfig import run_config
from hydro_experiments.experiments import plan_experiment
from hydro_experiments.simulate import simulate
from hydro_plant.errors import HydroError
from hydro_plant.linear import pump_steady_pressures
from hydro_plant.params import RigParams

B = 4.0  # [N s/mm], the same both ways (the model has one viscous coefficient)
RIG = RigParams().with_values({"load": {"viscous_friction_N_s_per_mm": B,
                                        "coulomb_friction_N": 40.0}})


def test_dithered_sums_shift_chamber_a_evenly_over_one_resolution_step() -> None:
    sums = dithered_pressure_sums(12.0, params=RIG, count=4)
    g, p_ls = RIG.cylinder.gamma, RIG.static_load_pressure_MPa
    p_a = np.array([pump_steady_pressures(ps, g, p_ls)[0] for ps in sums])
    q = RIG.sensors.pressure_resolution_MPa
    assert sums[0] == 12.0 and len(sums) == 4
    assert_allclose(np.diff(p_a), q / 4, atol=1e-3)  # the sums are rounded to 1 kPa


def test_no_resolution_step_needs_one_sweep() -> None:
    rig = RIG.with_values({"sensors": {"pressure_resolution_MPa": 0.0}})
    assert dithered_pressure_sums(12.0, params=rig, count=4) == (12.0,)


def test_pooling_one_sweep_gives_its_own_fit() -> None:
    rng = np.random.default_rng(4)
    v = 0.1 * np.sin(np.linspace(0, 40 * math.pi, 20_000))  # [m/s]
    p_b = np.full(v.size, 8e6)
    area_a, area_b = RIG.cylinder.area_a_mm2 * 1e-6, RIG.cylinder.area_b_mm2 * 1e-6
    force = B * v * 1e3 + 30.0 * np.sign(v) + rng.normal(0, 5.0, v.size)
    p_a = (force + RIG.load.mass_kg * RIG.load.gravity_m_per_s2 + p_b * area_b) / area_a
    one = friction_from_chirp(p_a, p_b, v, params=RIG, acceleration=np.zeros(v.size))
    pooled = pooled_friction([one])
    assert pooled.viscous_extension_N_s_per_mm == one.viscous_extension_N_s_per_mm
    assert pooled.viscous_retraction_N_s_per_mm == one.viscous_retraction_N_s_per_mm
    assert_allclose(pooled.bin_friction_N, one.bin_friction_N, equal_nan=True, rtol=0)


def test_pooling_nothing_is_refused() -> None:
    with pytest.raises(HydroError, match="at least one"):
        pooled_friction([])


def test_per_direction_friction_survives_the_pressure_resolution() -> None:
    # four 5 s sweeps (20 s simulated) at the 0.4 MPa transducers of section 3.1
    analyses = []
    for i, p_sum in enumerate(dithered_pressure_sums(12.0, params=RIG, count=4)):
        config = run_config(mode="pump", reference="friction", duration=5.0,
                            law="proportional", proportional_gain=1.0, params=RIG,
                            p_sum=p_sum, seed=i)
        r = simulate(config, progress=False)
        analyses.append(friction_from_chirp(r["p_a_meas"], r["p_b_meas"], r["v_hat"],
                                            params=RIG))
    pooled = pooled_friction(analyses)
    assert pooled.viscous_extension_N_s_per_mm == pytest.approx(B, rel=0.10)
    assert pooled.viscous_retraction_N_s_per_mm == pytest.approx(B, rel=0.10)
    assert pooled.viscous_N_s_per_mm == pytest.approx(B, rel=0.05)


def test_friction_experiment_plans_dithered_sweeps_by_default() -> None:
    plan = plan_experiment("friction", duration=5.0)
    assert [r.config().law.p_sum for r in plan.runs] == list(
        dithered_pressure_sums(12.0, params=RigParams(), count=4))
    assert plan.runs[0].name == "friction" and plan.runs[0].bag == "bag_friction"
    assert len({r.options["seed"] for r in plan.runs}) == 4


def test_friction_experiment_with_one_pressure_sum_is_the_thesis_sweep() -> None:
    plan = plan_experiment("friction", duration=5.0, p_sums=(12.0,))
    assert [(r.name, r.bag) for r in plan.runs] == [("friction", "bag")]
