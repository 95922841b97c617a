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

:func:`simulate` returns 1 kHz records in SI (m, m/s, Pa gauge, rad/s, V, N), one array
per channel of :data:`hydro_msgs_py.channels.CHANNELS` (the layout of a bag's records);
:func:`save` writes them as ``.npz``.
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

from hydro_analysis.runconfig import RunConfig
from hydro_controller.laws import make_law
from hydro_estimator import make_estimator
from hydro_msgs_py.channels import channels_for, model_scale
from hydro_msgs_py.units import Wire
from hydro_plant.params import params_to_yaml
from hydro_plant.plant import Plant
from hydro_plant.sensors import SensorModel

__all__ = ["simulate", "save", "load"]

Array = NDArray[np.float64]


def simulate(config: RunConfig, *, progress: bool | None = None) -> dict[str, Any]:
    """Run the loop for ``config.duration`` and return the records (SI arrays + ``meta``).

    Parameters
    ----------
    progress
        Show a progress bar; default: when stderr is a terminal.

    Returns
    -------
    dict
        ``t`` and every channel of the drive, truth included
        (:func:`hydro_msgs_py.channels.channels_for`; the same layout as
        :func:`hydro_analysis.records.records_from_bag`), each shape (steps,) in SI;
        ``meta`` (dict). The measured channels are the sensor model's readings the
        plant node publishes (``n1_meas``, ``n2_meas`` with the speed noise;
        ``spool_meas``); ``x_ref`` is NaN in an open-loop run, ``u_ref`` in a closed one.
    """
    mode, n, dt = config.mode, config.steps, config.dt
    params = config.params
    plant = Plant(params, mode, dt=dt, p_sum=config.law.p_sum, changes=config.changes)
    sensors = SensorModel(params, seed=config.seed)
    estimator = make_estimator(params, mode, config.estimator)
    law = make_law(params, mode, config.law)
    t = np.arange(n) * dt
    reference = config.reference(t)
    channels = channels_for(mode)
    # one column per channel, in the models' thesis units (mm, MPa, rev/s, V, N)
    col = {c.name: i for i, c in enumerate(channels)}
    rec = np.full((n, len(channels)), np.nan)
    pump = mode == "pump"
    closed = config.reference.unit == "mm"
    rec[:, col["x_ref" if closed else "u_ref"]] = reference  # as the reference node publishes it
    state_cols = [col[k] for k in ("x", "v", "p_a", "p_b")]
    meas_cols = [col[k] for k in ("x_meas", "p_a_meas", "p_b_meas")]
    if pump:
        drive_state = [col["n1"], col["n2"]]  # model state 5, 6: pump speeds [rev/s]
        drive_meas = [col["n1_meas"], col["n2_meas"]]  # sensor channels aux0, aux1
        command_cols = [col["n1_cmd"], col["n2_cmd"]]
    else:
        drive_state = [col["spool"]]  # model state 5: spool position [V]
        drive_meas = [col["spool_meas"]]  # sensor channel aux0
        command_cols = [col["u"]]
        i_ps, i_ps_meas = col["p_s"], col["p_s_meas"]
    i_xh, i_vh, i_fh = col["x_hat"], col["v_hat"], col["f_load_hat"]
    i_pah, i_pbh = col["p_a_hat"], col["p_b_hat"]
    u_prev: Any = np.zeros(2) if pump else 0.0
    show = sys.stderr.isatty() if progress is None else progress
    wire_ref = Wire.length_mm if closed else float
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
        row[state_cols] = state[0:4]
        row[meas_cols] = z[0:3]
        row[drive_meas] = z[4:4 + len(drive_meas)]
        row[drive_state] = state[5:5 + len(drive_state)]
        row[i_xh] = est.x
        row[i_vh] = est.v
        row[i_fh] = est.p_load * area_b  # the estimate's load force A_B p_L [N]
        row[i_pah] = est.p_a
        row[i_pbh] = est.p_b
        if pump:
            u_prev = np.array([Wire.speed_rev_s(command[0]), Wire.speed_rev_s(command[1])])
            row[command_cols] = command
            plant.step(u_prev)
        else:
            row[i_ps] = state[4]
            row[i_ps_meas] = z[3]
            u_prev = float(command)
            row[command_cols] = u_prev
            plant.step((u_prev,))
    if pump:
        rec[:, col["u"]] = rec[:, col["n2_cmd"]]  # the loop's command is pump 2's speed
    out: dict[str, Any] = {"t": t}
    for c in channels:
        out[c.name] = rec[:, col[c.name]] * model_scale(c)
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
