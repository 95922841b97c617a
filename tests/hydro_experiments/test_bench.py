"""``hydro bench``: the JSON object and its per-sample section."""

from __future__ import annotations

import json
import math

import pytest

from hydro_experiments.bench import KEYS, cpu_jiffies, memory, steal_ratio
from hydro_experiments.cli import main
from hydro_experiments.commands.bench import table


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


def test_steal_is_the_8th_field_of_the_cpu_line_as_a_fraction_of_all_cpu_time(tmp_path) -> None:
    stat = tmp_path / "stat"
    #                user nice system idle iowait irq softirq steal guest guest_nice
    stat.write_text("cpu  100 0 50 800 10 0 5 35 7 0\ncpu0 1 2 3 4 5 6 7 8 9 0\n")
    before = cpu_jiffies(str(stat))
    assert before == (35, 1000)
    stat.write_text("cpu  200 0 100 1620 20 0 10 50 9 0\n")
    assert steal_ratio(before, cpu_jiffies(str(stat))) == pytest.approx(15 / 1000, rel=1e-12)


def test_steal_is_unknown_without_proc_stat(tmp_path) -> None:
    assert cpu_jiffies(str(tmp_path / "missing")) is None
    assert math.isnan(steal_ratio(None, (1, 2)))


def test_table_puts_each_realtime_run_next_to_its_cpu_time_and_steal() -> None:
    ways = ("", "_dds", "_separate", "_separate_single")
    names = [f"{m}{w}" for m in ("pump", "valve") for w in ways] + ["daq_pump", "daq_valve"]
    d = {f"realtime_{key}_{n}": 0.5 for n in names for key in (
        "latency_p50_us", "latency_p99_us", "latency_max_us", "missed_ratio",
        "max_consecutive_misses", "loop_cpu_fraction", "steal_ratio")}
    d["realtime_loop_cpu_fraction_pump"] = 0.125
    d["realtime_steal_ratio_pump"] = math.nan
    rows = table({"detail": d}).splitlines()
    fast_pump = next(r for r in rows if r.strip().startswith("pump, fast path"))
    assert "CPU 12.5 %" in fast_pump and "steal n/a" in fast_pump
    assert sum("daq-sim" in r for r in rows) == 2


def test_table_puts_the_lockstep_cpu_time_per_sample_under_the_throughput() -> None:
    ways = ("", "_dds", "_separate", "_separate_single")
    d = {f"lockstep_steps_per_s_{m}{w}": 1000.0 for m in ("pump", "valve") for w in ways}
    d.update({f"lockstep_recorded_steps_per_s_{m}": 900.0 for m in ("pump", "valve")})
    d.update({f"lockstep_cpu_us_per_sample_{m}{w}": 150.0 for m in ("pump", "valve")
              for w in ways})
    d["lockstep_cpu_us_per_sample_valve_dds"] = math.nan
    rows = table({"detail": d}).splitlines()
    cpu = rows.index(next(r for r in rows if r.strip().startswith("CPU time of the plant")))
    assert rows[cpu + 1].split() == ["pump", ":", "150.0", "|", "150.0", "|", "150.0", "|",
                                     "150.0"]
    assert "n/a" in rows[cpu + 2]
