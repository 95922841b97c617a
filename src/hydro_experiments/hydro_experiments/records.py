"""Records of a run from a bag: the same 1 kHz SI arrays the offline simulator returns.

Every hydro-servo message carries its sample time, so the topics of a bag are put on
one 1 kHz grid by header stamp (not by receive time); a sample a topic lacks is NaN
there, and :func:`records_from_bag` reports, per topic, the samples missing from the
grid (dropped by DDS or the recorder), duplicates and out-of-order stamps. Keys are those
of :func:`hydro_experiments.simulate.simulate` (``t``, ``x_ref``, ``x_meas``, ``x_hat``,
``v_hat``, pressures, ``u``, pump speeds or spool, and — simulated runs only — the
truth ``x``, ``v``, ``p_a``, ``p_b``), so analysis code takes either. A rig's bag has
no truth; its keys are simply absent.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydro_experiments.bag import TopicArrays, bag_info, check_stamps, read_arrays
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.units import AMBIENT_PA

__all__ = ["records_from_bag", "mode_of_topics"]

Array = NDArray[np.float64]
PERIOD = hi.SAMPLE_PERIOD_NS


def mode_of_topics(topics: set[str]) -> str:
    """``pump`` or ``valve`` from the topics of a bag."""
    if hi.PUMP_COMMAND in topics or hi.PUMP_SPEED in topics:
        return "pump"
    if hi.SPOOL_COMMAND in topics or hi.SPOOL_POSITION in topics:
        return "valve"
    raise HydroError(f"bag has neither pump nor valve topics (found: {', '.join(sorted(topics))})")


def _column(arrays: TopicArrays, field: str, index: NDArray[np.int64], n: int,
            scale: float = 1.0, offset: float = 0.0) -> Array:
    out = np.full(n, np.nan)
    values = arrays.fields.get(field)
    if values is None:
        return out
    keep = (index >= 0) & (index < n)
    # the first message of a stamp wins (resent samples are duplicates)
    idx = index[keep]
    vals = np.asarray(values, dtype=float)[keep]
    first = np.unique(idx, return_index=True)[1]
    out[idx[first]] = (vals[first] - offset) * scale
    return out


def records_from_bag(path: str | Path) -> dict[str, Any]:
    """Load a run's bag as 1 kHz SI records (see the module docstring).

    Returns
    -------
    dict
        Arrays of shape (N,) on the grid ``t = k * 1 ms`` from the first sample, and
        ``meta``: ``mode``, ``source`` (``sim`` when the truth topic is present),
        ``stamps`` (per topic: ``StampReport.to_dict()``), ``first_stamp_ns``.
    """
    info = bag_info(path)
    topics = {t.name for t in info.topics}
    mode = mode_of_topics(topics)
    data = read_arrays(path, [t for t in hi.topics_for_mode(mode) if t in topics
                              and t != hi.DIAGNOSTICS])
    stamped = {t: a for t, a in data.items() if a.stamp is not None and len(a)}
    if hi.ROD_POSITION not in stamped:
        raise HydroError(f"bag {str(path)!r} has no {hi.ROD_POSITION} samples")
    # the run's samples are the source's: the reference runs ahead of them (lockstep)
    rod = stamped[hi.ROD_POSITION].stamp
    first, last = int(rod.min()), int(rod.max())  # type: ignore[union-attr]
    n = (last - first) // PERIOD + 1
    idx = {t: ((a.stamp - first) // PERIOD).astype(np.int64)  # type: ignore[operator]
           for t, a in stamped.items()}
    reports = {t: check_stamps(a.stamp, first_ns=first, last_ns=last).to_dict()
               for t, a in stamped.items()}

    def col(topic: str, field: str, *, scale: float = 1.0, offset: float = 0.0) -> Array:
        if topic not in stamped:
            return np.full(n, np.nan)
        return _column(stamped[topic], field, idx[topic], n, scale, offset)

    rec: dict[str, Any] = {"t": np.arange(n) * (PERIOD * 1e-9)}
    rec["x_meas"] = col(hi.ROD_POSITION, "rod/position")
    rec["p_a_meas"] = col(hi.PRESSURE_A, "fluid_pressure", offset=AMBIENT_PA)
    rec["p_b_meas"] = col(hi.PRESSURE_B, "fluid_pressure", offset=AMBIENT_PA)
    rec["x_hat"] = col(hi.ESTIMATE, "rod/position")
    rec["v_hat"] = col(hi.ESTIMATE, "rod/velocity")
    rec["f_load_hat"] = col(hi.ESTIMATE, "rod/effort")
    rec["p_a_hat"] = col(hi.ESTIMATE_PRESSURE_A, "fluid_pressure", offset=AMBIENT_PA)
    rec["p_b_hat"] = col(hi.ESTIMATE_PRESSURE_B, "fluid_pressure", offset=AMBIENT_PA)
    ref_pos = col(hi.REFERENCE, "rod/position")
    ref_drive = col(hi.REFERENCE, "drive/position")
    open_loop = bool(np.any(np.isfinite(ref_drive)))
    rec["x_ref"] = np.full(n, np.nan) if open_loop else ref_pos
    rec["reference"] = ref_drive if open_loop else ref_pos * 1e3  # as published: V or mm
    if mode == "pump":
        rec["n1_meas"] = col(hi.PUMP_SPEED, "pump_1/velocity")
        rec["n2_meas"] = col(hi.PUMP_SPEED, "pump_2/velocity")
        rec["n1_cmd"] = col(hi.PUMP_COMMAND, "pump_1/velocity")
        rec["n2_cmd"] = col(hi.PUMP_COMMAND, "pump_2/velocity")
        rec["u"] = rec["n2_cmd"]
    else:
        rec["p_s_meas"] = col(hi.PRESSURE_SUPPLY, "fluid_pressure", offset=AMBIENT_PA)
        rec["spool_meas"] = col(hi.SPOOL_POSITION, "servo_valve/position")
        rec["u"] = col(hi.SPOOL_COMMAND, "servo_valve/position")
    truth = hi.SIM_STATE in stamped
    if truth:
        rec["x"] = col(hi.SIM_STATE, "rod/position")
        rec["v"] = col(hi.SIM_STATE, "rod/velocity")
        rec["p_a"] = col(hi.SIM_STATE, "chamber_a/effort")
        rec["p_b"] = col(hi.SIM_STATE, "chamber_b/effort")
        if mode == "pump":
            rec["n1"] = col(hi.SIM_STATE, "pump_1/velocity")
            rec["n2"] = col(hi.SIM_STATE, "pump_2/velocity")
        else:
            rec["p_s"] = col(hi.SIM_STATE, "supply/effort")
            rec["spool"] = col(hi.SIM_STATE, "servo_valve/position")
    else:  # a rig: the best knowledge of the drive states is what the drives report
        if mode == "pump":
            rec["n1"], rec["n2"] = rec["n1_meas"], rec["n2_meas"]
        else:
            rec["spool"] = rec["spool_meas"]
            rec["p_s"] = rec["p_s_meas"]
    rec["meta"] = {"mode": mode, "source": "sim" if truth else "rig", "open_loop": open_loop,
                   "first_stamp_ns": first, "samples": int(n), "stamps": reports,
                   "bag": str(path)}
    return rec
