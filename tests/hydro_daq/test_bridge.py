"""The DAQ node's cycle without ROS (hydro_daq.bridge): safe values first on every way out,
backend errors as trips, re-arming only with healthy measurements, fixed commands, faults."""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hydro_daq.backends.base import DaqBackend, Sample
from hydro_daq.backends.sim import SimBackend
from hydro_daq.bridge import Bridge, BridgeConfig, SimFault, parse_sim_faults
from hydro_daq.calibration import default_calibration
from hydro_daq.channels import default_channel_map
from hydro_daq.errors import CalibrationError, DaqError, SafetyError
from hydro_daq.safety import Reason, State, default_safety_config
from hydro_plant.params import RigParams

MS = 1_000_000
P1, P2 = "pump1_speed_command_rev_per_s", "pump2_speed_command_rev_per_s"


class Recording(DaqBackend):
    """A backend that records its calls and reads a pump rig at rest."""

    def __init__(self, *args, fail_write: bool = False, **kw) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kw)
        self.calls: list[str] = []
        self.fail_write = fail_write
        self.k = -1

    def open(self) -> None:
        self.calls.append("open")
        self._open = True

    def read(self) -> Sample:
        self.k += 1
        volts = {"pressure_a": 1.0, "pressure_b": 2.0, "pressure_s": 0.0, "pump1_speed": 0.0,
                 "pump2_speed": 0.0, "position": 5.0}
        return Sample(self.k, self.k * MS, volts)

    def write(self, outputs: Mapping[str, float]) -> None:
        self.calls.append("write")
        if self.fail_write:
            raise DaqError("write: card gone", code="io")

    def write_safe(self) -> None:
        self.calls.append("write_safe")

    def set_enable(self, enabled: bool) -> None:
        self.calls.append(f"enable={enabled}")

    def pet_watchdog(self) -> None:
        self.calls.append("pet")

    def close(self) -> None:
        self.calls.append("close")
        self._open = False

    def clear_watchdog_expiration(self) -> None:
        self.calls.append("clear_watchdog")


def _bridge(backend_factory=Recording, circuit: str = "pump", **kw) -> Bridge:  # type: ignore[no-untyped-def]
    rig = RigParams()
    cmap = default_channel_map(circuit)
    cal = default_calibration(rig)
    fixed = {"supply_speed_command_rev_per_s": 16.0} if circuit == "valve" else {}
    config = BridgeConfig(cmap, cal, default_safety_config(cmap, cal, rig), fixed)
    if backend_factory is SimBackend:
        backend = SimBackend(cmap, cal, rig, noise=False)
    else:
        backend = backend_factory(cmap, **kw)
    bridge = Bridge(config, backend)
    bridge.open()
    return bridge


def _armed(bridge: Bridge) -> tuple[Sample, dict]:
    sample, units = bridge.read()
    bridge.step(sample.time_ns, sample, units, None)
    bridge.arm(sample.time_ns)
    return sample, units


@pytest.mark.parametrize("text, faults", [
    ("", ()),
    ("broken_wire:pressure_a", (SimFault("broken_wire", "pressure_a"),)),
    ("stuck:position=-3, offset:pressure_b=2.5",
     (SimFault("stuck", "position", -3.0), SimFault("offset", "pressure_b", 2.5))),
    ("pressure:b=25", (SimFault("pressure", "b", 25.0),)),
    ("read_timeout, overrun", (SimFault("read_timeout", ""), SimFault("overrun", ""))),
])
def test_sim_faults_parse(text: str, faults: tuple) -> None:
    assert parse_sim_faults(text, inputs=("position", "pressure_a", "pressure_b")) == faults


@pytest.mark.parametrize("text, message", [
    ("melted:position", "kind 'melted' is not allowed"),
    ("broken_wire:flow", "input 'flow' is not allowed"),
    ("pressure:c=3", "chamber 'c' is not allowed"),
    ("stuck:position=", "needs a finite value"),  # no value at all: frozen (below)
    ("offset:position=inf", "needs a finite value"),
    ("broken_wire:position=1", "takes no value"),
    ("overrun:position", "overrun takes no input or value"),
])
def test_bad_sim_faults_are_refused(text: str, message: str) -> None:
    with pytest.raises(SafetyError, match=message):
        parse_sim_faults(text, inputs=("position",))


def test_a_stuck_fault_without_a_value_freezes_the_last_reading() -> None:
    (fault,) = parse_sim_faults("stuck:position", inputs=("position",))
    assert (fault.kind, fault.target) == ("stuck", "position") and math.isnan(fault.value)


def test_close_writes_the_safe_values_before_releasing_the_card() -> None:
    bridge = _bridge()
    _armed(bridge)
    calls: list[str] = bridge.backend.calls  # type: ignore[attr-defined]
    calls.clear()
    bridge.close()
    assert calls == ["write_safe", "close"]


def test_disarm_writes_the_safe_values_before_the_supervisor_disarms() -> None:
    bridge = _bridge()
    sample, units = _armed(bridge)
    bridge.backend.calls.clear()  # type: ignore[attr-defined]
    event = bridge.disarm(sample.time_ns)
    assert bridge.backend.calls == ["write_safe"]  # type: ignore[attr-defined]
    assert event is not None and event.kind == "disarmed"
    assert bridge.outputs_safe


