"""Run progress in samples: a tqdm bar on a terminal, a start and an end line otherwise."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from hydro_experiments.launch import read_stats
from hydro_experiments.progress import SampleProgress, sample_progress, samples_of


@pytest.mark.parametrize("duration, samples", [(1.0, 1000), (0.0025, 2), (100.0, 100_000)])
def test_samples_of_a_duration(duration: float, samples: int) -> None:
    assert samples_of(duration) == samples


def test_not_a_terminal_writes_one_line_at_start_and_one_at_end() -> None:
    out = io.StringIO()  # isatty() is False
    with SampleProgress("launch", 2.0, stream=out) as bar:
        for n in (0, 500, 1500, 2000):
            bar.update(n)
        assert out.getvalue().splitlines() == ["launch: started, 2000 samples (2 s of "
                                               "sample time)"]
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[1].startswith("launch: ended, 2000 of 2000 samples in ")


def test_bar_counts_the_samples_and_never_goes_back() -> None:
    out = io.StringIO()
    bar = SampleProgress("run 1/1 step", 1.0, stream=out, bar=True)
    for n in (100, 400, 300, 1200):  # a stale read (300) and a count past the total
        bar.update(n)
    assert bar._bar is not None and bar._bar.n == 1000 and bar.samples == 1200
    bar.close()
    assert "run 1/1 step" in out.getvalue() and "1.00k/1.00k" in out.getvalue()


def test_disabled_progress_gives_no_callable() -> None:
    with sample_progress("launch", 1.0, enabled=False) as progress:
        assert progress is None


@pytest.mark.parametrize("text, expected", [
    ('{"samples": 12, "mode": "pump"}', {"samples": 12, "mode": "pump"}),
    ('{"samples": 1', {}),  # being written
    ("[1, 2]", {}),
])
def test_read_stats(tmp_path: Path, text: str, expected: dict) -> None:
    path = tmp_path / "stats.json"
    path.write_text(text, encoding="utf-8")
    assert read_stats(path) == expected
    assert read_stats(tmp_path / "missing.json") == {}


def test_stats_file_is_replaced_whole(tmp_path: Path) -> None:
    from hydro_msgs_py.node_support import write_stats_file  # rclpy: not a pure rule

    path = tmp_path / "stats.json"
    write_stats_file(str(path), {"samples": 1})
    write_stats_file(str(path), {"samples": 2})
    assert json.loads(path.read_text(encoding="utf-8")) == {"samples": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stats.json"]
