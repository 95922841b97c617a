"""The identify analysis of a rig that changes during the run: the truth as a step,
how long the estimate took to move half way (detected_s), what it settled at."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_analysis.evaluate import _change_entries, detected_time
from hydro_analysis.runspec import ExperimentError
from hydro_estimator.identify import truth_history
from hydro_experiments.experiments import plan_experiment
from hydro_plant.changes import parse_changes
from hydro_plant.params import RigParams

T = np.arange(2000) * 0.01  # [s]
CHANGES = parse_changes(["8:pump_circuit.internal_leakage_mm3_per_s_MPa=2194"])


def test_the_truth_steps_at_the_change() -> None:
    truth = truth_history(RigParams(), "pump", CHANGES, T)
    assert_allclose(truth[T < 8, 0], 1097.0, rtol=0)
    assert_allclose(truth[T >= 8, 0], 2194.0, rtol=0)
    assert_allclose(truth[:, 1:], np.tile(truth[0, 1:], (T.size, 1)), rtol=0)  # c_e, b, E stay


@pytest.mark.parametrize(("after", "expected"), [(2194.0, 3.0), (0.0, 3.0)])
def test_detection_is_the_time_to_move_half_way(after: float, expected: float) -> None:
    # the estimate ramps linearly from 1097 to `after` over 6 s from the change
    estimate = np.where(T < 8, 1097.0, 1097.0 + (after - 1097.0) * np.clip((T - 8) / 6, 0, 1))
    assert detected_time(T, estimate, 8.0, after) == pytest.approx(expected, abs=0.011)


def test_an_estimate_that_does_not_move_is_not_detected() -> None:
    assert detected_time(T, np.full(T.size, 1097.0), 8.0, 2194.0) is None


def test_only_the_changed_parameter_gets_a_change_entry() -> None:
    truth = truth_history(RigParams(), "pump", CHANGES, T)
    values = truth.copy()
    values[:, 0] = np.where(T < 9, 1097.0, 2150.0)  # moves (almost) all the way at 9 s
    entries = _change_entries(T, values, truth, CHANGES, ("c_i", "c_e", "b", "bulk_modulus"))
    assert set(entries) == {"c_i"}
    c = entries["c_i"]
    assert (c["truth_before"], c["truth_after"], c["final"]) == (1097.0, 2194.0, 2150.0)
    assert c["detected_s"] == pytest.approx(1.0, abs=0.011)
    assert c["converged_s"] == pytest.approx(1.0, abs=0.011)
    assert c["keys"] == ["pump_circuit.internal_leakage_mm3_per_s_MPa"]


def test_the_identify_plan_carries_its_excitation_and_changes() -> None:
    plan = plan_experiment("identify", mode="pump", excitation="step_chirp",
                           changes=(CHANGES[0].text(),))
    config = plan.runs[0].config()
    assert config.reference.kind == "step_chirp"
    assert config.changes == CHANGES


def test_the_pump_identify_square_wave_is_20_mm_and_the_valve_s_the_thesis_10() -> None:
    # E learns from the pressure ringing of the steps (docs/experiments.md, The excitation)
    amplitude = {mode: plan_experiment("identify", mode=mode).runs[0].config().reference
                 .amplitude for mode in ("pump", "valve")}
    assert amplitude == {"pump": pytest.approx(20.0), "valve": pytest.approx(10.0)}  # [mm]
    given = plan_experiment("identify", mode="pump", amplitude=0.01).runs[0].config()
    assert given.reference.amplitude == pytest.approx(10.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"kind": "identify", "mode": "pump", "excitation": "sine"}, "excitation"),
    ({"kind": "step", "mode": "pump", "changes": (CHANGES[0].text(),)}, "identify experiment"),
])
def test_an_identify_option_that_does_not_fit_is_refused(kwargs, match) -> None:
    with pytest.raises(ExperimentError, match=match):
        plan_experiment(**kwargs)
