"""``colcon build`` puts every executable where ``ros2 run`` looks for it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = {
    "hydro_plant": ["plant_node"],
    "hydro_estimator": ["estimator_node"],
    "hydro_controller": ["controller_node", "reference_node"],
    "hydro_daq": ["daq_node"],
    "hydro_bag": ["recorder_node", "player_node"],
    "hydro_experiments": ["composed_node", "hydro", "foxglove_node"],
}


@pytest.fixture(scope="module")
def install_dir(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("colcon")
    colcon = Path(sys.executable).with_name("colcon")
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    result = subprocess.run(
        [str(colcon), "--log-base", str(work / "log"), "build", "--base-paths", str(ROOT / "src"),
         "--build-base", str(work / "build"), "--install-base", str(work / "install")],
        cwd=work, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return work / "install"


@pytest.mark.parametrize("package, exe", [(p, e) for p, es in EXECUTABLES.items() for e in es])
def test_executable_is_under_lib_package(install_dir: Path, package: str, exe: str) -> None:
    path = install_dir / package / "lib" / package / exe
    assert path.is_file() and os.access(path, os.X_OK)


def test_packages_are_registered_in_the_ament_index(install_dir: Path) -> None:
    for package in [*EXECUTABLES, "hydro_msgs_py"]:
        marker = install_dir / package / "share" / "ament_index" / "resource_index" / "packages"
        assert (marker / package).is_file()
        assert (install_dir / package / "share" / package / "package.xml").is_file()


def test_installed_command_runs_from_the_install_space(install_dir: Path) -> None:
    exe = install_dir / "hydro_experiments" / "lib" / "hydro_experiments" / "hydro"
    script = f". '{install_dir}/setup.sh' && '{exe}' params show --mode pump"
    result = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60,
                            cwd=install_dir)
    assert result.returncode == 0, result.stderr
    assert "displacement_mm3_per_rev" in result.stdout


def test_foxglove_layout_is_installed_as_data(install_dir: Path) -> None:
    layout = install_dir / "hydro_experiments" / "share" / "hydro_experiments" / "foxglove"
    assert (layout / "hydro_layout.json").is_file()
