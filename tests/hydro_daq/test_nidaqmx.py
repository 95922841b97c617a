"""The NI-DAQmx backend against a recording fake of the nidaqmx task objects.

The fakes replace ``nidaqmx.Task`` and ``nidaqmx.system.WatchdogTask`` at the API
boundary; everything else (constants, error classes, ``DOExpirationState``) is the real
``nidaqmx`` 1.7.0 package.
"""

from __future__ import annotations

import ctypes.util
import sys
from typing import Any

import pytest

nidaqmx = pytest.importorskip("nidaqmx")
from nidaqmx.constants import (  # noqa: E402
    AcquisitionType,
    Level,
    LineGrouping,
    OverwriteMode,
    TerminalConfiguration,
)
from nidaqmx.errors import DaqError as NiDaqError  # noqa: E402
from nidaqmx.errors import DaqNotFoundError  # noqa: E402

from hydro_daq.backends import make_backend  # noqa: E402
from hydro_daq.backends.nidaqmx_backend import NidaqmxBackend  # noqa: E402
from hydro_daq.channels import ChannelMap, default_channel_map  # noqa: E402
from hydro_daq.errors import DaqError  # noqa: E402


class Log(list):
    """Every call on every fake, in order: (task name, call, details...)."""

    def calls(self, call: str, task: str | None = None) -> list[tuple]:
        return [e for e in self if e[1] == call and (task is None or e[0].endswith(task))]

    def index_of(self, call: str, task: str) -> int:
        return next(i for i, e in enumerate(self) if e[1] == call and e[0].endswith(task))


class _Collection:
    def __init__(self, task: FakeTask, kind: str) -> None:
        self.task, self.kind = task, kind

    def add_ai_voltage_chan(self, physical_channel: str, name_to_assign_to_channel: str = "",
                            terminal_config: Any = None, min_val: float = -5.0,
                            max_val: float = 5.0, **_: Any) -> None:
        self.task.fail_if("add_ai_voltage_chan")
        self.task.channels.append(physical_channel)
        self.task.log.append((self.task.name, "add_ai_voltage_chan", physical_channel,
                              name_to_assign_to_channel, terminal_config, min_val, max_val))

    def add_ao_voltage_chan(self, physical_channel: str, name_to_assign_to_channel: str = "",
                            min_val: float = -10.0, max_val: float = 10.0, **_: Any) -> None:
        self.task.channels.append(physical_channel)
        self.task.log.append((self.task.name, "add_ao_voltage_chan", physical_channel,
                              name_to_assign_to_channel, min_val, max_val))

    def add_do_chan(self, lines: str, name_to_assign_to_lines: str = "",
                    line_grouping: Any = None) -> None:
        self.task.channels.append(lines)
        self.task.log.append((self.task.name, "add_do_chan", lines, name_to_assign_to_lines,
                              line_grouping))


class _Timing:
    def __init__(self, task: FakeTask) -> None:
        self.task = task

    def cfg_samp_clk_timing(self, rate: float, source: str = "", active_edge: Any = None,
                            sample_mode: Any = AcquisitionType.FINITE,
                            samps_per_chan: int = 1000) -> None:
        self.task.log.append((self.task.name, "cfg_samp_clk_timing", rate, sample_mode,
                              samps_per_chan))


class _InStream:
    def __init__(self, task: FakeTask) -> None:
        object.__setattr__(self, "task", task)
        object.__setattr__(self, "avail_samp_per_chan", 0)

    def __setattr__(self, key: str, value: Any) -> None:
        object.__setattr__(self, key, value)
        self.task.log.append((self.task.name, f"in_stream.{key}", value))


class FakeTask:
    """Records what the backend does with an ``nidaqmx.Task``."""

    log = Log()
    samples: list[list[float]] = []     # returned by read(), one list per sample
    backlog = 0                          # avail_samp_per_chan after a read
    failures: dict[str, BaseException] = {}

    def __init__(self, new_task_name: str = "") -> None:
        self.name = new_task_name
        self.channels: list[str] = []
        self.ai_channels = _Collection(self, "ai")
        self.ao_channels = _Collection(self, "ao")
        self.do_channels = _Collection(self, "do")
        self.timing = _Timing(self)
        self.in_stream = _InStream(self)
        self.log.append((self.name, "create"))

    def fail_if(self, call: str) -> None:
        err = self.failures.get(call)
        if err is not None:
            raise err

    def start(self) -> None:
        self.log.append((self.name, "start"))

    def stop(self) -> None:
        self.log.append((self.name, "stop"))

    def close(self) -> None:
        self.log.append((self.name, "close"))

    def read(self, number_of_samples_per_channel: int = -1, timeout: float = 10.0) -> Any:
        self.log.append((self.name, "read", number_of_samples_per_channel, timeout))
        self.fail_if("read")
        sample = self.samples.pop(0)[: len(self.channels)]
        object.__setattr__(self.in_stream, "avail_samp_per_chan", self.backlog)
        return [[v] for v in sample]

    def write(self, data: Any, auto_start: Any = None, timeout: float = 10.0) -> int:
        self.fail_if(f"write:{self.name.rsplit('_', 1)[-1]}")
        self.log.append((self.name, "write", data, auto_start))
        return 1


