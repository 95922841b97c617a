"""The host's steal time from /proc/stat (plain Python: no rclpy)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hydro_experiments.steal import StealMeter, cpu_jiffies, steal_fraction

STAT = ("cpu  100 5 50 800 10 2 3 30 0 0\n"
        "cpu0 50 2 25 400 5 1 2 15 0 0\n"
        "intr 12345\n")


def test_steal_is_the_8th_field_of_the_cpu_line_and_elapsed_the_first_eight() -> None:
    assert cpu_jiffies(STAT) == (30, 100 + 5 + 50 + 800 + 10 + 2 + 3 + 30)


def test_a_kernel_without_the_field_or_a_missing_line_reads_zero() -> None:
    assert cpu_jiffies("cpu  100 5 50 800\n") == (0, 955)
    assert cpu_jiffies("intr 1\n") == (0, 0)


@pytest.mark.parametrize(("before", "after", "expected"), [
    ((30, 1000), (80, 2000), 0.05), ((30, 1000), (30, 1000), None)])
def test_the_fraction_is_of_the_elapsed_jiffies(before, after, expected) -> None:
    assert steal_fraction(before, after) == (pytest.approx(expected) if expected else None)


def test_the_meter_reads_this_host() -> None:
    reading = StealMeter().read()
    assert set(reading) == {"host_steal_fraction", "host_steal_jiffies",
                            "host_elapsed_jiffies"}
    assert reading["host_steal_jiffies"] >= 0 and reading["host_elapsed_jiffies"] >= 0


def test_it_imports_without_rclpy() -> None:
    code = ("import sys, hydro_experiments.steal; "
            "sys.exit(1 if 'rclpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
