"""The offline closed loop: plant, sensors, estimator, control law and reference at 1 kHz.

The same step functions the nodes call, in one Python loop, without ROS — the engine
of tests, batch studies and benchmarks. Sample ``k`` (time ``t_k = k dt``):

1. the transducers read the plant state: ``z_k`` (plant node);
2. the filter predicts with ``u_{k-1}`` and updates with ``z_k`` (estimator node; the
   first sample starts the filter at ``z_0``);
3. the law computes ``u_k`` from ``x_ref(t_k)`` and the estimate (controller node;
   reference node);
4. the plant advances to ``t_{k+1}`` with ``u_k`` held (plant node).

Every value that crosses a topic in the graph passes here through the same SI round
trip (:class:`hydro_msgs_py.units.Wire`), so a lockstep graph run and this loop compute
the same numbers.

:func:`simulate` returns 1 kHz records in SI (m, m/s, Pa gauge, rad/s, V); :func:`save`
writes them as ``.npz``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hydro_controller.laws import make_law
from hydro_estimator import make_estimator
from hydro_experiments.runconfig import RunConfig
from hydro_msgs_py.units import M_PER_MM, PA_PER_MPA, RAD_S_PER_REV_S, Wire
from hydro_plant.params import params_to_yaml
from hydro_plant.plant import Plant
from hydro_plant.sensors import SensorModel

__all__ = ["simulate", "save", "load", "CHANNELS"]

Array = NDArray[np.float64]
# record channel -> factor from thesis units to SI
CHANNELS = {
    "x_ref": M_PER_MM, "x": M_PER_MM, "x_meas": M_PER_MM, "x_hat": M_PER_MM,
    "v": M_PER_MM, "v_hat": M_PER_MM,
    "p_a": PA_PER_MPA, "p_b": PA_PER_MPA, "p_s": PA_PER_MPA,
    "p_a_meas": PA_PER_MPA, "p_b_meas": PA_PER_MPA, "p_s_meas": PA_PER_MPA,
    "p_a_hat": PA_PER_MPA, "p_b_hat": PA_PER_MPA,
    "n1": RAD_S_PER_REV_S, "n2": RAD_S_PER_REV_S, "n1_cmd": RAD_S_PER_REV_S,
    "n2_cmd": RAD_S_PER_REV_S, "spool": 1.0, "u": 1.0, "reference": 1.0,
}


def simulate(config: RunConfig, *, progress: bool | None = None) -> dict[str, Any]:
    """Run the loop for ``config.duration`` and return the records (SI arrays + ``meta``).

    Parameters
    ----------
    progress
        Show a progress bar; default: when stderr is a terminal.

    Returns
    -------
    dict
        ``t`` and the ``CHANNELS`` of the drive (pump: ``n1, n2`` actual speeds,
        ``n1_cmd, n2_cmd`` commands, ``u = n2_cmd``; valve: ``spool`` actual position,
        ``u`` the spool command [V], ``p_s``), each shape (steps,); ``meta`` (dict).
    """
    mode, n, dt = config.mode, config.steps, config.dt
    params = config.params
    plant = Plant(params, mode, dt=dt, p_sum=config.law.p_sum)
    sensors = SensorModel(params, seed=config.seed)
    estimator = make_estimator(params, mode, config.estimator)
    law = make_law(params, mode, config.law)
    t = np.arange(n) * dt
    reference = config.reference(t)
    # thesis units; columns: 0-4 state x v p_a p_b p_s, 5-8 measured x p_a p_b p_s,
    # 9-12 estimate x v p_a p_b, 13-14 drive states (n1 n2 | spool rate), 15-16 command
    rec = np.empty((n, 17))
    pump = mode == "pump"
    u_prev: Any = np.zeros(2) if pump else 0.0
    show = sys.stderr.isatty() if progress is None else progress
    wire_ref = Wire.length_mm if config.reference.unit == "mm" else float
    area_b = params.cylinder.area_b_mm2
    z_wire = np.zeros(3)
    for k in tqdm(range(n), disable=not show, unit="sample", unit_scale=True, mininterval=0.5,
                  desc=f"simulate {mode}"):
        state = plant.state
        z = sensors.measure(state)
        z_wire[0] = Wire.length_mm(z[0])
        z_wire[1] = Wire.pressure_mpa(z[1])
        z_wire[2] = Wire.pressure_mpa(z[2])
        est = estimator.step(z_wire, u_prev)
        command = law.command(wire_ref(reference[k]), Wire.length_mm(est.x),
                              Wire.length_mm(est.v), Wire.load_pressure_mpa(est.p_load, area_b))
        row = rec[k]
        row[0:5] = state[0:5]
        row[5:9] = z[0:4]
        row[9] = est.x
        row[10] = est.v
        row[11] = est.p_a
        row[12] = est.p_b
        row[13:15] = state[5:7]
        if pump:
            u_prev = np.array([Wire.speed_rev_s(command[0]), Wire.speed_rev_s(command[1])])
            row[15:17] = command
            plant.step(u_prev)
        else:
            u_prev = float(command)
            row[15] = u_prev
            row[16] = 0.0
            plant.step((u_prev,))
    out: dict[str, Any] = {"t": t}
    cols = {"x": 0, "v": 1, "p_a": 2, "p_b": 3, "x_meas": 5, "p_a_meas": 6, "p_b_meas": 7,
            "x_hat": 9, "v_hat": 10, "p_a_hat": 11, "p_b_hat": 12}
    for name, col in cols.items():
        out[name] = rec[:, col] * CHANNELS[name]
    out["x_ref"] = reference * M_PER_MM if config.reference.unit == "mm" else np.full(n, np.nan)
    out["reference"] = reference  # as the reference node publishes it: mm or V
    if pump:
        out["n1"] = rec[:, 13] * RAD_S_PER_REV_S
        out["n2"] = rec[:, 14] * RAD_S_PER_REV_S
        out["n1_cmd"] = rec[:, 15] * RAD_S_PER_REV_S
        out["n2_cmd"] = rec[:, 16] * RAD_S_PER_REV_S
        out["u"] = out["n2_cmd"]
    else:
        out["p_s"] = rec[:, 4] * PA_PER_MPA
        out["p_s_meas"] = rec[:, 8] * PA_PER_MPA
        out["spool"] = rec[:, 13]
        out["u"] = rec[:, 15]
    out["meta"] = _meta(config, estimator, law)
    return out


def _meta(config: RunConfig, estimator: Any, law: Any) -> dict[str, Any]:
    return {
        "mode": config.mode, "reference": config.reference_kind,
        "reference_signal": asdict(config.reference), "duration": config.duration,
        "dt": config.dt, "seed": config.seed, "options": config.options,
        "law": {**asdict(config.law), "poles": None if config.law.poles is None
                else [str(p) for p in config.law.poles]},
        "law_status": asdict(law.status),
        "estimator_health": {k: v for k, v in asdict(estimator.health).items() if k != "events"},
        "params_yaml": params_to_yaml(config.params),
    }


def save(records: dict[str, Any], path: str | Path) -> Path:
    """Write the records as ``.npz`` (``meta`` as a JSON string)."""
    path = Path(path)
    arrays = {k: v for k, v in records.items() if k != "meta"}
    np.savez(path, meta=np.array(json.dumps(records["meta"], default=str)), **arrays)
    return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")


def load(path: str | Path) -> dict[str, Any]:
    """Read records written by :func:`save`."""
    with np.load(path, allow_pickle=False) as data:
        out: dict[str, Any] = {k: data[k] for k in data.files if k != "meta"}
        out["meta"] = json.loads(str(data["meta"])) if "meta" in data.files else {}
    return out
