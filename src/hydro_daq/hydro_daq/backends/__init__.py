"""Acquisition backends behind one interface (:class:`~hydro_daq.backends.base.DaqBackend`).

``sim`` simulates the rig at the card's terminals; ``nidaqmx`` drives the real card and
imports the ``nidaqmx`` package only when it is selected.
"""

from __future__ import annotations

from typing import Any

from hydro_daq.backends.base import DaqBackend, Sample
from hydro_daq.channels import ChannelMap
from hydro_plant.errors import ParameterError

__all__ = ["BACKENDS", "DaqBackend", "Sample", "make_backend"]

#: Names accepted by :func:`make_backend`.
BACKENDS = ("sim", "nidaqmx")


def make_backend(kind: str, channel_map: ChannelMap, **options: Any) -> DaqBackend:
    """The backend called ``kind`` (``"sim"`` or ``"nidaqmx"``) for ``channel_map``.

    ``options`` go to the backend's constructor (:class:`~hydro_daq.backends.sim.SimBackend`
    or :class:`~hydro_daq.backends.nidaqmx_backend.NidaqmxBackend`).
    """
    if kind == "sim":
        from hydro_daq.backends.sim import SimBackend

        return SimBackend(channel_map, **options)
    if kind == "nidaqmx":
        from hydro_daq.backends.nidaqmx_backend import NidaqmxBackend

        return NidaqmxBackend(channel_map, **options)
    raise ParameterError(f"backend = {kind!r} is not allowed (allowed: {', '.join(BACKENDS)})")
