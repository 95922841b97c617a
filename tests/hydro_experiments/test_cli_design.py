"""``hydro design`` and ``hydro params show`` as a user runs them."""

from __future__ import annotations

import json
import math

import pytest

from hydro_experiments.cli import main
from hydro_plant.params import RigParams, load_params


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_pump_design_json_is_one_object_with_the_documented_keys(capsys) -> None:
    code, out, _ = _run(capsys, "design", "--mode", "pump", "--bandwidth", "5", "--json")
    assert code == 0
    j = json.loads(out)  # exactly one JSON document (raises on trailing output)
    for key in ("mode", "A", "B", "open_loop", "omega_n", "zeta", "phi", "desired_poles",
                "closed_loop_poles", "K", "beta", "psi", "c_leak"):
        assert key in j, key
    assert set(j["open_loop"]) >= {"poles_3rd", "zeros_3rd", "poles_reduced"}
    assert j["K"] == pytest.approx([0.2404, -0.0601, 1.6191], abs=1.1e-4)
    assert sorted(p[0] for p in j["closed_loop_poles"]) == pytest.approx(
        sorted(p[0] for p in j["desired_poles"]), rel=1e-6)
    assert all(len(p) == 2 for p in j["open_loop"]["poles_3rd"])  # [re, im] pairs


def test_valve_design_json_has_both_directions(capsys) -> None:
    code, out, _ = _run(capsys, "design", "--mode", "valve", "--bandwidth", "5", "--json")
    assert code == 0
    j = json.loads(out)
    for key in ("K_ext", "K_ret", "A_ext", "B_ext", "A_ret", "B_ret", "linearised",
                "supply_pressure", "spool_position"):
        assert key in j, key
    assert j["supply_pressure"] == 8.3 and j["spool_position"] == 0.1
    assert j["K_ret"][0] > j["K_ext"][0]  # retraction has the smaller flow gain (K_u3 < K_u4)


def test_explicit_poles_are_used(capsys) -> None:
    code, out, _ = _run(capsys, "design", "--mode", "pump", "--bandwidth", "5",
                        "--poles", "-40,-500,-900", "--json")
    assert code == 0
    assert sorted(p[0] for p in json.loads(out)["closed_loop_poles"]) == pytest.approx(
        [-900, -500, -40], rel=1e-6)


def test_readable_table_names_the_gains(capsys) -> None:
    code, out, _ = _run(capsys, "design", "--mode", "valve", "--bandwidth", "2")
    assert code == 0
    assert "K_ext = [" in out and "K_ret = [" in out and "V/mm" in out


@pytest.mark.parametrize("argv, match", [
    (["design", "--mode", "pump", "--bandwidth", "5", "--poles", "1,-600,-700"],
     "negative real part"),
    (["design", "--mode", "pump", "--bandwidth", "-2"], "bandwidth"),
    (["design", "--mode", "valve", "--bandwidth", "5", "--supply-pressure", "0"],
     "supply_pressure"),
    (["design", "--mode", "pump", "--bandwidth", "5", "--poles", "a,b,c"], "--poles"),
])
def test_bad_input_gives_error_and_exit_2(capsys, argv, match) -> None:
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    assert err.startswith("error: ") and match in err


def test_params_show_prints_what_params_accepts(capsys, tmp_path) -> None:
    code, out, _ = _run(capsys, "params", "show", "--mode", "pump")
    assert code == 0
    path = tmp_path / "rig.yaml"
    path.write_text(out.replace("mass_kg: 12.3", "mass_kg: 20.0"))
    assert load_params(path).load.mass_kg == 20.0
    code, out2, _ = _run(capsys, "design", "--mode", "pump", "--bandwidth", "5",
                         "--params", str(path), "--json")
    assert code == 0
    assert json.loads(out2)["A"][1][1] == pytest.approx(-2.6 / 0.020)  # -b/m with the new mass
    assert math.isclose(RigParams().load.mass_kg, 12.3)
