"""``hydro bag info`` and ``hydro bag reindex``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hydro_bag import BagWriter, jazzy_typestore
from hydro_experiments.cli import main

TS = jazzy_typestore()
FP = "sensor_msgs/msg/FluidPressure"
T0 = 1_700_000_000_000_000_000  # [ns]
PERIOD = 1_000_000  # [ns]


def _fp(k: int) -> bytes:
    ns = T0 + k * PERIOD
    t = TS.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    h = TS.types["std_msgs/msg/Header"](stamp=t, frame_id="a")
    return bytes(TS.serialize_cdr(TS.types[FP](header=h, fluid_pressure=1e5, variance=0.0),
                                  FP))


def _bag(path: Path, ks: np.ndarray, *, close: bool = True) -> None:
    w = BagWriter(path, flush_every=10)
    w.open()
    w.add_topic("/pressure_a", FP)
    for k in ks:
        w.write("/pressure_a", T0 + int(k) * PERIOD + 5, _fp(int(k)))
    if close:
        w.close()
    # else: abandoned like a killed recorder: the messages after the last flush (every
    # 10th message) are lost, no summary, no metadata.yaml


def test_info_prints_topics_and_counts(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    _bag(tmp_path / "b", np.arange(25))
    assert main(["bag", "info", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "/pressure_a" in out and FP in out
    assert "messages   25" in out
    assert "duration   0.024000000 s" in out


def test_info_json_is_one_object_with_stamp_check(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    _bag(tmp_path / "b", np.r_[0:10, 12:20])
    assert main(["bag", "info", str(tmp_path / "b"), "--json", "--stamps"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert j["message_count"] == 18
    assert j["topics"][0]["name"] == "/pressure_a"
    stamps = j["stamps"]["/pressure_a"]
    assert (stamps["missing"], stamps["gaps"]) == (2, [[T0 + 10 * PERIOD, 2]])


def test_info_stamps_line_reports_missing_samples(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    _bag(tmp_path / "b", np.r_[0:10, 13:20])
    assert main(["bag", "info", str(tmp_path / "b"), "--stamps"]) == 0
    assert "3 missing in 1 gap" in capsys.readouterr().out


def test_reindex_repairs_in_place(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _bag(tmp_path / "b", np.arange(35), close=False)
    assert main(["bag", "reindex", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "in place" in out and "recovered 30 messages" in out
    assert main(["bag", "info", str(tmp_path / "b"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["message_count"] == 30


def test_reindex_out_leaves_the_source(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    _bag(tmp_path / "b", np.arange(20), close=False)
    before = (tmp_path / "b" / "b.mcap").read_bytes()
    assert main(["bag", "reindex", str(tmp_path / "b"), "--out", str(tmp_path / "c"),
                 "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert (j["message_count"], j["in_place"], j["was_complete"]) == (20, False, False)
    assert (tmp_path / "b" / "b.mcap").read_bytes() == before
    assert not (tmp_path / "b" / "metadata.yaml").exists()
    assert (tmp_path / "c" / "metadata.yaml").exists()


@pytest.mark.parametrize("argv, text", [
    (["bag", "info", "{d}/missing"], "does not exist"),
    (["bag", "reindex", "{d}"], "not an MCAP bag: no .mcap file"),
    (["bag", "info", "{d}/killed"], "hydro bag reindex"),
])
def test_errors_exit_2_with_a_message(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      argv: list[str], text: str) -> None:
    _bag(tmp_path / "killed", np.arange(3), close=False)
    assert main([a.format(d=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and text in err


def test_reindex_of_a_file_that_is_not_mcap_exits_2(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]
                                                    ) -> None:
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "b.mcap").write_bytes(b"not an mcap file at all")
    assert main(["bag", "reindex", str(tmp_path / "b")]) == 2
    assert "MCAP magic" in capsys.readouterr().err
