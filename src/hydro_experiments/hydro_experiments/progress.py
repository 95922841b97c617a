"""Progress of a run on the graph, fed by the sample time: a bar or two lines.

``hydro launch`` and ``hydro experiment`` pass :meth:`SampleProgress.update` to
:func:`hydro_experiments.launch.launch`, which calls it with the source's sample count
(read from the plant's or DAQ bridge's statistics file, written with every
diagnostics), so the loop's processes get no extra subscriber. On a terminal the
progress is a ``tqdm`` bar in samples (rate in samples/s, time left at that rate);
otherwise one line when the run starts and one when it ends, so a log stays short.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

from tqdm import tqdm

from hydro_msgs_py.topics import SAMPLE_PERIOD_NS

__all__ = ["SampleProgress", "samples_of", "sample_progress"]


def samples_of(duration_s: float) -> int:
    """Samples of a run of ``duration_s`` [s] on the 1 kHz grid."""
    return int(round(duration_s * 1e9 / SAMPLE_PERIOD_NS))


class SampleProgress:
    """The progress of one run (context manager: closed at the end).

    Parameters
    ----------
    label
        What runs (``launch``, ``run 1/2 step``), the bar's prefix.
    duration_s
        The run's length [s] of sample time; the bar's total is that many samples.
    stream
        Where it writes (default ``sys.stderr``).
    bar
        A ``tqdm`` bar (default: when ``stream`` is a terminal), else start/end lines.
    """

    def __init__(self, label: str, duration_s: float, *, stream: TextIO | None = None,
                 bar: bool | None = None) -> None:
        self.label = label
        self.total = samples_of(duration_s)
        self.stream = stream if stream is not None else sys.stderr
        self.samples = 0
        self._closed = False
        self._start = time.monotonic()
        use_bar = self.stream.isatty() if bar is None else bar
        self._bar: tqdm | None = (
            tqdm(total=self.total, desc=label, unit=" samples", unit_scale=True,
                 file=self.stream, dynamic_ncols=True, leave=True) if use_bar else None)
        if self._bar is None:
            self._line(f"started, {self.total} samples ({duration_s:g} s of sample time)")

    def _line(self, text: str) -> None:
        print(f"{self.label}: {text}", file=self.stream, flush=True)

    def update(self, samples: int) -> None:
        """The source has sent ``samples`` samples so far (never goes back)."""
        if samples <= self.samples:
            return
        if self._bar is not None:
            if self.samples == 0:
                self._bar.reset(total=self.total)  # rate and time left from the 1st sample
            self._bar.update(min(samples, self.total) - min(self.samples, self.total))
        self.samples = samples

    def close(self) -> None:
        """End the bar, or write the end line (samples, wall time, rate); once."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            return
        wall = time.monotonic() - self._start
        self._line(f"ended, {self.samples} of {self.total} samples in {wall:.1f} s "
                   f"({self.samples / max(wall, 1e-9):.0f} samples/s)")

    def __enter__(self) -> SampleProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextmanager
def sample_progress(label: str, duration_s: float, *, enabled: bool = True
                    ) -> Iterator[Callable[[int], None] | None]:
    """A :class:`SampleProgress` for one run, as the ``progress`` callable
    :func:`~hydro_experiments.launch.launch` takes (``None`` when not ``enabled``)."""
    if not enabled:
        yield None
        return
    with SampleProgress(label, duration_s) as bar:
        yield bar.update
