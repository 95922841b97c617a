"""Rig parameter changes during a run (hydro_plant.changes): parsed and validated once,
applied by the plant at the first sample at or after their time."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from hydro_plant.changes import params_at, parse_change, parse_changes
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant

WORN = "0.05:pump_circuit.internal_leakage_mm3_per_s_MPa=2194"
COMMAND = np.array([0.3, 0.2])  # [rev/s]


def test_a_change_is_read_with_its_time_key_and_value() -> None:
    c = parse_change(WORN)
    assert (c.time, c.section, c.key, c.value) == (0.05, "pump_circuit",
                                                  "internal_leakage_mm3_per_s_MPa", 2194.0)
    assert parse_change(c.text()) == c
    assert c.step(1e-3) == 50


@pytest.mark.parametrize(("text", "match"), [
    ("pump_circuit.internal_leakage_mm3_per_s_MPa=2194", "T:SECTION.KEY=VALUE"),
    ("-1:pump_circuit.internal_leakage_mm3_per_s_MPa=2194", "out of range"),
    ("x:pump_circuit.internal_leakage_mm3_per_s_MPa=2194", "must be numbers"),
    ("1:sensors.pressure_resolution_MPa=0.02", "cannot change during a run"),
    ("1:pump_circuit.no_such_key=1", "unknown key"),
    ("1:pump_circuit.internal_leakage_mm3_per_s_MPa=-5", "out of range"),
])
def test_a_bad_change_is_refused(text: str, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        parse_change(text)


def test_changes_are_sorted_and_apply_from_their_time() -> None:
    changes = parse_changes(["2:load.viscous_friction_N_s_per_mm=4", WORN])
    assert [c.time for c in changes] == [0.05, 2.0]
    assert params_at(RigParams(), changes, 1.0).load == RigParams().load
    assert params_at(RigParams(), changes, 2.0).load.viscous_friction_N_s_per_mm == 4.0


def _run(plant: Plant, steps: int) -> np.ndarray:
    out = []
    for _ in range(steps):
        plant.step(COMMAND)
        out.append(plant.state.copy())
    return np.array(out)


def test_the_plant_runs_on_the_new_parameters_from_the_change_on() -> None:
    changed = Plant(RigParams(), "pump", changes=parse_changes([WORN]))
    plain = Plant(RigParams(), "pump")
    before = _run(changed, 50)
    assert_array_equal(before, _run(plain, 50))  # samples 1..50: the old rig
    worn = Plant(RigParams().with_values(
        {"pump_circuit": {"internal_leakage_mm3_per_s_MPa": 2194.0}}), "pump")
    worn.set_state(changed.state)
    after = _run(changed, 20)
    assert_array_equal(after, _run(worn, 20))  # from sample 50 on: the worn pump's
    assert not np.array_equal(after, _run(plain, 20))
