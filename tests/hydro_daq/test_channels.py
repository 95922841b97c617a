"""Channel maps: the Appendix D defaults and the validation of a map."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

import hydro_daq
from hydro_daq.calibration import load_calibration
from hydro_daq.channels import channel_map_from_dict, default_channel_map, load_channel_map
from hydro_daq.errors import ChannelMapError

CONFIG = Path(hydro_daq.__file__).parent / "config"


def _data(circuit: str) -> dict:
    return yaml.safe_load((CONFIG / f"{circuit}_channels.yaml").read_text(encoding="utf-8"))


# Appendix D, as published (ACHn -> Dev1/ain, DACnOUT -> Dev1/aon).
@pytest.mark.parametrize(("circuit", "signal", "channel"), [
    ("pump", "pressure_a", "Dev1/ai1"),
    ("pump", "pressure_b", "Dev1/ai2"),
    ("pump", "pressure_s", "Dev1/ai3"),
    ("pump", "pump1_speed", "Dev1/ai4"),
    ("pump", "pump2_speed", "Dev1/ai5"),
    ("pump", "position", "Dev1/ai15"),
    ("pump", "pump1_speed_command", "Dev1/ao0"),
    ("pump", "pump2_speed_command", "Dev1/ao1"),
    ("valve", "pressure_a", "Dev1/ai1"),
    ("valve", "spool_position", "Dev1/ai6"),
    ("valve", "position", "Dev1/ai15"),
    ("valve", "spool_command", "Dev1/ao0"),
    ("valve", "supply_speed_command", "Dev1/ao1"),
])
def test_default_maps_follow_appendix_d(circuit: str, signal: str, channel: str) -> None:
    cmap = default_channel_map(circuit)
    names = {c.name: c.channel for c in (*cmap.inputs, *cmap.outputs)}
    assert names[signal] == channel


@pytest.mark.parametrize("circuit", ["pump", "valve"])
def test_default_maps_are_single_ended_over_plus_minus_10_volts(circuit: str) -> None:
    cmap = default_channel_map(circuit)
    assert {c.terminal for c in cmap.inputs} == {"RSE"}
    assert {c.range_V for c in (*cmap.inputs, *cmap.outputs)} == {(-10.0, 10.0)}
    assert cmap.safe_volts == dict.fromkeys(cmap.output_names, 0.0)
    assert cmap.timing.sample_rate_Hz == 1000.0 and cmap.timing.period_ns == 1_000_000


def test_valve_map_enables_are_chosen_free_lines() -> None:
    cmap = default_channel_map("valve")
    lines = {d.name: d.line for d in cmap.digital}
    assert lines == {"drive_enable": "Dev1/port0/line0", "valve_enable": "Dev1/port0/line1",
                     "heartbeat": "Dev1/port0/line2"}
    assert [d.name for d in cmap.enable_lines] == ["drive_enable", "valve_enable"]
    assert all(d.active_low and d.disabled_level is True for d in cmap.enable_lines)


@pytest.mark.parametrize("circuit", ["pump", "valve"])
def test_every_analog_channel_of_the_defaults_is_calibrated(circuit: str) -> None:
    cmap = default_channel_map(circuit)
    load_calibration().require((*cmap.input_names, *cmap.output_names))


def test_load_channel_map_reads_a_file(tmp_path: Path) -> None:
    path = tmp_path / "rig.yaml"
    path.write_text((CONFIG / "pump_channels.yaml").read_text(encoding="utf-8"),
                    encoding="utf-8")
    assert load_channel_map(path).input_names == default_channel_map("pump").input_names


def _edited(circuit: str, section: str, name: str, **changes: object) -> dict:
    data = copy.deepcopy(_data(circuit))
    data[section].setdefault(name, {}).update(changes)
    return data


@pytest.mark.parametrize(("data", "match"), [
    (_edited("pump", "inputs", "position", terminal="DIFF"),
     r"inputs\.position\.terminal = 'DIFF' is not allowed .*only ai0-ai7 can be differential"),
    (_edited("pump", "inputs", "pressure_s", channel="Dev1/ai7", terminal="DIFF"),
     r"differential on ai7 needs Dev1/ai15 as its negative input, but position uses it"),
    (_edited("pump", "outputs", "pump2_speed_command", channel="Dev1/ao2"),
     r"outputs\.pump2_speed_command\.channel = 'Dev1/ao2' .*the card has 2 analog outputs"),
    (_edited("pump", "inputs", "pressure_b", channel="Dev1/ai1"),
     r"inputs\.pressure_b: channel 'Dev1/ai1' is already used by pressure_a"),
    (_edited("pump", "inputs", "pressure_b", channel="Dev2/ai9"),
     r"inputs\.pressure_b\.channel = 'Dev2/ai9' is not allowed"),
    (_edited("pump", "inputs", "pressure_b", gain=2.0), r"unknown key .*inputs\.pressure_b\.gain"),
    (_edited("pump", "inputs", "flow_a", channel="Dev1/ai9"), r"unknown signal inputs\.flow_a"),
    (_edited("pump", "inputs", "position", range_V=[0.0, 12.0]),
     r"inputs\.position\.range_V = \[0.0, 12.0\] is not allowed .*within the card range"),
    (_edited("pump", "outputs", "pump1_speed_command", safe_V=11.0),
     r"outputs\.pump1_speed_command\.safe_V = 11.0 is not allowed"),
    (_edited("pump", "digital", "drive_enable", line="Dev1/port5/line0"),
     r"digital\.drive_enable\.line = 'Dev1/port5/line0' is not allowed"),
    ({**_data("pump"), "watchdog": {"device_timer": False, "heartbeat": None}},
     r"leave the outputs without a hardware watchdog"),
    ({**_data("pump"), "colour": "red"}, r"unknown key .*colour"),
    ({**_data("pump"), "timing": {"read_timeout_s": 0.0005}},
     r"timing\.read_timeout_s = 0\.0005 is not allowed .*one sample period"),
])
def test_invalid_maps_are_refused_with_the_key(data: dict, match: str) -> None:
    with pytest.raises(ChannelMapError, match=match):
        channel_map_from_dict(data, source="rig.yaml")


def test_a_required_signal_cannot_be_left_out() -> None:
    data = copy.deepcopy(_data("valve"))
    del data["digital"]["valve_enable"]
    with pytest.raises(ChannelMapError, match="the valve circuit needs signal 'valve_enable'"):
        channel_map_from_dict(data)


def test_differential_with_a_free_partner_is_accepted() -> None:
    data = _edited("pump", "inputs", "pressure_b", terminal="DIFF")
    assert channel_map_from_dict(data).input("pressure_b").terminal == "DIFF"
