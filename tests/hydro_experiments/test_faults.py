"""The fault campaign, one test per scenario: the same functions ``hydro faults`` runs.

Each scenario starts its processes on this test's private domain (``ros_domain``; the
two-graph scenario leases a second one from :mod:`hydro_experiments.domains`), stops
every one of them by pid before it returns (also on failure), and judges observable
outcomes; the test fails with the scenario's observation and its failed checks. The
work directory (logs, parameters, bags) is the test's ``tmp_path``. The command itself
(``hydro faults --list/--only/--json``) is tested without running a graph.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hydro_experiments.faults import SCENARIOS, FaultsError, run_campaign, run_scenario


def _hydro(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hydro_experiments.cli", *args],
                          capture_output=True, text=True, timeout=60)


# serial: the scenarios judge the safety timing of whole graphs (20 ms watchdogs, probes
# that keep up with a lockstep run); beside the other worker's graphs, idle fresh clones
# had one of them fail in each of three runs (stale_stamps, estimator_killed), alone none
@pytest.mark.graph
@pytest.mark.serial
@pytest.mark.parametrize("name", [pytest.param(name, marks=[pytest.mark.realtime] * s.realtime)
                                  for name, s in SCENARIOS.items()])
def test_fault_scenario(tmp_path, ros_domain, name) -> None:
    result = run_scenario(name, workdir=tmp_path / name, domain=ros_domain)
    print(f"\n{name} ({result.seconds:.1f} s): {result.observed}")
    assert result.scenario == name and result.expected == SCENARIOS[name].expected
    failed = [text for text, ok in result.details["checks"] if not ok]
    assert result.passed, f"{result.observed}\nfailed checks: {failed}"
    assert result.details["checks"] and not failed


def test_the_campaign_lists_its_scenarios() -> None:
    done = _hydro("faults", "--list")
    assert done.returncode == 0, done.stderr
    listed = [line.split()[0] for line in done.stdout.splitlines() if not line.startswith(" ")]
    assert listed == list(SCENARIOS)
    for required in ("controller_killed", "estimator_killed", "daq_restarted", "nan_inf",
                     "stale_stamps", "command_flood", "wire_break", "over_pressure",
                     "reference_outside_stroke", "invalid_parameters", "cli_params_not_yaml",
                     "recorder_killed", "disk_full", "two_domains", "sensor_stuck",
                     "estimator_divergence", "daq_read_timeout", "daq_overrun", "second_controller",
                     "second_controller_realtime"):
        assert required in SCENARIOS


def test_an_unknown_scenario_is_an_error_with_the_allowed_names(tmp_path) -> None:
    done = _hydro("faults", "--only", "controller_killed,melted", "--workdir", str(tmp_path))
    assert done.returncode == 2
    assert done.stderr.startswith("error: --only: scenario(s) 'melted' do not exist (allowed: ")
    assert "controller_killed" in done.stderr
    assert list(tmp_path.iterdir()) == []  # nothing ran
    with pytest.raises(FaultsError, match="'melted' do not exist"):
        run_campaign(["melted"], workdir=tmp_path)


@pytest.mark.graph
def test_json_output_has_one_object_per_scenario_and_the_exit_status(tmp_path,
                                                                      ros_domain) -> None:
    # the quickest scenario that starts processes, through the command line
    done = _hydro("faults", "--only", "cli_params_not_yaml", "--json", "--workdir",
                  str(tmp_path))
    rows = json.loads(done.stdout)
    assert [r["scenario"] for r in rows] == ["cli_params_not_yaml"]
    assert set(rows[0]) >= {"scenario", "expected", "observed", "passed", "seconds", "details"}
    assert done.returncode == (0 if rows[0]["passed"] else 1)
    assert rows[0]["passed"], rows[0]["observed"]
    assert (tmp_path / "cli_params_not_yaml").is_dir()