class FakeWatchdog:
    """Records what the backend does with a ``nidaqmx.system.WatchdogTask``."""

    def __init__(self, device_name: str, task_name: str = "", timeout: float = 10) -> None:
        self.name = task_name
        FakeTask.log.append((task_name, "create_watchdog", device_name, timeout))
        FakeTask.fail_if(FakeTask, "create_watchdog")  # type: ignore[arg-type]

    def cfg_watchdog_do_expir_states(self, expiration_states: list) -> list:
        FakeTask.log.append((self.name, "cfg_watchdog_do_expir_states", list(expiration_states)))
        return []

    def start(self) -> None:
        FakeTask.log.append((self.name, "start"))

    def reset_timer(self) -> None:
        FakeTask.log.append((self.name, "reset_timer"))

    def clear_expiration(self) -> None:
        FakeTask.log.append((self.name, "clear_expiration"))

    def stop(self) -> None:
        FakeTask.log.append((self.name, "stop"))

    def close(self) -> None:
        FakeTask.log.append((self.name, "close"))


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> Log:
    """Replace nidaqmx.Task and the watchdog task class; give a fresh log."""
    FakeTask.log = Log()
    FakeTask.samples = [[float(i) + 0.25 * k for i in range(8)] for k in range(10)]
    FakeTask.backlog = 0
    FakeTask.failures = {}
    monkeypatch.setattr(nidaqmx, "Task", FakeTask)
    monkeypatch.setattr(nidaqmx.system, "WatchdogTask", FakeWatchdog)
    return FakeTask.log


def _map(circuit: str = "pump", *, device_timer: bool = False) -> ChannelMap:
    cmap = default_channel_map(circuit)
    if device_timer:
        from dataclasses import replace
        cmap = replace(cmap, watchdog=replace(cmap.watchdog, device_timer=True))
    return cmap


def _opened(circuit: str = "pump", **kw: Any) -> NidaqmxBackend:
    backend = NidaqmxBackend(_map(circuit, **kw))
    backend.open()
    return backend


def _last_write(log: Log, task: str) -> Any:
    return log.calls("write", task)[-1][2]


def test_make_backend_builds_the_nidaqmx_backend() -> None:
    assert isinstance(make_backend("nidaqmx", default_channel_map("pump")), NidaqmxBackend)


@pytest.mark.parametrize("circuit", ["pump", "valve"])
def test_open_adds_the_mapped_channels_with_their_ranges(fake: Log, circuit: str) -> None:
    _opened(circuit)
    cmap = default_channel_map(circuit)
    ai = [(e[2], e[3], e[4], e[5], e[6]) for e in fake.calls("add_ai_voltage_chan")]
    assert ai == [(c.channel, c.name, TerminalConfiguration.RSE, -10.0, 10.0)
                  for c in cmap.inputs]
    ao = [(e[2], e[3], e[4], e[5]) for e in fake.calls("add_ao_voltage_chan")]
    assert ao == [(c.channel, c.name, -10.0, 10.0) for c in cmap.outputs]
    do = [(e[2], e[3], e[4]) for e in fake.calls("add_do_chan")]
    assert do == [(d.line, d.name, LineGrouping.CHAN_PER_LINE) for d in cmap.digital]


def test_differential_terminal_configuration_is_passed_on(fake: Log) -> None:
    from dataclasses import replace
    cmap = default_channel_map("pump")
    inputs = tuple(replace(c, terminal="DIFF") if c.name == "pressure_b" else c
                   for c in cmap.inputs)
    NidaqmxBackend(replace(cmap, inputs=inputs)).open()
    terminals = {e[3]: e[4] for e in fake.calls("add_ai_voltage_chan")}
    assert terminals["pressure_b"] == TerminalConfiguration.DIFF
    assert terminals["pressure_a"] == TerminalConfiguration.RSE


