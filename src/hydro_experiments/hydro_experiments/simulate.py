"""The offline closed loop: plant, sensors, estimator, control law and reference at 1 kHz.

The same step functions the nodes call, in one loop, without ROS — the engine of tests,
batch studies and benchmarks. Most samples run in compiled calls of the same kernels
(:mod:`hydro_experiments.compiled_loop`); the first, each filter check, each coefficient
change and anything out of the ordinary run here in Python, bit for bit the same.
Sample ``k`` (time ``t_k = k dt``):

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
from hydro_estimator.common import Estimate
from hydro_experiments.compiled_loop import pump_samples, valve_samples
from hydro_msgs_py.channels import channels_for, model_scale
from hydro_msgs_py.units import Wire
from hydro_plant.model import N_STATES
from hydro_plant.params import params_to_yaml
from hydro_plant.plant import Plant
from hydro_plant.sensors import SensorModel

__all__ = ["simulate", "save", "load"]

Array = NDArray[np.float64]


def simulate(config: RunConfig, *, progress: bool | None = None,
             compiled_loop: bool = True) -> dict[str, Any]:
    """Run the loop for ``config.duration`` and return the records (SI arrays + ``meta``).

    Parameters
    ----------
    progress
        Show a progress bar; default: when stderr is a terminal.
    compiled_loop
        Run the samples that need no Python in compiled calls
        (:mod:`hydro_experiments.compiled_loop`; with the compiled filter backend); False:
        every sample in Python, the reference the compiled loop is tested against.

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
    pump = mode == "pump"
    closed = config.reference.unit == "mm"
    # per sample, whole rows (one store each); the channels are cut from them after the loop
    states = np.empty((n, N_STATES))  # the model state, thesis units (mm, MPa, rev/s, V)
    readings = np.empty((n, 6))  # the sensor model's channels
    estimates = np.empty((n, len(Estimate._fields)))
    commands = np.empty((n, 2 if pump else 1))
    u_prev: Any = np.zeros(2) if pump else 0.0
    show = sys.stderr.isatty() if progress is None else progress
    wire_ref = Wire.length_mm if closed else float
    length_mm, pressure_mpa, speed_rev_s = Wire.length_mm, Wire.pressure_mpa, Wire.speed_rev_s
    load_pressure_mpa = Wire.load_pressure_mpa
    area_b = params.cylinder.area_b_mm2
    compiled = compiled_loop and config.estimator.filter_backend == "compiled"
    records = (states, readings, estimates, commands)
    z_wire = np.zeros(3)
    k = 0
    with tqdm(total=n, disable=not show, unit="sample", unit_scale=True, mininterval=0.5,
              desc=f"simulate {mode}") as bar:
        while k < n:
            if compiled and estimator.initialised:
                ran, u_prev = _compiled_samples(k, n, plant, sensors, estimator, law, reference,
                                                closed, u_prev, records)
                bar.update(ran - k)
                k = ran
                if k >= n:
                    break
            # the sample in Python: the first, and those the compiled loop leaves (the
            # filter's checks, a coefficient change, non-finite channels)
            state = plant.state
            states[k] = state
            z = sensors.measure(state)
            readings[k] = z
            z_wire[0] = length_mm(z[0])
            z_wire[1] = pressure_mpa(z[1])
            z_wire[2] = pressure_mpa(z[2])
            est = estimator.step(z_wire, u_prev)
            estimates[k] = est
            command = law.command(wire_ref(reference[k]), length_mm(est.x), length_mm(est.v),
                                  load_pressure_mpa(est.p_load, area_b))
            if pump:
                u_prev = np.array([speed_rev_s(command[0]), speed_rev_s(command[1])])
                commands[k] = command
                plant.step(u_prev)
            else:
                u_prev = float(command)
                commands[k, 0] = u_prev
                plant.step((u_prev,))
            k += 1
            bar.update(1)
    rec = _channel_columns(mode, closed, reference, states, readings, estimates, commands,
                           area_b)
    out: dict[str, Any] = {"t": t}
    for c in channels_for(mode):
        out[c.name] = rec[c.name] * model_scale(c)
    out["meta"] = _meta(config, estimator, law)
    return out


def _compiled_samples(k: int, n: int, plant: Plant, sensors: SensorModel, estimator: Any,
                      law: Any, reference: Array, closed: bool, u_prev: Any,
                      records: tuple[Array, ...]) -> tuple[int, Any]:
    """Samples from ``k`` on in one compiled call (:mod:`hydro_experiments.compiled_loop`),
    up to the next that needs Python; ``(`` the first sample not run, its predecessor's
    command as the Python loop keeps it ``)``."""
    change = plant.next_change()
    noise = sensors.noise_rows()
    stop = min(n, k + estimator.samples_before_check(), k + noise.shape[0],
               n if change is None else change)
    if stop <= k:
        return k, u_prev
    plant_args = plant.compiled_inputs()
    common = (reference, closed, plant.params.cylinder.area_b_mm2, estimator.gamma,
              *plant_args, noise, sensors.resolution)
    status = law.status
    if plant.mode == "pump":
        ran, clamped, saturated = pump_samples(
            k, stop, *common, *estimator.compiled_inputs(u_prev), law.step_args, *records)
        U = plant_args[1]
        u_prev = np.array([U[0], U[1]]) if ran > k else u_prev
    else:
        ran, u_prev, law.extending, law.previous, switches, clamped, saturated = valve_samples(
            k, stop, *common, *estimator.compiled_inputs(), float(u_prev), law.gains,
            law.extending, law.previous, law.step_args, *records)
        status.switches += switches
    done = ran - k
    status.steps += done
    status.reference_clamped += clamped
    status.saturated += saturated
    plant.stepped(done)
    sensors.skip(done)
    estimator.stepped(done)
    return ran, u_prev


def _channel_columns(mode: str, closed: bool, reference: Array, states: Array,
                     readings: Array, estimates: Array, commands: Array, area_b: float
                     ) -> dict[str, Array]:
    """Every channel of the drive (:func:`hydro_msgs_py.channels.channels_for`) in the
    models' thesis units, cut from the loop's rows (the reference of the other loop NaN)."""
    n = states.shape[0]
    est = {name: estimates[:, i] for i, name in enumerate(Estimate._fields)}
    rec = {"x": states[:, 0], "v": states[:, 1], "p_a": states[:, 2], "p_b": states[:, 3],
           "x_meas": readings[:, 0], "p_a_meas": readings[:, 1], "p_b_meas": readings[:, 2],
           "x_hat": est["x"], "v_hat": est["v"], "p_a_hat": est["p_a"], "p_b_hat": est["p_b"],
           "f_load_hat": est["p_load"] * area_b,  # the estimate's load force A_B p_L [N]
           # as the reference node publishes it
           "x_ref": reference if closed else np.full(n, np.nan),
           "u_ref": np.full(n, np.nan) if closed else reference}
    if mode == "pump":
        rec.update(n1=states[:, 5], n2=states[:, 6],  # model state 5, 6: pump speeds [rev/s]
                   n1_meas=readings[:, 4], n2_meas=readings[:, 5],  # sensor channels aux0, 1
                   n1_cmd=commands[:, 0], n2_cmd=commands[:, 1],
                   u=commands[:, 1])  # the loop's command is pump 2's speed
    else:
        rec.update(spool=states[:, 5], spool_meas=readings[:, 4],  # model state 5, aux0 [V]
                   u=commands[:, 0], p_s=states[:, 4], p_s_meas=readings[:, 3])
    return {c.name: rec[c.name] for c in channels_for(mode)}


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
