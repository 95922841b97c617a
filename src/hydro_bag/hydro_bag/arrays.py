"""Per-topic numpy arrays of a bag, for analysis."""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from operator import attrgetter
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (
    Nodetype,
)

from hydro_bag.format import BagError
from hydro_bag.reader import BagMessage, BagReader
from hydro_msgs_py.cdr import CdrError, decode_fluid_pressure, decode_joint_state, header_stamp
from hydro_msgs_py.units import NS_PER_S

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


# --------------------------------------------------------------------------------------
# Arrays for analysis
# --------------------------------------------------------------------------------------

_NUMERIC = {
    "bool": np.bool_, "byte": np.uint8, "octet": np.uint8, "char": np.uint8,
    "uint8": np.uint8, "int8": np.int8, "int16": np.int16, "uint16": np.uint16,
    "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
    "float32": np.float32, "float64": np.float64,
}
_TIME_TYPES = {"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"}
_HEADER = "std_msgs/msg/Header"


@dataclass(frozen=True, eq=False)
class TopicArrays:
    """The messages of one topic as numpy arrays, in log-time order.

    Attributes
    ----------
    topic, msgtype : str
    log_time : ndarray of int64, shape (N,)
        Log (receive) time [ns].
    stamp : ndarray of int64, shape (N,), or None
        ``header.stamp`` [ns] if the type has a top-level ``std_msgs/Header``; the sample
        time on the 1 kHz grid for hydro-servo topics (see :func:`check_stamps`).
    fields : dict of str to ndarray
        Numeric fields by path (``/`` between nesting levels): scalars shape (N,),
        fixed arrays and constant-length sequences (N, k), variable-length float
        sequences NaN-padded (N, max k); ``builtin_interfaces`` times as int64 [ns].
        Parallel sequences of a message with a ``name`` string sequence (JointState) are
        split per name: ``"<name>/position"``, ``"<name>/velocity"``, ``"<name>/effort"``,
        shape (N,), NaN where a message lacks that name. Units are the topic's (SI).
    skipped : tuple of str
        Field paths not turned into arrays (strings, sequences of messages, empty
        sequences).
    """

    topic: str
    msgtype: str
    log_time: npt.NDArray[np.int64]
    stamp: npt.NDArray[np.int64] | None
    fields: dict[str, npt.NDArray[Any]]
    skipped: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.log_time.shape[0])


