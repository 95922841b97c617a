"""The interface between the DAQ node and an acquisition backend (real card or simulation).

Everything a backend sees and returns is in volts, keyed by signal name
(:mod:`hydro_daq.signals`); calibration to engineering units and the safety decisions
happen above it. One control cycle of the node is::

    sample = backend.read()                   # blocks until the next sample (real card)
    units = calibration.to_units(sample.volts)
    decision = supervisor.step(sample.time_ns, volts=sample.volts, units=units,
                               command=latest_command)
    backend.write(calibration.to_volts(decision.outputs))
    backend.set_enable(decision.enable)
    backend.pet_watchdog()                    # from the loop itself, never from a timer

and on any error the node calls ``write_safe()`` (and ``close()`` when it shuts down,
which writes the safe values itself first).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import TracebackType

from hydro_daq.channels import ChannelMap
from hydro_daq.errors import DaqError

__all__ = ["Sample", "DaqBackend"]


@dataclass(frozen=True)
class Sample:
    """One hardware-timed sample of every analog input.

    Attributes
    ----------
    index : int
        Sample number since ``open()`` (0, 1, 2, ...), counted on the sample clock.
    time_ns : int
        ``index * period`` [ns] on the sample clock's grid (``k * 1_000_000`` at 1 kHz).
    volts : Mapping[str, float]
        Input voltage by signal name, in the channel map's order [V].
    backlog : int
        Samples still unread in the buffer after this one (0 = the loop is on time).
    """

    index: int
    time_ns: int
    volts: Mapping[str, float]
    backlog: int = 0


class DaqBackend(abc.ABC):
    """A card (or its simulation) as the node uses it.

    Parameters
    ----------
    channel_map
        The channels to open.

    Notes
    -----
    ``open()`` leaves every analog output at its safe value and every enable line
    disabled; ``close()`` writes the same before releasing anything, always, also after
    an error. ``write`` refuses a set of outputs that is not exactly the map's analog
    outputs, or a value that is not finite or outside the channel's range, and writes
    the safe values before raising.
    """

    def __init__(self, channel_map: ChannelMap) -> None:
        self.channel_map = channel_map
        self._open = False

    # ------------------------------------------------------------------ interface
    @abc.abstractmethod
    def open(self) -> None:
        """Reserve the hardware; outputs at their safe values, enables off, sampling started."""

    @abc.abstractmethod
    def read(self) -> Sample:
        """One sample of every input channel [V] (the real card blocks until it is taken)."""

    @abc.abstractmethod
    def write(self, outputs: Mapping[str, float]) -> None:
        """Set every analog output [V], by signal name."""

    @abc.abstractmethod
    def write_safe(self) -> None:
        """Analog outputs to their safe values and enable lines off (best effort, never raises
        before it has tried every output)."""

    @abc.abstractmethod
    def set_enable(self, enabled: bool) -> None:
        """Switch the drive / valve-driver enable lines."""

    @abc.abstractmethod
    def pet_watchdog(self) -> None:
        """Reset the hardware watchdog (and toggle the heartbeat line); call once per cycle."""

    @abc.abstractmethod
    def close(self) -> None:
        """Write the safe values, then release the hardware; safe to call twice."""

    @abc.abstractmethod
    def clear_watchdog_expiration(self) -> None:
        """Unlock outputs after the hardware watchdog expired (before re-arming)."""

    def samples_available(self) -> int | None:
        """Samples acquired and not yet read, for a loop that waits for the card without
        blocking in :meth:`read` (samples available, then read); ``None``: this backend
        cannot tell (the simulation, paced by the caller; a card in error)."""
        return None

    # ------------------------------------------------------------------ helpers
    @property
    def is_open(self) -> bool:
        """True between ``open()`` and ``close()``."""
        return self._open

    def _require_open(self, what: str) -> None:
        if not self._open:
            raise DaqError(f"{what}: the backend is not open (call open() first)", code="state")

    def _output_volts(self, outputs: Mapping[str, float]) -> list[float]:
        """Validate ``outputs`` against the map; the values in channel order [V].

        Writes the safe values, then raises :class:`DaqError` for a missing or unknown
        channel, a non-finite value, or a value outside the channel's ``range_V``.
        """
        names = self.channel_map.output_names
        problem = None
        unknown = [k for k in outputs if k not in names]
        missing = [n for n in names if n not in outputs]
        if unknown:
            problem = f"unknown output {unknown[0]!r} (outputs: {', '.join(names)})"
        elif missing:
            problem = f"output {missing[0]!r} is missing (every output must be given: " \
                      f"{', '.join(names)})"
        values: list[float] = []
        if problem is None:
            for ch in self.channel_map.outputs:
                v = float(outputs[ch.name])
                lo, hi = ch.range_V
                if not math.isfinite(v) or not lo <= v <= hi:
                    problem = (f"output {ch.name} = {v!r} V is out of range "
                               f"(allowed: finite, {lo:g} to {hi:g} V)")
                    break
                values.append(v)
        if problem is not None:
            self.write_safe()
            raise DaqError(f"write refused, safe values written: {problem}", code="output")
        return values

    def __enter__(self) -> DaqBackend:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
