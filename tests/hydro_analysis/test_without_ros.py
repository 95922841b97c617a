"""Analysis needs no ROS: in an interpreter where rclpy and the ROS message packages
cannot be imported, every analysis and bag module imports, a simulated run becomes a
bag, and ``hydro analyze`` writes its metrics and report."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

BLOCKED = ("rclpy", "rosidl_runtime_py", "sensor_msgs", "rosgraph_msgs", "diagnostic_msgs",
           "builtin_interfaces")

BLOCKER = f'''
import sys

BLOCKED = {BLOCKED!r}


class _NoRos:
    """Refuse the ROS packages and their submodules."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{{name}} is blocked: this interpreter has no ROS")
        return None


sys.meta_path.insert(0, _NoRos())
'''

SCRIPT = textwrap.dedent('''
    import importlib
    import json
    import pkgutil
    import sys

    import hydro_analysis
    import hydro_bag

    try:
        import rclpy  # noqa: F401
    except ImportError:
        blocked = True
    else:
        blocked = False
    imported = []
    for package in (hydro_analysis, hydro_bag):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if info.name.endswith("_node"):  # the recorder and player nodes use rclpy
                continue
            importlib.import_module(info.name)
            imported.append(info.name)

    from hydro_analysis.runconfig import run_config
    from hydro_bag import write_records_bag
    from hydro_experiments.cli import main
    from hydro_experiments.simulate import simulate

    out = sys.argv[1]
    records = simulate(run_config(mode="pump", reference="step", duration=2.0, bandwidth=2.0,
                                  seed=1), progress=False)
    write_records_bag(records, out + "/bag")
    code = main(["analyze", out + "/bag", "--out", out + "/analysis"])
    ros = sorted(m for m in sys.modules if m.split(".")[0] in {blocked!r})
    print(json.dumps({{"blocked": blocked, "imported": imported, "code": code, "ros": ros}}))
''')


@pytest.fixture
def no_ros_env(tmp_path: Path) -> dict[str, str]:
    """The environment of an interpreter in which the ROS packages do not import."""
    site = tmp_path / "no_ros"
    site.mkdir()
    (site / "sitecustomize.py").write_text(BLOCKER, encoding="utf-8")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    return env


@pytest.mark.slow
def test_hydro_analyze_runs_in_an_interpreter_without_ros(tmp_path: Path,
                                                          no_ros_env: dict[str, str]) -> None:
    script = SCRIPT.format(blocked=BLOCKED)
    proc = subprocess.run([sys.executable, "-c", script, str(tmp_path)], env=no_ros_env,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["blocked"], "the blocker did not stop `import rclpy`"
    assert "hydro_analysis.evaluate" in result["imported"]
    assert "hydro_analysis.report.html" in result["imported"]
    assert "hydro_bag.from_records" in result["imported"]
    assert result["ros"] == []
    assert result["code"] == 0, proc.stderr[-3000:]
    metrics = json.loads((tmp_path / "analysis" / "metrics.json").read_text(encoding="utf-8"))
    run = metrics["runs"]["step"]
    assert metrics["experiment"] == "step"
    assert run["run"]["source"] == "sim" and run["run"]["mode"] == "pump"
    assert run["energy"]["signals"] == "truth"
    # a 2 Hz design: the time constant 1/(2 pi 2 Hz) = 80 ms, within the thesis' spread
    assert 0.04 < metrics["time_constant_s"] < 0.16
    assert run["data_quality"]["dropped_samples"] == 0
    html = (tmp_path / "analysis" / "report.html").read_text(encoding="utf-8")
    assert html.lstrip().lower().startswith("<!doctype html")
    assert "step" in html and all(name in html for name in metrics["figures"])
    assert "Cf. thesis Figure 5-9/5-10." in html  # the pump drive's, from captions.yaml
