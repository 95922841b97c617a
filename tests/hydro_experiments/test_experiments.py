"""``hydro experiment`` and ``hydro analyze`` end to end on the node graph (short signals).

Every experiment kind runs once per module (lockstep clock, a test-private ROS domain;
``launch`` stops every process it starts), then several tests look at its directory.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator
from pathlib import Path

import matplotlib.image
import pytest
from numpy.testing import assert_allclose

from hydro_analysis.records import records_from_bag
from hydro_analysis.report.figures import DPI
from hydro_experiments.cli import main

pytestmark = pytest.mark.graph

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURE_WIDTHS = {round(w * DPI) for w in (10.0, 11.0, 11.5)}  # [px]: the figure sizes used


@pytest.fixture(scope="module")
def graph_env() -> Iterator[int]:
    """The module's graphs run in the test run's own ROS domain (tests/conftest.py takes
    one for the whole run and sets ROS_DOMAIN_ID); discovery stays on this host."""
    domain = int(os.environ["ROS_DOMAIN_ID"])
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(domain))
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield domain


def _params(path: Path, values: dict) -> str:
    import yaml

    path.write_text(yaml.safe_dump(values), encoding="utf-8")
    return str(path)


def _experiment(root: Path, *argv: str) -> Path:
    out = root / "out"
    code = main(["experiment", *argv, "--out", str(out)])
    assert code == 0
    return out


def _metrics(directory: Path) -> dict:
    return json.loads((directory / "metrics.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def step_dir(graph_env, tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("step"), "step", "--mode", "pump",
                       "--duration", "2.5")


@pytest.fixture(scope="module")
def closedloop_dir(graph_env, tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("closedloop"), "closedloop", "--mode", "valve",
                       "--duration", "5")


@pytest.fixture(scope="module")
def openloop_dir(graph_env, tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("openloop"), "openloop", "--mode", "pump",
                       "--duration", "5")


LEAKAGE = {"internal_leakage_mm3_per_s_MPa": 700.0, "external_leakage_a_mm3_per_s_MPa": 250.0,
           "external_leakage_b_mm3_per_s_MPa": 250.0}


@pytest.fixture(scope="module")
def leakage_dir(graph_env, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("leakage")
    # two points only: with the 0.4 MPa transducers their pressure means are rounded
    # the same way and bias C_i by 7 %; the card's 0.02 MPa does not (the default three
    # points at 0.4 MPa are checked offline, tests/test_experiments_analysis.py)
    params = _params(root / "rig.yaml", {"pump_circuit": LEAKAGE,
                                         "sensors": {"pressure_resolution_MPa": 0.02}})
    return _experiment(root, "leakage", "--params", params, "--p-sums", "8,16",
                       "--duration", "2.5")


FRICTION = {"load": {"viscous_friction_N_s_per_mm": 4.0, "coulomb_friction_N": 40.0},
            "sensors": {"pressure_resolution_MPa": 0.02}}  # the card's resolution


@pytest.fixture(scope="module")
def friction_dir(graph_env, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("friction")
    return _experiment(root, "friction", "--params", _params(root / "rig.yaml", FRICTION),
                       "--duration", "8")


@pytest.fixture(scope="module")
def identify_dir(graph_env, tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("identify"), "identify", "--mode", "valve",
                       "--duration", "3")


WORN_PUMP = "2:pump_circuit.internal_leakage_mm3_per_s_MPa=2194"  # C_i doubled at 2 s


@pytest.fixture(scope="module")
def identify_change_dir(graph_env, tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("identify_change"), "identify", "--mode",
                       "pump", "--duration", "4", "--change", WORN_PUMP)


@pytest.fixture(scope="module")
def compare_dir(graph_env, tmp_path_factory) -> Path:
    return _experiment(tmp_path_factory.mktemp("compare"), "compare", "--duration", "5",
                       "--step-duration", "2")


EXPERIMENT_DIRS = ["step_dir", "closedloop_dir", "openloop_dir", "leakage_dir",
                   "friction_dir", "compare_dir", "identify_dir"]


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path.name
    width, height = struct.unpack(">II", data[16:24])  # IHDR
    return width, height


@pytest.mark.parametrize("fixture", EXPERIMENT_DIRS)
def test_every_figure_is_a_real_png_image(fixture, request) -> None:
    directory = request.getfixturevalue(fixture)
    names = _metrics(directory)["figures"]
    assert names
    for name in names:
        path = directory / name
        assert path.stat().st_size > 15_000, name  # a drawn figure, not an empty canvas
        width, height = _png_size(path)
        image = matplotlib.image.imread(path)
        assert image.shape[:2] == (height, width), name
        assert width in FIGURE_WIDTHS and height >= 400, (name, width, height)
        assert image.std() > 0.05, name  # not a blank image


@pytest.mark.parametrize("fixture", EXPERIMENT_DIRS)
def test_report_links_every_figure_and_names_the_thesis(fixture, request) -> None:
    directory = request.getfixturevalue(fixture)
    page = (directory / "report.html").read_text(encoding="utf-8")
    for name in _metrics(directory)["figures"]:
        assert f'src="{name}"' in page
    assert "thesis" in page and "Data quality" in page and "<style>" in page


@pytest.mark.parametrize("fixture, keys", [
    ("step_dir", {"time_constant_s", "design_time_constant_s", "overshoot_pct",
                  "steady_state_error_m", "energy"}),
    ("closedloop_dir", {"bandwidth_hz", "bandwidth_h1_hz", "model_bandwidth_hz",
                        "design_bandwidth_hz", "filter_error_rms_m", "energy"}),
    ("openloop_dir", {"low_frequency_slope_db_per_decade", "model_error_db_rms"}),
    ("leakage_dir", {"c_i", "c_e", "methods", "points", "parameters"}),
    ("friction_dir", {"b", "coulomb_extension_N", "coulomb_retraction_N", "binned"}),
    ("compare_dir", {"pump", "valve", "cp_valve_limit", "valve_to_pump_energy_ratio"}),
    ("identify_dir", {"identified", "identifier", "energy"}),
])
def test_metrics_have_the_documented_keys(fixture, keys, request) -> None:
    m = _metrics(request.getfixturevalue(fixture))
    assert keys <= set(m)
    assert {"experiment", "settings", "runs", "figures"} <= set(m)
    for run in m["runs"].values():
        assert {"run", "data_quality", "energy"} <= set(run)
        assert run["data_quality"]["dropped_samples"] is not None  # stamp reports were read


def test_bags_are_named_after_the_runs(compare_dir, leakage_dir, step_dir) -> None:
    assert (step_dir / "bag" / "metadata.yaml").is_file()
    for run in ("pump_step", "pump_closedloop", "valve_step", "valve_closedloop"):
        assert (compare_dir / f"bag_{run}" / "metadata.yaml").is_file()
    assert sorted(p.name for p in leakage_dir.glob("bag_*")) == ["bag_p16MPa", "bag_p8MPa"]


def test_step_time_constant_matches_the_design(step_dir) -> None:
    m = _metrics(step_dir)
    assert_allclose(m["time_constant_s"], m["design_time_constant_s"], rtol=0.1)


def test_closed_loop_bandwidth_of_the_valve_drive_is_near_the_design(closedloop_dir) -> None:
    m = _metrics(closedloop_dir)
    assert_allclose(m["bandwidth_hz"], 5.0, rtol=0.15)


def test_open_loop_position_integrates_the_drive_voltage(openloop_dir) -> None:
    m = _metrics(openloop_dir)
    assert_allclose(m["low_frequency_slope_db_per_decade"], -20.0, atol=2.0)


def test_leakage_experiment_recovers_the_rig_file_s_coefficients(leakage_dir) -> None:
    m = _metrics(leakage_dir)
    assert_allclose(m["c_i"], LEAKAGE["internal_leakage_mm3_per_s_MPa"], rtol=0.03)
    assert_allclose(m["c_e"], LEAKAGE["external_leakage_a_mm3_per_s_MPa"], rtol=0.06)


def test_friction_experiment_recovers_the_rig_file_s_friction(friction_dir) -> None:
    m = _metrics(friction_dir)
    truth = m["runs"]["friction"]["friction"]["by_signal"]["truth"]
    assert_allclose(truth["b"], 4.0, rtol=0.02)  # the method, on the true pressures
    assert_allclose(m["b"], 4.0, rtol=0.15)  # measured pressures, an 8 s sweep
    assert m["coulomb_extension_N"] > 10 and m["coulomb_retraction_N"] < -10
    assert m["pressure_resolution_MPa"] == 0.02
    # four sweeps at dithered pressure sums, pooled for the per-direction slopes
    assert len(m["pooled"]["runs"]) == 4 and m["pooled"]["runs"][0] == "friction"
    assert_allclose([m["b_extension"], m["b_retraction"]], 4.0, rtol=0.10)


def test_identify_experiment_reports_every_valve_parameter(identify_dir) -> None:
    m = _metrics(identify_dir)["identified"]
    assert set(m) == {"b", "bulk_modulus", "k_v"}
    for entry in m.values():
        assert {"final", "std", "truth", "converged_s"} <= set(entry)
        assert entry["std"] > 0 and entry["truth"] > 0


def test_identify_change_runs_the_plant_node_on_the_changed_rig(identify_change_dir) -> None:
    c_i = _metrics(identify_change_dir)["identified"]["c_i"]
    assert c_i["truth"] == 2194.0
    assert {k: c_i["change"][k] for k in ("time_s", "truth_before", "truth_after")} == {
        "time_s": 2.0, "truth_before": 1097.0, "truth_after": 2194.0}
    assert {"detected_s", "final", "converged_s"} <= set(c_i["change"])
    # the plant node switched: doubled internal leakage drops the pressure sum (12 MPa)
    r = records_from_bag(identify_change_dir / "bag")
    p_sum = (r["p_a"] + r["p_b"]) * 1e-6  # [MPa]
    t = r["t"] - r["t"][0]
    assert p_sum[(t > 1.0) & (t < 2.0)].mean() > 11.0
    assert p_sum[(t > 3.0) & (t < 4.0)].mean() < 9.0


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_compare_bandwidths_are_near_the_design(compare_dir, mode) -> None:
    assert_allclose(_metrics(compare_dir)[mode]["bandwidth_hz"], 5.0, rtol=0.15)


def test_compare_valve_drive_takes_more_energy_than_the_pump_drive(compare_dir) -> None:
    m = _metrics(compare_dir)
    assert m["valve"]["energy"]["input_j"] > 10 * m["pump"]["energy"]["input_j"] > 0
    assert m["cp_valve_limit"]["max_efficiency"] == pytest.approx(0.385, abs=5e-4)


def test_analyze_on_the_experiment_s_bag_gives_its_metrics(step_dir, tmp_path) -> None:
    assert main(["analyze", str(step_dir / "bag"), "--out", str(tmp_path / "a")]) == 0
    assert _metrics(tmp_path / "a") == _metrics(step_dir)


def test_analyze_on_a_compare_directory_gives_its_metrics(compare_dir, tmp_path) -> None:
    assert main(["analyze", str(compare_dir), "--out", str(tmp_path / "a")]) == 0
    assert _metrics(tmp_path / "a") == _metrics(compare_dir)


def test_analyze_infers_a_foreign_bag(step_dir, tmp_path) -> None:
    import shutil

    shutil.copytree(step_dir / "bag", tmp_path / "rig_bag")  # no run.json beside it
    assert main(["analyze", str(tmp_path / "rig_bag"), "--out", str(tmp_path / "a")]) == 0
    m = _metrics(tmp_path / "a")
    run = m["runs"]["step"]
    assert m["experiment"] == "step" and "kind" in run["run"]["inferred"]
    assert run["step"]["design_bandwidth_hz"] == 2.0  # from the recorded gains
    assert_allclose(m["time_constant_s"], _metrics(step_dir)["time_constant_s"], rtol=0.02)


def test_an_experiment_replaces_a_previous_one_in_its_directory(step_dir, graph_env,
                                                                tmp_path) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(step_dir, out)  # a previous experiment's results
    assert main(["experiment", "step", "--mode", "valve", "--duration", "1.2",
                 "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("bag*")) == ["bag"]
    assert _metrics(out)["settings"]["mode"] == "valve"
    assert os.path.isfile(out / "metrics.json")


def test_an_experiment_refuses_a_directory_with_foreign_bags(graph_env, tmp_path) -> None:
    (tmp_path / "bag").mkdir()
    assert main(["experiment", "step", "--mode", "pump", "--duration", "1",
                 "--out", str(tmp_path)]) == 2