def test_open_configures_continuous_1khz_sampling_without_overwrite(fake: Log) -> None:
    _opened()
    assert fake.calls("cfg_samp_clk_timing") == [
        ("hydro_daq_pump_ai", "cfg_samp_clk_timing", 1000.0, AcquisitionType.CONTINUOUS, 1000)]
    assert fake.calls("in_stream.overwrite") == [
        ("hydro_daq_pump_ai", "in_stream.overwrite",
         OverwriteMode.DO_NOT_OVERWRITE_UNREAD_SAMPLES)]
    assert fake.index_of("start", "_ai") > fake.index_of("cfg_samp_clk_timing", "_ai")


def test_open_writes_safe_outputs_and_disabled_lines_before_sampling(fake: Log) -> None:
    _opened()
    first_ao = fake.calls("write", "_ao")[0]
    assert first_ao[2] == [0.0, 0.0] and first_ao[3] is True
    # drive_enable is active low: disabled = high; the heartbeat starts low
    assert fake.calls("write", "_do")[0][2] == [True, False]
    assert fake.index_of("write", "_ao") < fake.index_of("start", "_ai")
    assert fake.index_of("write", "_do") < fake.index_of("start", "_ai")


def test_reads_are_hardware_timed_one_sample_per_channel(fake: Log) -> None:
    backend = _opened()
    first, second = backend.read(), backend.read()
    assert fake.calls("read") == [("hydro_daq_pump_ai", "read", 1, 0.1)] * 2
    names = default_channel_map("pump").input_names
    assert first.volts == dict(zip(names, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0], strict=True))
    assert (first.index, first.time_ns, second.index, second.time_ns) == (0, 0, 1, 1_000_000)
    assert second.volts["pressure_a"] == 0.25


def test_the_samples_available_are_the_input_buffers_count(fake: Log) -> None:
    """The composed loop waits for the card without blocking in read(): samples
    available, then read."""
    backend = NidaqmxBackend(default_channel_map("pump"))
    assert backend.samples_available() is None  # not open: the card cannot tell
    backend = _opened()
    assert backend.samples_available() == 0
    FakeTask.backlog = 1
    backend.read()
    assert backend.samples_available() == 1


def test_a_late_loop_is_a_fault_and_writes_the_safe_values(fake: Log) -> None:
    backend = _opened()
    backend.set_enable(True)
    backend.write({"pump1_speed_command": 2.0, "pump2_speed_command": -3.0})
    FakeTask.backlog = 2
    with pytest.raises(DaqError, match="control loop late .*2 samples unread") as info:
        backend.read()
    assert info.value.code == "late"
    assert _last_write(fake, "_ao") == [0.0, 0.0]
    assert _last_write(fake, "_do")[0] is True  # drive_enable back to its disabled level


@pytest.mark.parametrize(("code", "kind"), [(-200279, "overrun"), (-200284, "timeout"),
                                            (-200088, "io")])
def test_read_errors_are_faults_and_write_the_safe_values(fake: Log, code: int,
                                                          kind: str) -> None:
    backend = _opened()
    backend.write({"pump1_speed_command": 2.0, "pump2_speed_command": -3.0})
    FakeTask.failures["read"] = NiDaqError("driver says no", code)
    with pytest.raises(DaqError) as info:
        backend.read()
    assert info.value.code == kind
    assert _last_write(fake, "_ao") == [0.0, 0.0]


def test_close_writes_safe_values_before_any_task_is_closed(fake: Log) -> None:
    backend = _opened(device_timer=True)
    backend.set_enable(True)
    backend.write({"pump1_speed_command": 5.0, "pump2_speed_command": -5.0})
    n = len(fake)
    backend.close()
    tail = fake[n:]
    first_close = next(i for i, e in enumerate(tail) if e[1] in ("close", "stop"))
    writes = [e for e in tail[:first_close] if e[1] == "write"]
    assert [(e[0], e[2]) for e in writes] == [("hydro_daq_pump_ao", [0.0, 0.0]),
                                              ("hydro_daq_pump_do", [True, writes[1][2][1]])]
    closed = [e[0] for e in tail if e[1] == "close"]
    assert sorted(closed) == sorted(["hydro_daq_pump_ai", "hydro_daq_pump_watchdog",
                                     "hydro_daq_pump_do", "hydro_daq_pump_ao"])
    assert not backend.is_open
    backend.close()  # twice is fine


