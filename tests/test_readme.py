"""The README stays true to the code: its generated tables, topics and commands."""

from __future__ import annotations

import re
from pathlib import Path

from hydro_experiments.cli import COMMANDS
from hydro_experiments.node_docs import BEGIN, END, NODES, parameter_markdown
from hydro_msgs_py import interface as hi

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")


def test_parameter_tables_are_the_generated_ones() -> None:
    start, end = README.index(BEGIN), README.index(END) + len(END)
    assert README[start:end] == parameter_markdown(), (
        "README parameter tables are stale: paste the output of `hydro params nodes --markdown`")


def test_every_node_executable_is_listed() -> None:
    for exe in (*NODES, "daq_node"):
        assert f"`{exe}`" in README


def test_every_topic_is_in_the_topic_table() -> None:
    listed = set(re.findall(r"^\| `(/[a-z_/]+)` \|", README, flags=re.MULTILINE))
    for mode in ("pump", "valve"):
        assert set(hi.topics_for_mode(mode)) <= listed | {hi.DAQ_OUTPUTS}
    assert hi.DAQ_OUTPUTS in listed and hi.CLOCK in listed


def test_every_hydro_command_is_documented() -> None:
    for name in COMMANDS:
        assert re.search(rf"`hydro {name}\b", README), name


def test_no_placeholders_left() -> None:
    assert "@@" not in README
