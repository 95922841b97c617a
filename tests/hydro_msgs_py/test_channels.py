"""The record channel table: plain Python, consistent with the graph's topics."""

from __future__ import annotations

import pytest

from hydro_msgs_py import channels as ch
from hydro_msgs_py import topics as tp
from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.units import AMBIENT_PA


@pytest.mark.parametrize("channel", ch.CHANNELS, ids=lambda c: f"{c.name}-{c.drives[0]}")
def test_every_channel_s_topic_is_a_graph_topic_of_its_drives(channel: ch.Channel) -> None:
    assert channel.topic in tp.TOPIC_TYPES
    for mode in channel.drives:
        assert channel.topic in tp.topics_for_mode(mode, truth=channel.truth)


@pytest.mark.parametrize("mode", ch.DRIVES)
def test_a_drive_s_channel_names_are_unique(mode: str) -> None:
    names = ch.channel_names(mode)
    assert len(names) == len(set(names))


@pytest.mark.parametrize("mode", ch.DRIVES)
def test_a_rig_s_channels_are_the_simulation_s_without_the_truth(mode: str) -> None:
    sim, rig = set(ch.channel_names(mode)), set(ch.channel_names(mode, truth=False))
    truth = {c.name for c in ch.channels_for(mode) if c.truth}
    assert rig == sim - truth
    assert truth and all(c.topic == tp.SIM_STATE for c in ch.channels_for(mode) if c.truth)


def test_absolute_pressures_carry_the_ambient_offset_and_nothing_else_does() -> None:
    for c in ch.CHANNELS:
        fluid = tp.TOPIC_TYPES[c.topic] == "sensor_msgs/msg/FluidPressure"
        assert c.offset == (AMBIENT_PA if fluid else 0.0), c.name
        assert (c.field == "fluid_pressure") == fluid, c.name
        assert fluid or c.joint is not None, c.name


@pytest.mark.parametrize("name, mode, unit, scale", [
    ("x_meas", "pump", "m", 1e-3), ("p_a_hat", "valve", "Pa", 1e6),
    ("n1_cmd", "pump", "rad/s", 6.283185307179586), ("u", "valve", "V", 1.0),
    ("f_load_hat", "pump", "N", 1.0)])
def test_units_and_the_factor_from_the_models_units(name: str, mode: str, unit: str,
                                                    scale: float) -> None:
    (c,) = [c for c in ch.channels_for(mode) if c.name == name]
    assert c.unit == unit
    assert ch.model_scale(c) == pytest.approx(scale, rel=1e-15)


def test_the_pump_and_the_valve_have_their_own_drive_channels() -> None:
    pump, valve = set(ch.channel_names("pump")), set(ch.channel_names("valve"))
    assert {"n1_meas", "n2_meas", "n1_cmd", "n2_cmd", "n1", "n2"} <= pump - valve
    assert {"spool_meas", "p_s_meas", "spool", "p_s"} <= valve - pump


def test_an_unknown_drive_is_refused() -> None:
    with pytest.raises(HydroError, match="mode 'hydraulic' is not allowed"):
        ch.channels_for("hydraulic")
