"""Records to a bag without ROS: a simulated run as the graph would have recorded it.

:func:`write_records_bag` turns 1 kHz SI records (``hydro simulate``'s, or any with the
channels of :data:`hydro_msgs_py.channels.CHANNELS`) into a rosbag2 bag (version 9,
MCAP, the Jazzy typestore) with the graph's topics and messages: per sample one
``sensor_msgs/JointState`` or ``sensor_msgs/FluidPressure`` per topic, its
``header.stamp`` the sample time and its log time the same, and one
``diagnostic_msgs/DiagnosticArray`` at the end. Messages are serialized by rosbags'
typestore (``serialize_cdr``), so no rclpy is needed; reading the bag back with
:func:`hydro_analysis.records.records_from_bag` gives the same channels.

What differs from a graph's recording: no ``/clock``, no lockstep reference lead (the
reference has the samples of the records only), log time = stamp, and a JointState
carries only the joints and arrays the channels give (the truth's rod force, the spool
velocity and the pressure variances are not in the records: NaN, absent or 0).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hydro_bag.format import BagError, jazzy_typestore
from hydro_bag.writer import BagWriter
from hydro_msgs_py import topics as tp
from hydro_msgs_py.channels import Channel, channels_for
from hydro_msgs_py.units import NS_PER_S

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["write_records_bag", "diagnostics_of_meta"]

_ARRAYS = ("position", "velocity", "effort")


def diagnostics_of_meta(meta: Mapping[str, Any]) -> dict[str, dict[str, str]]:
    """The last diagnostics a graph's controller and estimator would have published, from
    the ``meta`` of :func:`hydro_experiments.simulate.simulate` (``law_status``,
    ``estimator_health``); ``{}`` for records without them."""
    out: dict[str, dict[str, str]] = {}
    for node, key in (("hydro/controller", "law_status"), ("hydro/estimator",
                                                          "estimator_health")):
        values = meta.get(key)
        if isinstance(values, Mapping):
            out[node] = {str(k): str(v) for k, v in values.items()}
    return out


class _Topic:
    """The channels of one topic and how they fill its message."""

    def __init__(self, topic: str, channels: list[Channel], records: Mapping[str, Any],
                 n: int) -> None:
        self.topic = topic
        self.msgtype = tp.TOPIC_TYPES[topic]
        fields: dict[str, NDArray[np.float64]] = {}
        for ch in channels:  # a field two channels share (u = n2_cmd) is written once
            if ch.field not in fields:
                fields[ch.field] = np.asarray(records[ch.name], dtype=float)[:n] + ch.offset
        # joints (and arrays) the run has: a reference is a position or a drive voltage
        self.fields = {f: v for f, v in fields.items() if np.any(np.isfinite(v))}
        self.joints = list(dict.fromkeys(f.split("/")[0] for f in self.fields if "/" in f))
        self.arrays = [a for a in _ARRAYS if any(f.endswith("/" + a) for f in self.fields)]
        values = list(self.fields.values())
        self.present = np.any(np.isfinite(np.vstack(values)), axis=0) if values else \
            np.zeros(n, dtype=bool)

    def message(self, store: Typestore, k: int, header: Any) -> Any:
        """The message of sample ``k`` (its ``header`` built by the caller)."""
        if self.msgtype == "sensor_msgs/msg/FluidPressure":
            return store.types[self.msgtype](header=header,
                                             fluid_pressure=float(self.fields["fluid_pressure"][k]),
                                             variance=0.0)
        arrays = {a: np.array([self.fields[f"{j}/{a}"][k] if f"{j}/{a}" in self.fields
                               else np.nan for j in self.joints])
                  if a in self.arrays else np.empty(0) for a in _ARRAYS}
        return store.types[self.msgtype](header=header, name=list(self.joints), **arrays)


def _frame_id(topic: str, msgtype: str) -> str:
    """The graph's ``header.frame_id``: the chamber's name for a pressure (the topic's
    second-last element: ``chamber_a``, ``supply``), else the cylinder frame."""
    if msgtype == "sensor_msgs/msg/FluidPressure":
        return topic.rstrip("/").split("/")[-2]
    return tp.FRAME_ID


def write_records_bag(records: Mapping[str, Any], path: str | os.PathLike[str], *,
                      mode: str | None = None, start_ns: int = 0,
                      diagnostics: Mapping[str, Mapping[str, Any]] | None = None,
                      typestore: Typestore | None = None) -> Path:
    """Write records as the graph's bag (see the module docstring).

    Parameters
    ----------
    records
        ``t`` [s], shape (N,), on the 1 kHz grid, and the drive's channels
        (:func:`~hydro_msgs_py.channels.channels_for`; the truth channels all or none),
        SI, shape (N,); NaN samples are not written (a dropped sample). ``meta["mode"]``
        gives the drive unless ``mode`` does.
    path
        The bag directory to create (must not exist).
    start_ns
        Stamp of sample 0 [ns]; sample k is stamped ``start_ns + round(t_k * 1e9)``.
    diagnostics
        Last diagnostics values per node (``{"hydro/controller": {"saturated": 0}}``),
        written as one DiagnosticArray at the last sample; default
        :func:`diagnostics_of_meta` of ``records["meta"]``.

    Returns
    -------
    Path
        The bag directory.

    Raises
    ------
    BagError
        A channel of the drive is missing (named), ``t`` is not on the 1 kHz grid, or the
        bag cannot be written.
    """
    meta = records.get("meta", {}) or {}
    mode = str(mode or meta.get("mode", ""))
    every = channels_for(mode)
    truth = [c.name for c in every if c.truth]
    has_truth = any(name in records for name in truth)
    missing = [c.name for c in every if c.name not in records and (has_truth or not c.truth)]
    if missing:
        raise BagError(f"the records lack the {mode} channel(s) {', '.join(missing)} "
                       f"(truth channels: all of {', '.join(truth)} or none)")
    t = np.asarray(records["t"], dtype=float)
    n = t.size
    stamps = int(start_ns) + np.rint(t * NS_PER_S).astype(np.int64)
    period = tp.SAMPLE_PERIOD_NS
    if n < 1 or np.any((stamps - stamps[0]) % period) or np.any(np.diff(stamps) <= 0):
        raise BagError(f"records' t must be increasing samples of the {period} ns grid")
    by_topic: dict[str, list[Channel]] = {}
    for ch in channels_for(mode, truth=has_truth):
        by_topic.setdefault(ch.topic, []).append(ch)
    topics = [_Topic(topic, chans, records, n) for topic, chans in by_topic.items()]
    store = typestore if typestore is not None else jazzy_typestore()
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    diag = diagnostics_of_meta(meta) if diagnostics is None else diagnostics
    path = Path(path)
    with BagWriter(path, typestore=store, flush_every=1 << 30) as bag:
        for topic in topics:
            bag.add_topic(topic.topic, topic.msgtype)
        for k in range(n):
            ns = int(stamps[k])
            stamp = Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)
            for topic in topics:
                if topic.present[k]:
                    header = Header(stamp=stamp, frame_id=_frame_id(topic.topic, topic.msgtype))
                    msg = topic.message(store, k, header)
                    bag.write(topic.topic, ns, store.serialize_cdr(msg, topic.msgtype))
        if diag:
            _write_diagnostics(bag, store, int(stamps[-1]), diag, Header, Time)
    return path


def _write_diagnostics(bag: BagWriter, store: Typestore, ns: int,
                       diagnostics: Mapping[str, Mapping[str, Any]], Header: Any,
                       Time: Any) -> None:
    """One DiagnosticArray stamped ``ns``, a status (level OK) per node."""
    msgtype = tp.TOPIC_TYPES[tp.DIAGNOSTICS]
    Status = store.types["diagnostic_msgs/msg/DiagnosticStatus"]
    KeyValue = store.types["diagnostic_msgs/msg/KeyValue"]
    status = [Status(level=Status.OK, name=str(name), message="simulated run",
                     hardware_id="", values=[KeyValue(key=str(k), value=str(v))
                                             for k, v in values.items()])
              for name, values in diagnostics.items()]
    array = store.types[msgtype](header=Header(stamp=Time(sec=ns // NS_PER_S,
                                                          nanosec=ns % NS_PER_S),
                                               frame_id=""), status=status)
    bag.add_topic(tp.DIAGNOSTICS, msgtype)
    bag.write(tp.DIAGNOSTICS, ns, store.serialize_cdr(array, msgtype))