@dataclass
class _Plan:
    scalars: list[tuple[str, str, Any]] = field(default_factory=list)  # key, attr, dtype
    times: list[tuple[str, str]] = field(default_factory=list)
    arrays: list[tuple[str, str, Any]] = field(default_factory=list)   # fixed + sequences
    named: list[tuple[str, str, list[tuple[str, str, Any]]]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    header: bool = False


def _plan(store: Typestore, msgtype: str) -> _Plan:
    """How to turn messages of ``msgtype`` into arrays (walks the type's field tree)."""
    plan = _Plan()
    _plan_into(store, msgtype, "", "", plan, top=True)
    return plan


def _plan_into(store: Typestore, msgtype: str, key: str, attr: str, plan: _Plan,
               *, top: bool = False) -> None:
    _, fields = store.fielddefs[msgtype]
    names_attr: str | None = None
    detail: Any
    parallel: list[tuple[str, str, Any]] = []
    for name, (node, detail) in fields:
        k, a = f"{key}{name}", f"{attr}{name}"
        if node == Nodetype.BASE:
            if detail[0] in _NUMERIC:
                plan.scalars.append((k, a, _NUMERIC[detail[0]]))
            else:
                plan.skipped.append(k)
        elif node == Nodetype.NAME:
            if top and name == "header" and detail == _HEADER:
                plan.header = True
            elif detail in _TIME_TYPES:
                plan.times.append((k, a))
            else:
                _plan_into(store, detail, f"{k}/", f"{a}.", plan)
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (sub_node, sub_detail), _ = detail
            if sub_node == Nodetype.BASE and sub_detail[0] in _NUMERIC:
                entry = (k, a, _NUMERIC[sub_detail[0]])
                (parallel if node == Nodetype.SEQUENCE else plan.arrays).append(entry)
            elif (node == Nodetype.SEQUENCE and name == "name" and sub_node == Nodetype.BASE
                  and sub_detail[0] == "string"):
                names_attr = a
            else:
                plan.skipped.append(k)
        else:
            plan.skipped.append(k)
    if names_attr is not None and parallel:
        plan.named.append((key, names_attr, parallel))
    else:
        plan.arrays.extend(parallel)


def _stack(values: list[Any], dtype: Any) -> npt.NDArray[Any] | None:
    """(N, k) array of equal-length sequences, NaN-padded float64 if lengths differ."""
    n = len(values)
    lengths = np.fromiter(map(len, values), dtype=np.int64, count=n)
    if n == 0 or lengths.max() == 0:
        return None
    if (lengths == lengths[0]).all():
        return np.stack(values).astype(dtype, copy=False)
    out = np.full((n, int(lengths.max())), np.nan)
    for i, v in enumerate(values):
        out[i, : len(v)] = v
    return out


def _named_columns(msgs: list[Any], prefix: str, names_attr: str,
                   parallel: list[tuple[str, str, Any]], out: dict[str, npt.NDArray[Any]],
                   skipped: list[str]) -> None:
    """Split JointState-like parallel sequences into one (N,) column per name."""
    get_names = attrgetter(names_attr)
    names = [tuple(get_names(m)) for m in msgs]
    uniform = len(set(names)) == 1
    for key, attr, _ in parallel:
        field_name = key[len(prefix):]
        values = [attrgetter(attr)(m) for m in msgs]
        if uniform:
            stacked = _stack(values, np.float64)
            if stacked is not None and stacked.shape[1] == len(names[0]):
                for j, joint in enumerate(names[0]):
                    out[f"{prefix}{joint}/{field_name}"] = np.ascontiguousarray(stacked[:, j])
                continue
        columns: dict[str, npt.NDArray[np.float64]] = {}
        for i, (nm, v) in enumerate(zip(names, values, strict=True)):
            for j, joint in enumerate(nm[: len(v)]):
                if joint not in columns:
                    columns[joint] = np.full(len(msgs), np.nan)
                columns[joint][i] = v[j]
        if not columns:
            skipped.append(key)
        for joint, col in columns.items():
            out[f"{prefix}{joint}/{field_name}"] = col


def _to_arrays(topic: str, msgtype: str, store: Typestore, log_time: list[int],
               msgs: list[Any]) -> TopicArrays:
    plan = _plan(store, msgtype)
    n = len(msgs)
    out: dict[str, npt.NDArray[Any]] = {}
    skipped = list(plan.skipped)

    def times(attr: str) -> npt.NDArray[np.int64]:
        sec = np.fromiter((attrgetter(attr + ".sec")(m) for m in msgs), np.int64, count=n)
        nsec = np.fromiter((attrgetter(attr + ".nanosec")(m) for m in msgs), np.int64, count=n)
        return sec * NS_PER_S + nsec

    stamp = times("header.stamp") if plan.header else None
    for key, attr in plan.times:
        out[key] = times(attr)
    for key, attr, dtype in plan.scalars:
        get = attrgetter(attr)
        out[key] = np.fromiter((get(m) for m in msgs), dtype, count=n)
    for key, attr, dtype in plan.arrays:
        stacked = _stack([attrgetter(attr)(m) for m in msgs], dtype)
        if stacked is None:
            skipped.append(key)
        else:
            out[key] = stacked
    for prefix, names_attr, parallel in plan.named:
        _named_columns(msgs, prefix, names_attr, parallel, out, skipped)
    return TopicArrays(topic=topic, msgtype=msgtype,
                       log_time=np.asarray(log_time, dtype=np.int64), stamp=stamp,
                       fields=out, skipped=tuple(skipped))


# --------------------------------------------------------------------------------------
# The graph's two data types, decoded by hydro_msgs_py.cdr: the same values as rosbags'
# deserializer (tested), in a quarter of its time (29 us a message), which was half of
# reading a bag. Only the fields the arrays take are kept.
# --------------------------------------------------------------------------------------

class _Stamp(NamedTuple):
    sec: int
    nanosec: int


class _Header(NamedTuple):
    stamp: _Stamp


class _JointState(NamedTuple):
    header: _Header
    name: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _FluidPressure(NamedTuple):
    header: _Header
    fluid_pressure: float
    variance: float


def _joint_state(data: bytes) -> _JointState:
    _, names, position, velocity, effort = decode_joint_state(data)
    return _JointState(_Header(_Stamp(*header_stamp(data))), names, position, velocity, effort)


def _fluid_pressure(data: bytes) -> _FluidPressure:
    _, pressure, variance = decode_fluid_pressure(data)
    return _FluidPressure(_Header(_Stamp(*header_stamp(data))), pressure, variance)


_DECODERS = {"sensor_msgs/msg/JointState": _joint_state,
             "sensor_msgs/msg/FluidPressure": _fluid_pressure}


def _decode(bag: BagReader, message: BagMessage) -> Any:
    """The message's fields for the arrays: by :data:`_DECODERS` for the graph's types,
    else (or where those refuse the bytes) by rosbags' deserializer."""
    decode = _DECODERS.get(message.connection.msgtype)
    if decode is not None:
        try:
            return decode(message.data)
        except CdrError:
            pass  # rosbags' deserializer says what is wrong (BagError)
    return bag.deserialize(message)


def read_arrays(path: str | os.PathLike[str], topics: Iterable[str] | None = None, *,
                start_ns: int | None = None, stop_ns: int | None = None
                ) -> dict[str, TopicArrays]:
    """Load topics of a bag as numpy arrays (one pass over the bag).

    Parameters
    ----------
    path : str or Path
        Bag directory.
    topics : iterable of str, optional
        Topics to load (default all).
    start_ns, stop_ns : int, optional
        Only log times in ``[start_ns, stop_ns)`` [ns].

    Returns
    -------
    dict of str to TopicArrays
        By topic. A topic with two message types is an error.

    Raises
    ------
    BagError
        Not a bag, unknown topic, or undecodable messages.
    """
    wanted = None if topics is None else list(topics)
    with BagReader(path) as bag:
        types: dict[str, str] = {}
        for c in bag.connections:
            if wanted is None or c.topic in wanted:
                if types.setdefault(c.topic, c.msgtype) != c.msgtype:
                    raise BagError(f"topic {c.topic!r} of bag {str(path)!r} has two types "
                                   f"({types[c.topic]}, {c.msgtype}); load it with BagReader")
        log: dict[str, list[int]] = {t: [] for t in types}
        msgs: dict[str, list[Any]] = {t: [] for t in types}
        for m in bag.messages(topics=wanted, start_ns=start_ns, stop_ns=stop_ns):
            msgs[m.connection.topic].append(_decode(bag, m))
            log[m.connection.topic].append(m.log_time)
        return {t: _to_arrays(t, types[t], bag.typestore, log[t], msgs[t]) for t in types}
