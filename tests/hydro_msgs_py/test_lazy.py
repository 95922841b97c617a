"""hydro_msgs_py.lazy: a package's names load their module on first use."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("package, name, heavy", [
    ("hydro_analysis", "bandwidth_hz", "scipy.signal"),
    ("hydro_estimator", "PumpKalmanFilter", "filterpy"),
])
def test_a_name_loads_its_module_only_when_used(package: str, name: str, heavy: str) -> None:
    code = (f"import sys, {package} as p\n"
            f"before = {heavy!r} in sys.modules\n"
            f"value = p.{name}\n"
            f"print(before, {heavy!r} in sys.modules, '{name}' in vars(p), '{name}' in dir(p))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "True", "True", "True"]


def test_an_unknown_name_is_an_attribute_error() -> None:
    import hydro_analysis

    with pytest.raises(AttributeError, match="'hydro_analysis' has no attribute 'no_such'"):
        hydro_analysis.no_such  # noqa: B018
