"""``hydro experiment compare --plant-option``: the drive whose model an option changes
runs again on the optioned rig, reported next to the plain model (offline, simulate)."""

from __future__ import annotations

import pytest

from hydro_analysis.evaluate import RunResult, analyse_run, summarise
from hydro_analysis.report.html import _plant_options_section
from hydro_analysis.runspec import ExperimentError
from hydro_experiments.experiments import plan_experiment
from hydro_experiments.simulate import simulate
from hydro_plant.errors import ParameterError

LAG = "pump_circuit.motor_time_constant_s=0.02"  # a 20 ms servomotor speed lag (6.3)


@pytest.fixture(scope="module")
def results() -> list[RunResult]:
    plan = plan_experiment("compare", duration=10.0, step_duration=3.0, plant_options=(LAG,))
    return [analyse_run(spec, simulate(spec.config(), progress=False)) for spec in plan.runs]


def test_only_the_drive_the_option_changes_runs_twice(results) -> None:
    assert [r.spec.name for r in results] == [
        "pump_step", "pump_closedloop", "pump_options_step", "pump_options_closedloop",
        "valve_step", "valve_closedloop"]
    m = summarise("compare", results)
    assert set(m["plant_options"]) == {"pump"}
    assert m["plant_options"]["pump"]["options"] == {"pump_circuit.motor_time_constant_s": 0.02}


def test_the_plain_column_is_the_plain_pump_drive(results) -> None:
    m = summarise("compare", results)
    plain = m["plant_options"]["pump"]["plain"]
    assert plain["bandwidth_hz"] == m["pump"]["bandwidth_hz"]
    assert plain["phase_at_5hz_deg"] == m["pump"]["phase_at_5hz_deg"]
    assert plain["steady_state_error_m"] == m["pump"]["step"]["steady_state_error_m"]


def test_a_motor_lag_adds_phase_lag_at_5_hz(results) -> None:
    entry = summarise("compare", results)["plant_options"]["pump"]
    # a 20 ms first-order lag alone is atan(2 pi 5 0.02) = 32 deg at 5 Hz open loop
    assert entry["with_options"]["phase_at_5hz_deg"] < entry["plain"]["phase_at_5hz_deg"] - 5.0


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"kind": "compare", "plant_options": ("sensors.pressure_resolution_MPa=0.02",)},
     ParameterError, "cannot change"),
    ({"kind": "compare", "plant_options": ("load.no_such_key=1",)}, ParameterError,
     "unknown key"),
    ({"kind": "compare", "plant_options": ("pump_circuit.motor_time_constant_s=0",)},
     ExperimentError, "changes neither drive's model"),
    ({"kind": "step", "mode": "pump", "plant_options": (LAG,)}, ExperimentError,
     "for the compare experiment"),
])
def test_a_plant_option_that_does_not_fit_is_refused(kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        plan_experiment(**kwargs)


def test_the_report_shows_both_models(results) -> None:
    section = _plant_options_section(summarise("compare", results)["plant_options"])
    assert "pump_circuit.motor_time_constant_s = 0.02" in section
    assert section.count("<tr>") == 5  # header, bandwidth, magnitude, phase, error
    assert "phase at 5 Hz" in section
