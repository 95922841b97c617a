"""The real card through NI-DAQmx (the official ``nidaqmx`` Python package, 1.7.0).

``nidaqmx`` is imported when a backend is opened, not when this module is imported;
without the package, or without the NI-DAQmx driver, ``open()`` raises a
:class:`~hydro_daq.errors.DaqError` (``code="driver"``) that says what to install.

Three tasks (and optionally the device watchdog) are opened from the channel map:

* **AO task**, on demand (software-timed), one ``add_ao_voltage_chan`` per output with
  its ``min_val``/``max_val``; the safe values are written as soon as the channels
  exist. NI-DAQmx does not return analog outputs to 0 V when a task stops or is
  cleared: "On E Series, S Series, and AO Series devices, NI-DAQmx does not alter the
  AO channels. They continue to generate the DC voltage you last set them to" (NI-DAQmx
  Device Considerations, "Initialized States for Terminals and Output Channels");
  ``AOIdleOutputBehavior`` (``nidaqmx.constants``) that could change this exists only
  on some newer devices. So every close and error path writes the safe values itself,
  before any task is closed.
* **DO task**, on demand, one ``add_do_chan`` per line (``LineGrouping.CHAN_PER_LINE``):
  the drive / valve-driver enables and the heartbeat; written disabled at once.
* **AI task**, hardware-timed: one ``add_ai_voltage_chan`` per input with its
  ``terminal_config`` (``TerminalConfiguration.RSE``/``NRSE``/``DIFF``) and range,
  ``timing.cfg_samp_clk_timing(rate, sample_mode=AcquisitionType.CONTINUOUS,
  samps_per_chan=buffer)``, ``in_stream.overwrite = DO_NOT_OVERWRITE_UNREAD_SAMPLES``
  (a loop that falls a whole buffer behind gets error -200279 instead of silently
  skipped samples). The Python API has no wait-for-next-sample-clock (nidaqmx 1.7.0:
  neither ``Task`` nor ``_library_interpreter.py`` has it; only the gRPC stubs list
  ``WaitForNextSampleClock``), so the loop is paced by ``read()``: it reads exactly one
  sample per channel (``task.read(number_of_samples_per_channel=1, timeout=...)``),
  which blocks until the sample clock has taken it. Samples left unread after a read
  (``in_stream.avail_samp_per_chan``) mean the loop is late: more than
  ``timing.max_backlog_samples`` is a fault (``code="late"``), as are a timeout
  (-200284, ``"timeout"``) and an overrun (-200279, ``"overrun"``).
* **Watchdog** (``watchdog.device_timer: true``): ``nidaqmx.system.WatchdogTask(device,
  timeout=...)`` with ``cfg_watchdog_do_expir_states`` setting every enable line to its
  disabled level on expiry, started last in ``open()`` and reset by ``pet_watchdog()``
  from the control loop itself. The device watchdog guards digital lines on most
  boards, not analog outputs (``cfg_watchdog_ao_expir_states`` exists, for the few
  devices with analog expiration states), which is why the drives are cut through
  their digital enable rather than by the speed command. NI lists the watchdog timer
  for X Series boards, the cDAQ-9185/9189 and several industrial DIO boards; E Series
  boards such as the thesis' 6025E have none (error -200662,
  ``WATCHDOG_TIMER_NOT_SUPPORTED``) and need the external relay on the heartbeat line
  (``watchdog.device_timer: false``), toggled by ``pet_watchdog()``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from hydro_daq.backends.base import DaqBackend, Sample
from hydro_daq.channels import ChannelMap
from hydro_daq.errors import (
    SAMPLES_NO_LONGER_AVAILABLE,
    SAMPLES_NOT_YET_AVAILABLE,
    DaqError,
    overrun_error,
    read_timeout_error,
)

__all__ = ["NidaqmxBackend", "import_nidaqmx", "INSTALL_HINT"]

#: How to get the package and the driver (in every "driver" error).
INSTALL_HINT = ("install the Python package with `.venv/bin/pip install nidaqmx==1.7.0` and "
                "the NI-DAQmx driver from NI (on Windows also `python -m nidaqmx "
                "installdriver`); NI-DAQmx must support the card (see MAX / `nidaqmx` "
                "System.local().devices)")

# NI-DAQmx error codes (nidaqmx.error_codes.DAQmxErrors) the backend tells apart.
_WATCHDOG_TIMER_NOT_SUPPORTED = -200662
_WRITE_FAILED_BECAUSE_WATCHDOG_EXPIRED = -200678
_INVALID_DEVICE_ID = -200220
_PHYSICAL_CHAN_DOES_NOT_EXIST = -200170

TaskFactory = Callable[[str], Any]
WatchdogFactory = Callable[[str, str, float], Any]


def import_nidaqmx() -> Any:
    """The ``nidaqmx`` package (with ``constants``, ``errors``, ``system``, ``types``).

    Raises
    ------
    DaqError
        ``code="driver"`` when the package cannot be imported.
    """
    try:
        import nidaqmx
        import nidaqmx.constants
        import nidaqmx.errors
        import nidaqmx.system
        import nidaqmx.types
    except ImportError as err:
        raise DaqError(f"the nidaqmx backend needs the Python package 'nidaqmx' "
                       f"({err}): {INSTALL_HINT}", code="driver") from None
    return nidaqmx


def _code(err: BaseException) -> int | None:
    code = getattr(err, "error_code", None)
    return int(code) if isinstance(code, int) else None


class NidaqmxBackend(DaqBackend):
    """An NI-DAQmx card opened from a channel map (see the module docstring).

    Parameters
    ----------
    channel_map
        Channels, timing and watchdog.
    task_factory
        ``task_factory(name) -> task`` making the task objects; default ``nidaqmx.Task``
        (looked up at ``open()``). Tests pass a recording fake here.
    watchdog_factory
        ``watchdog_factory(device, name, timeout_s) -> watchdog task``; default
        ``nidaqmx.system.WatchdogTask``.
    task_prefix
        Prefix of the task names (NI-DAQmx task names must be unique).
    """

    def __init__(self, channel_map: ChannelMap, *, task_factory: TaskFactory | None = None,
                 watchdog_factory: WatchdogFactory | None = None,
                 task_prefix: str = "hydro_daq") -> None:
        super().__init__(channel_map)
        self._task_factory = task_factory
        self._watchdog_factory = watchdog_factory
        self._prefix = task_prefix
        self._nd: Any = None
        self._ai: Any = None
        self._ao: Any = None
        self._do: Any = None
        self._wd: Any = None
        self._enabled = False
        self._heartbeat = False
        self._index = -1

    # ------------------------------------------------------------------ open / close
    def open(self) -> None:
        """Create the tasks, outputs safe and enables off first, then start sampling.

        Raises
        ------
        DaqError
            ``code="driver"`` (package or driver missing), ``"config"`` (device or
            channel refused), ``"watchdog"`` (no device watchdog timer); everything
            opened so far is made safe and closed first.
        """
        if self._open:
            raise DaqError("open(): the backend is already open", code="state")
        nd = import_nidaqmx()
        self._nd = nd
        c = nd.constants
        cmap = self.channel_map
        try:
            self._ao = self._new_task("ao")
            for ao in cmap.outputs:
                self._ao.ao_channels.add_ao_voltage_chan(
                    ao.channel, name_to_assign_to_channel=ao.name,
                    min_val=ao.range_V[0], max_val=ao.range_V[1])
            self._write_ao([ao.safe_V for ao in cmap.outputs])
            if cmap.digital:
                self._do = self._new_task("do")
                for line in cmap.digital:
                    self._do.do_channels.add_do_chan(
                        line.line, name_to_assign_to_lines=line.name,
                        line_grouping=c.LineGrouping.CHAN_PER_LINE)
                self._enabled = False
                self._heartbeat = False
                self._write_lines()
            self._ai = self._new_task("ai")
            for ai in cmap.inputs:
                self._ai.ai_channels.add_ai_voltage_chan(
                    ai.channel, name_to_assign_to_channel=ai.name,
                    terminal_config=c.TerminalConfiguration[ai.terminal],
                    min_val=ai.range_V[0], max_val=ai.range_V[1])
            self._ai.timing.cfg_samp_clk_timing(
                rate=cmap.timing.sample_rate_Hz, sample_mode=c.AcquisitionType.CONTINUOUS,
                samps_per_chan=cmap.timing.buffer_samples)
            self._ai.in_stream.overwrite = c.OverwriteMode.DO_NOT_OVERWRITE_UNREAD_SAMPLES
            if cmap.watchdog.device_timer:
                self._wd = self._new_watchdog()
                self._wd.cfg_watchdog_do_expir_states([
                    nd.types.DOExpirationState(
                        physical_channel=line.line,
                        expiration_state=c.Level.HIGH if line.disabled_level else c.Level.LOW)
                    for line in cmap.enable_lines])
                self._wd.start()
            self._ai.start()
            self._index = -1
            self._open = True
            self.pet_watchdog()
        except DaqError:
            self._abort()
            raise
        except Exception as err:
            self._abort()
            raise self._translate(err, "open") from None

    def close(self) -> None:
        """Write the safe values (AO safe, enables off), then stop and clear every task.

        Always tries all of it; raises the first failure afterwards as :class:`DaqError`.
        """
        first: DaqError | None = None
        if self._ao is not None or self._do is not None:
            try:
                self.write_safe()
            except DaqError as err:
                first = err
        for attr in ("_ai", "_wd", "_do", "_ao"):
            task = getattr(self, attr)
            if task is None:
                continue
            try:
                if attr in ("_ai", "_wd"):
                    task.stop()
            except Exception as err:  # still close it
                first = first or self._translate(err, f"close {attr[1:]}")
            try:
                task.close()
            except Exception as err:
                first = first or self._translate(err, f"close {attr[1:]}")
            setattr(self, attr, None)
        self._open = False
        if first is not None:
            raise first

    def _abort(self) -> None:
        """After a failure in ``open()``: safe values where possible, close everything."""
        try:
            self.close()
        except DaqError:
            pass

    # ------------------------------------------------------------------ cycle
    def read(self) -> Sample:
        """One hardware-timed sample per input channel (blocks until it is acquired).

        Raises
        ------
        DaqError
            ``"timeout"``, ``"overrun"``, ``"late"`` (backlog above the map's
            ``max_backlog_samples``) or ``"io"``; the safe values are written first.
        """
        self._require_open("read")
        try:
            data = self._ai.read(number_of_samples_per_channel=1,
                                 timeout=self.channel_map.timing.read_timeout_s)
            backlog = int(self._ai.in_stream.avail_samp_per_chan)
        except Exception as err:
            self._safe_quietly()
            raise self._translate(err, "read") from None
        names = self.channel_map.input_names
        if len(names) == 1:
            values = [float(data[0])]
        else:
            values = [float(row[0]) for row in data]
        if len(values) != len(names):
            self._safe_quietly()
            raise DaqError(f"read returned {len(values)} channels (expected {len(names)})",
                           code="io")
        self._index += 1
        if backlog > self.channel_map.timing.max_backlog_samples:
            self._safe_quietly()
            raise DaqError(f"control loop late at sample {self._index}: {backlog} samples "
                           f"unread after the read (allowed: "
                           f"{self.channel_map.timing.max_backlog_samples}); safe values "
                           f"written", code="late")
        return Sample(index=self._index, time_ns=self._index * self.channel_map.timing.period_ns,
                      volts=dict(zip(names, values, strict=True)), backlog=backlog)

    def samples_available(self) -> int | None:
        """Samples per channel acquired and not yet read (``in_stream.avail_samp_per_chan``);
        ``None`` when the card cannot say (the next :meth:`read` reports the error)."""
        try:
            return int(self._ai.in_stream.avail_samp_per_chan) if self._open else None
        except Exception:  # noqa: BLE001 - read() raises it, translated, with the safe values
            return None

    def write(self, outputs: Mapping[str, float]) -> None:
        """Write every analog output [V] (validated; refused values write the safe ones)."""
        self._require_open("write")
        values = self._output_volts(outputs)
        try:
            self._write_ao(values)
        except Exception as err:
            self._safe_quietly()
            raise self._translate(err, "write") from None

    def write_safe(self) -> None:
        """Analog outputs to their safe values and enables off; tries both, then raises."""
        first: DaqError | None = None
        if self._ao is not None:
            try:
                self._write_ao([ao.safe_V for ao in self.channel_map.outputs])
            except Exception as err:
                first = self._translate(err, "write_safe (analog outputs)")
        self._enabled = False
        if self._do is not None:
            try:
                self._write_lines()
            except Exception as err:
                first = first or self._translate(err, "write_safe (enable lines)")
        if first is not None:
            raise first

    def set_enable(self, enabled: bool) -> None:
        """Enable lines to their enabled (or disabled) levels."""
        self._require_open("set_enable")
        self._enabled = bool(enabled)
        try:
            self._write_lines()
        except Exception as err:
            self._enabled = False
            raise self._translate(err, "set_enable") from None

    def pet_watchdog(self) -> None:
        """Reset the device watchdog timer and toggle the heartbeat line."""
        self._require_open("pet_watchdog")
        try:
            if self._wd is not None:
                self._wd.reset_timer()
            if self.channel_map.heartbeat_line is not None and self._do is not None:
                self._heartbeat = not self._heartbeat
                self._write_lines()
        except Exception as err:
            self._safe_quietly()
            raise self._translate(err, "pet_watchdog") from None

    def clear_watchdog_expiration(self) -> None:
        """Unlock the lines after a device watchdog expiry (``WatchdogTask.clear_expiration``)."""
        if self._wd is not None:
            try:
                self._wd.clear_expiration()
            except Exception as err:
                raise self._translate(err, "clear_watchdog_expiration") from None

    # ------------------------------------------------------------------ internals
    def _new_task(self, kind: str) -> Any:
        name = f"{self._prefix}_{self.channel_map.circuit}_{kind}"
        factory = self._task_factory or self._nd.Task
        return factory(name)

    def _new_watchdog(self) -> Any:
        cmap = self.channel_map
        name = f"{self._prefix}_{cmap.circuit}_watchdog"
        if self._watchdog_factory is not None:
            return self._watchdog_factory(cmap.device, name, cmap.watchdog.timeout_s)
        return self._nd.system.WatchdogTask(cmap.device, task_name=name,
                                            timeout=cmap.watchdog.timeout_s)

    def _write_ao(self, values: list[float]) -> None:
        data: Any = values[0] if len(values) == 1 else list(values)
        self._ao.write(data, auto_start=True)

    def _write_lines(self) -> None:
        hb = self.channel_map.watchdog.heartbeat
        levels = [self._heartbeat if line.name == hb else line.level(self._enabled)
                  for line in self.channel_map.digital]
        data: Any = levels[0] if len(levels) == 1 else levels
        self._do.write(data, auto_start=True)

    def _safe_quietly(self) -> None:
        try:
            self.write_safe()
        except DaqError:
            pass

    def _translate(self, err: BaseException, where: str) -> DaqError:
        """A :class:`DaqError` for an exception of ``nidaqmx`` (or of a fake task)."""
        nd = self._nd
        errors = getattr(nd, "errors", None)
        not_found = tuple(t for t in (getattr(errors, "DaqNotFoundError", None),
                                      getattr(errors, "DaqNotSupportedError", None)) if t)
        if not_found and isinstance(err, not_found):
            return DaqError(f"{where}: the NI-DAQmx driver is not available ({err}): "
                            f"{INSTALL_HINT}", code="driver")
        code = _code(err)
        cmap = self.channel_map
        if code == _WATCHDOG_TIMER_NOT_SUPPORTED:
            return DaqError(
                f"{where}: device {cmap.device} has no watchdog timer (NI-DAQmx error "
                f"{code}; E Series boards such as the 6025E have none): set watchdog."
                f"device_timer: false in {cmap.source} and wire the external watchdog relay "
                f"on the heartbeat line", code="watchdog")
        if code == _WRITE_FAILED_BECAUSE_WATCHDOG_EXPIRED:
            return DaqError(f"{where}: the device watchdog expired (NI-DAQmx error {code}); "
                            f"the enables are at their expiration states "
                            f"(clear_watchdog_expiration() before re-arming)", code="watchdog")
        if code in (_INVALID_DEVICE_ID, _PHYSICAL_CHAN_DOES_NOT_EXIST):
            return DaqError(f"{where}: device {cmap.device!r} or one of its channels does not "
                            f"exist (NI-DAQmx error {code}); check the device name in MAX "
                            f"and {cmap.source}: {err}", code="config")
        if code == SAMPLES_NO_LONGER_AVAILABLE:
            return overrun_error(where)
        if code == SAMPLES_NOT_YET_AVAILABLE:
            return read_timeout_error(where, cmap.timing.read_timeout_s)
        if where == "open":
            return DaqError(f"open: NI-DAQmx refused the configuration of {cmap.source}: "
                            f"{err}", code="config")
        return DaqError(f"{where}: NI-DAQmx error: {err}", code="io")
