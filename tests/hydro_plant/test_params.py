"""Rig parameters: defaults, YAML round trip and validation messages."""

from __future__ import annotations

import pytest

from hydro_plant.errors import ConfigFileError, ParameterError
from hydro_plant.params import RigParams, load_params, params_from_dict, params_to_yaml, save_params


def test_default_areas_follow_the_diameters() -> None:
    p = RigParams()
    # Table 3-7: A_A 1963.5 mm^2, A_B 1001.4 mm^2, gamma 1.9608
    assert p.cylinder.area_a_mm2 == pytest.approx(1963.5, abs=0.05)
    assert p.cylinder.area_b_mm2 == pytest.approx(1001.4, abs=0.05)
    assert p.cylinder.gamma == pytest.approx(1.9608, abs=1e-4)


def test_volume_ratios_of_table_3_7() -> None:
    p = RigParams()
    assert p.pump_circuit.volume_a_mm3 / p.pump_circuit.volume_b_mm3 == pytest.approx(1.8731, abs=1e-4)
    assert p.valve_circuit.volume_a_mm3 / p.valve_circuit.volume_b_mm3 == pytest.approx(1.8724, abs=1e-4)


def test_speeds_in_rev_s_follow_the_rpm_keys() -> None:
    p = RigParams()
    # Table 3-2: 3900 rpm; drive 300 rpm/V; supply pumps 1000 rpm
    assert p.pump_circuit.max_speed_rev_s == 65.0
    assert p.pump_circuit.drive_command_rev_s_per_V == 5.0
    assert p.valve_circuit.supply_pump_speed_rev_s == pytest.approx(16.6667, abs=1e-4)
    changed = p.with_values({"pump_circuit": {"max_speed_rpm": 1200.0},
                             "valve_circuit": {"supply_pump_speed_rpm": 1500.0}})
    assert changed.pump_circuit.max_speed_rev_s == 20.0
    assert changed.valve_circuit.supply_pump_speed_rev_s == 25.0


def test_yaml_round_trip(tmp_path) -> None:
    changed = RigParams().with_values({"load": {"mass_kg": 20.0},
                                       "pump_circuit": {"internal_leakage_mm3_per_s_MPa": 800}})
    path = tmp_path / "rig.yaml"
    save_params(changed, path)
    assert load_params(path) == changed


@pytest.mark.parametrize("mode, absent", [("pump", "valve_circuit:"), ("valve", "pump_circuit:")])
def test_show_for_one_mode_leaves_out_the_other_circuit(mode: str, absent: str, tmp_path) -> None:
    text = params_to_yaml(mode=mode)
    assert absent not in text
    path = tmp_path / "p.yaml"
    path.write_text(text)
    assert load_params(path) == RigParams()  # still the accepted schema


def test_every_key_names_its_unit_in_a_comment() -> None:
    lines = [ln for ln in params_to_yaml().splitlines() if ln.startswith("  ")]
    assert lines and all("#" in ln for ln in lines)


def test_partial_file_changes_only_its_keys(tmp_path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("load:\n  viscous_friction_N_s_per_mm: 3.0\n")
    p = load_params(path)
    assert p.load.viscous_friction_N_s_per_mm == 3.0
    assert p.load.mass_kg == RigParams().load.mass_kg


@pytest.mark.parametrize("values, match", [
    ({"load": {"mass_kg": 0}}, r"load\.mass_kg = 0\.0 is out of range \(allowed: > 0\)"),
    ({"pump_circuit": {"volume_a_mm3": -5}}, r"pump_circuit\.volume_a_mm3 = -5\.0 is out of range \(allowed: > 0\)"),
    ({"cylinder": {"rod_diameter_mm": 50}}, r"rod_diameter_mm = 50.* smaller than .*piston"),
    ({"cylinder": {"stroke_mm": float("nan")}}, r"cylinder\.stroke_mm = nan is out of range"),
    ({"load": {"mass": 1}}, r"unknown key load\.mass \(allowed: mass_kg"),
    ({"valves": {}}, r"unknown section 'valves' \(allowed: cylinder"),
    ({"oil": {"bulk_modulus_MPa": "stiff"}}, r"oil\.bulk_modulus_MPa = 'stiff' is not a number"),
    ({"oil": {"bulk_modulus_MPa": True}}, r"is not a number"),
    ({"valve_circuit": {"volume_a_mm3": 90000}}, r"volume_a_mm3 = 90000.* no oil in chamber A"),
])
def test_invalid_values_are_refused_with_key_and_range(values, match) -> None:
    with pytest.raises(ParameterError, match=match):
        params_from_dict(values)


def test_file_that_is_not_yaml_is_refused(tmp_path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("load: [unclosed\n")
    with pytest.raises(ConfigFileError, match="not valid YAML"):
        load_params(path)


def test_missing_file_is_refused(tmp_path) -> None:
    with pytest.raises(ConfigFileError, match="cannot read parameter file"):
        load_params(tmp_path / "nope.yaml")
