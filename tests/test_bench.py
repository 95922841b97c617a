"""``hydro bench``: the JSON object and its per-sample section."""

from __future__ import annotations

import json

from hydro_experiments.bench import KEYS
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
