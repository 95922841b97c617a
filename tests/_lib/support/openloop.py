"""An open-loop run of the plant for filter tests: a 1 Hz sine on the drive (plain
Python, no rclpy)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from hydro_plant.linear import pump_offset_speeds
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant
from hydro_plant.sensors import SensorModel

__all__ = ["sine_run"]


def sine_run(params: RigParams, mode: str, steps: int, *, seed: int = 3,
             corrupt: Callable[[int, np.ndarray], np.ndarray] | None = None
             ) -> Iterator[tuple[int, Plant, np.ndarray, Any]]:
    """Yield ``(k, plant, z, u_prev)`` per sample: the plant before its step, the
    measured ``z = [x mm, p_A MPa, p_B MPa]`` (``corrupt(k, z)`` applied) and the drive
    input of the last sample (pump speeds [rev/s] around the offset speeds of a 12 MPa
    pressure sum, 2 rev/s of sine; or 0.3 V of spool sine); the plant steps after the
    caller has used them."""
    plant = Plant(params, mode)
    sensors = SensorModel(params, seed=seed)
    n1o, n2o = pump_offset_speeds(params, 12.0, p_static=params.static_load_pressure_MPa)
    g = params.cylinder.gamma
    u_prev: Any = np.zeros(2) if mode == "pump" else 0.0
    for k in range(steps):
        z = sensors.measure(plant.state)[:3].copy()
        if corrupt is not None:
            z = corrupt(k, z)
        yield k, plant, z, u_prev
        s = math.sin(2 * math.pi * 1.0 * k * 1e-3)
        if mode == "pump":
            u_prev = np.array([n1o + (g - 1) * 2.0 * s, n2o + 2.0 * s])
            plant.step(u_prev)
        else:
            u_prev = 0.3 * s
            plant.step((u_prev,))