def test_close_still_closes_every_task_when_the_safe_write_fails(fake: Log) -> None:
    backend = _opened()
    FakeTask.failures["write:do"] = NiDaqError("line gone", -200088)
    with pytest.raises(DaqError, match="write_safe"):
        backend.close()
    assert _last_write(fake, "_ao") == [0.0, 0.0]
    assert len(fake.calls("close")) == 3


def test_a_failing_open_leaves_outputs_safe_and_tasks_closed(fake: Log) -> None:
    FakeTask.failures["add_ai_voltage_chan"] = NiDaqError("no such channel", -200170)
    backend = NidaqmxBackend(_map())
    with pytest.raises(DaqError, match="does not exist") as info:
        backend.open()
    assert info.value.code == "config"
    assert _last_write(fake, "_ao") == [0.0, 0.0]
    assert {e[0] for e in fake.calls("close")} == {"hydro_daq_pump_ao", "hydro_daq_pump_do",
                                                   "hydro_daq_pump_ai"}
    assert not backend.is_open


def test_device_watchdog_expires_the_enables_to_disabled(fake: Log) -> None:
    backend = _opened("valve", device_timer=True)
    create = fake.calls("create_watchdog")
    assert create == [("hydro_daq_valve_watchdog", "create_watchdog", "Dev1", 0.05)]
    states = fake.calls("cfg_watchdog_do_expir_states")[0][2]
    assert [(s.physical_channel, s.expiration_state) for s in states] == [
        ("Dev1/port0/line0", Level.HIGH), ("Dev1/port0/line1", Level.HIGH)]
    assert fake.index_of("start", "_watchdog") < fake.index_of("start", "_ai")
    n = len(fake.calls("reset_timer"))
    backend.pet_watchdog()
    assert len(fake.calls("reset_timer")) == n + 1


def test_a_card_without_watchdog_timer_is_refused_with_the_fix(fake: Log) -> None:
    FakeTask.failures["create_watchdog"] = NiDaqError("Watchdog Timer not supported", -200662)
    with pytest.raises(DaqError, match="has no watchdog timer .*device_timer: false") as info:
        _opened(device_timer=True)
    assert info.value.code == "watchdog"
    assert _last_write(fake, "_ao") == [0.0, 0.0]


def test_heartbeat_toggles_on_every_pet(fake: Log) -> None:
    backend = _opened()
    levels = []
    for _ in range(3):
        backend.pet_watchdog()
        levels.append(_last_write(fake, "_do")[1])
    assert levels[0] != levels[1] and levels[1] != levels[2]


def test_set_enable_drives_active_low_lines_low(fake: Log) -> None:
    backend = _opened()
    backend.set_enable(True)
    assert _last_write(fake, "_do")[0] is False
    backend.set_enable(False)
    assert _last_write(fake, "_do")[0] is True


def test_write_goes_out_in_channel_order(fake: Log) -> None:
    backend = _opened()
    backend.write({"pump2_speed_command": -1.5, "pump1_speed_command": 2.5})
    assert fake.calls("write", "_ao")[-1][2:] == ([2.5, -1.5], True)


def test_out_of_range_write_is_refused_and_writes_safe(fake: Log) -> None:
    backend = _opened()
    backend.write({"pump1_speed_command": 2.5, "pump2_speed_command": 1.0})
    with pytest.raises(DaqError, match="pump1_speed_command = 12.0 V is out of range"):
        backend.write({"pump1_speed_command": 12.0, "pump2_speed_command": 1.0})
    assert _last_write(fake, "_ao") == [0.0, 0.0]


def test_missing_driver_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_driver(name: str = "") -> Any:
        raise DaqNotFoundError("Could not find an installation of NI-DAQmx.")
    monkeypatch.setattr(nidaqmx, "Task", no_driver)
    with pytest.raises(DaqError, match="NI-DAQmx driver is not available.*nidaqmx==1.7.0") as info:
        NidaqmxBackend(_map()).open()
    assert info.value.code == "driver"


def test_missing_package_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "nidaqmx", None)
    with pytest.raises(DaqError, match="needs the Python package 'nidaqmx'.*pip install") as info:
        NidaqmxBackend(_map()).open()
    assert info.value.code == "driver"


@pytest.mark.skipif(ctypes.util.find_library("nidaqmx") is not None or sys.platform == "win32",
                    reason="an NI-DAQmx driver is installed here")
def test_the_real_package_without_driver_is_a_driver_error() -> None:
    with pytest.raises(DaqError, match="NI-DAQmx driver is not available") as info:
        NidaqmxBackend(_map()).open()
    assert info.value.code == "driver"
