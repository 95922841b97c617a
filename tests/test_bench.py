"""``hydro bench``: the JSON object and its per-sample section."""

from __future__ import annotations

import json

import pytest

from hydro_experiments.bench import KEYS, memory
from hydro_experiments.cli import main


def test_bench_json_has_every_key_and_measures_the_micro_costs(capsys) -> None:
    assert main(["bench", "--quick", "--only", "micro", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(KEYS) <= set(result)
    for key in ("plant_step_us", "kf_step_us", "ukf_step_us", "ukf_naive_step_us",
                "controller_step_us"):
        assert 0 < result[key] < 10_000, key
    assert result["ukf_naive_step_us"] > result["ukf_step_us"]  # batching pays
    assert result["lockstep_steps_per_s_pump"] is None  # not run: null, not made up
    assert result["detail"]["plant_step_us_valve_solve_ivp"] > result["plant_step_us"]


@pytest.mark.graph
def test_memory_section_samples_every_process_of_a_recorded_run(tmp_path, ros_domain) -> None:
    d = memory(duration=3.0, workdir=tmp_path, period_s=0.25)
    assert d["memory_run_ok"]
    processes = set(d["memory_rss_mib"])
    assert processes == {"composed_node", "recorder"}, processes
    for start, end in d["memory_rss_mib"].values():
        assert 10 < start < 2000 and 10 < end < 2000  # MiB: a Python process with rclpy
    assert d["memory_max_growth_mib"] == pytest.approx(max(d["memory_growth_mib"].values()),
                                                      abs=0.01)
    assert d["memory_bag_mib"] > 0.1  # 3 s of 1 kHz topics