def test_a_backend_error_in_a_cycle_trips_with_safe_values_and_does_not_raise() -> None:
    bridge = _bridge(fail_write=True)
    sample, units = _armed(bridge)
    cycle = bridge.step(sample.time_ns, sample, units,
                        bridge.command(sample.time_ns, {P1: 1.0, P2: -1.0}))
    assert cycle.error is not None and "card gone" in str(cycle.error)
    assert bridge.supervisor.state == State.TRIPPED
    assert bridge.supervisor.trip_reason == Reason.DAQ_FAULT
    assert cycle.enable is False and bridge.outputs_safe
    assert bridge.backend.calls[-1] == "write_safe"  # type: ignore[attr-defined]


def test_arming_after_a_trip_needs_healthy_measurements() -> None:
    bridge = _bridge(SimBackend)
    sim: SimBackend = bridge.backend  # type: ignore[assignment]
    _armed(bridge)
    bridge.apply_sim_faults((SimFault("broken_wire", "pressure_a"),))
    sample, units = bridge.read()
    cycle = bridge.step(sample.time_ns, sample, units, None)
    assert [e.reason for e in cycle.events if e.kind == "trip"] == [Reason.WIRE_BREAK]
    assert not sim.enabled
    with pytest.raises(SafetyError, match=r"still fail a check \(wire_break\).*stays"):
        bridge.arm(sample.time_ns)
    assert bridge.supervisor.state == State.TRIPPED  # not acknowledged
    bridge.apply_sim_faults(())
    sample, units = bridge.read()
    bridge.step(sample.time_ns, sample, units, None)
    events = bridge.arm(sample.time_ns)
    assert [e.kind for e in events] == ["reset", "armed"]
    assert bridge.supervisor.state == State.ARMED and sim.enabled


def test_fixed_commands_complete_the_controllers_command() -> None:
    bridge = _bridge(SimBackend, circuit="valve")
    sample, units = _armed(bridge)
    command = bridge.command(sample.time_ns, {"spool_command_V": 0.5})
    cycle = bridge.step(sample.time_ns + MS, sample, units, command)
    assert cycle.decision.commanded
    assert cycle.volts["spool_command"] == pytest.approx(0.5)
    assert cycle.volts["supply_speed_command"] > 0  # rate limited towards 16 rev/s


def test_a_safety_config_of_another_map_is_refused() -> None:
    rig = RigParams()
    cal = default_calibration(rig)
    valve_limits = default_safety_config(default_channel_map("valve"), cal, rig)
    with pytest.raises(SafetyError, match="are not the channel map's outputs"):
        BridgeConfig(default_channel_map("pump"), cal, valve_limits)


@pytest.mark.parametrize("mode, expected", [
    ("pump", ["position               Dev1/ai15   RSE  pin 18", "drive_enable", "EXTERNAL RELAY",
              "pressure above 20 MPa"]),
    ("valve", ["spool_command          Dev1/ao0         pin 20", "valve_enable",
               "pressure above 9.3 MPa"]),
])
def test_daq_check_shows_the_wiring_and_limits(capsys, mode: str, expected: list[str]) -> None:
    from hydro_experiments.cli import main

    assert main(["daq", "check", "--mode", mode]) == 0
    out = capsys.readouterr().out
    for text in expected:
        assert text in out


def test_daq_check_refuses_a_bad_channel_map(tmp_path, capsys) -> None:
    from hydro_experiments.cli import main

    bad = tmp_path / "map.yaml"
    bad.write_text("version: 1\ncircuit: pump\ndevice: Dev1\ninputs: {}\noutputs: {}\n")
    assert main(["daq", "check", "--channel-map", str(bad)]) == 2
    assert "needs signal 'position'" in capsys.readouterr().err


class Reads(Recording):
    """Reads the volts it is given."""

    volts: Mapping[str, object] = {}

    def read(self) -> Sample:
        return Sample(0, 0, self.volts)


_VOLT = st.floats(-12.0, 12.0) | st.sampled_from([math.nan, math.inf, 0.0, -0.0])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["position", "pressure_a", "pressure_b", "pressure_s",
                                           "pump1_speed", "pump2_speed"]),
                          _VOLT, st.sampled_from([float, int, np.float64, np.float32])),
                max_size=8))
def test_the_bridge_converts_a_sample_as_the_calibration_does_bit_for_bit(
        readings: list[tuple[str, float, type]]) -> None:
    bridge = _bridge(Reads)
    volts: dict[str, object] = {}
    for name, v, kind in readings:
        volts[name] = (int(v) if math.isfinite(v) else v) if kind is int else kind(v)
    bridge.backend.volts = volts  # type: ignore[attr-defined]
    _, units = bridge.read()
    expected = {k: float(u) for k, u in bridge.config.calibration.to_units(volts).items()}
    assert list(units) == list(expected)
    assert [struct.pack("<d", u) for u in units.values()] == \
        [struct.pack("<d", u) for u in expected.values()]


def test_a_reading_of_an_uncalibrated_input_raises_as_the_calibration_does() -> None:
    bridge = _bridge(Reads)
    bridge.backend.volts = {"position": 1.0, "flow": 2.0}  # type: ignore[attr-defined]
    with pytest.raises(CalibrationError, match="no calibration for channel 'flow'"):
        bridge.read()


@settings(max_examples=200, deadline=None)
@given(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0) | st.integers(-60, 60))
def test_the_bridge_converts_its_outputs_as_the_calibration_does_bit_for_bit(
        n1: float, n2: float) -> None:
    bridge = _bridge()
    outputs = {P1: n1, P2: n2}
    volts = bridge._volts_of(outputs)
    expected = {k: float(v) for k, v in bridge.config.calibration.to_volts(outputs).items()}
    assert list(volts) == list(expected)
    assert [struct.pack("<d", v) for v in volts.values()] == \
        [struct.pack("<d", v) for v in expected.values()]
