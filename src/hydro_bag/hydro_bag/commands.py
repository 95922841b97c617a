"""``hydro bag info|reindex|play``: what ``ros2 bag info`` / ``reindex`` / ``play`` do.

``info`` summarises a bag (``--stamps`` also checks every stamped topic's header stamps
for dropped, duplicate and out-of-order samples); ``reindex`` repairs a bag whose
recorder was killed, in place or into ``--out``; ``play`` replays a bag on the graph
with its original timing: it runs :mod:`hydro_bag.player_node` in this process
(rclpy is imported only then), so Ctrl-C stops the playback cleanly, and a bad option
is reported as ``player_node: error: ...`` with exit status 2.
"""

from __future__ import annotations

import argparse
import json
from datetime import datetime, timezone
from typing import Any

from hydro_bag import (
    SAMPLE_PERIOD_NS,
    BagInfo,
    ReindexReport,
    StampReport,
    bag_info,
    check_stamps,
    qos_text,
    read_arrays,
    reindex,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bag", help="inspect or repair a rosbag2 bag (MCAP)")
    psub = p.add_subparsers(dest="bag_command", required=True, metavar="ACTION")

    info = psub.add_parser("info", help="topics, types, counts, start, duration, size")
    info.add_argument("bag", metavar="DIR", help="bag directory")
    info.add_argument("--stamps", action="store_true",
                      help="also check header stamps for dropped/duplicate/out-of-order "
                           "samples (reads every message)")
    info.add_argument("--period-ns", type=int, default=SAMPLE_PERIOD_NS, metavar="NS",
                      help=f"sample grid period for --stamps (default {SAMPLE_PERIOD_NS})")
    info.add_argument("--json", action="store_true", help="one JSON object on stdout")
    info.set_defaults(run=run_info)

    rei = psub.add_parser("reindex", help="repair a bag after its recorder was killed "
                                          "(rebuild index, summary, metadata.yaml)")
    rei.add_argument("bag", metavar="DIR", help="bag directory")
    rei.add_argument("--out", metavar="DIR2",
                     help="write the repaired bag here and leave DIR untouched")
    rei.add_argument("--keep-original", action="store_true",
                     help="in place: keep the original file as <name>.mcap.orig")
    rei.add_argument("--json", action="store_true", help="one JSON object on stdout")
    rei.set_defaults(run=run_reindex)

    play = psub.add_parser("play", help="replay a bag on the graph with its original timing")
    play.add_argument("bag", metavar="DIR", help="bag directory")
    play.add_argument("--rate", type=float, default=1.0, metavar="R",
                      help="speed factor on the recorded timing (default 1; 0: as fast as "
                           "possible)")
    play.add_argument("--topics", nargs="+", metavar="T", default=[],
                      help="play only these topics (default all)")
    play.add_argument("--remap-prefix", default="", metavar="P",
                      help="publish /hydro/x as P/hydro/x (e.g. /replay, next to a live "
                           "graph)")
    play.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C")
    play.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                      help="skip the first S seconds of the bag")
    play.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                      help="start when every /hydro topic has N subscribers (default 0: "
                           "at once)")
    play.add_argument("--stats-file", default="", metavar="FILE",
                      help="write playback statistics (JSON, timing lateness) here")
    play.set_defaults(run=run_play)


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    sec, frac = divmod(ns, 1_000_000_000)
    wall = datetime.fromtimestamp(sec, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    return f"{wall}.{frac:09d} UTC  ({sec}.{frac:09d} s)"


def _size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    value = float(n)
    for unit in ("KiB", "MiB", "GiB"):
        value /= 1024
        if value < 1024 or unit == "GiB":
            break
    return f"{value:.1f} {unit}"


def _stamp_line(r: StampReport) -> str:
    gaps = ""
    if r.gaps:
        gaps = f" (first at {_time(r.gaps[0].first_ns).split('(')[1].rstrip(')')})"
    n = len(r.gaps)
    return (f"{r.n_samples} samples, {r.missing} missing in {n} gap{'' if n == 1 else 's'}"
            f"{gaps}, "
            f"{r.duplicates} duplicates, {r.out_of_order} out of order, "
            f"{r.off_grid} off grid" + ("" if not r.ok else "  ok"))


def info_table(info: BagInfo, stamps: dict[str, StampReport] | None = None) -> str:
    """A readable summary of a bag (what ``hydro bag info`` prints without --json)."""
    out = [f"bag        {info.path}",
           f"storage    {info.storage}, rosbag2 version {info.version}, "
           f"{_size(info.size_bytes)}, files: {', '.join(info.files)}",
           f"messages   {info.message_count}",
           f"start      {_time(info.start_ns)}",
           f"end        {_time(info.end_ns)}",
           f"duration   {info.duration_ns / 1e9:.9f} s",
           f"topics     {len(info.topics)}"]
    wn = max((len(t.name) for t in info.topics), default=0)
    wt = max((len(t.msgtype) for t in info.topics), default=0)
    for t in info.topics:
        qos = "; ".join(qos_text(q) for q in t.qos)
        out.append(f"  {t.name:<{wn}}  {t.msgtype:<{wt}}  {t.message_count:>9} msgs"
                   + (f"  qos {qos}" if qos else ""))
        if stamps is not None and t.name in stamps:
            out.append(f"  {'':<{wn}}  stamps: {_stamp_line(stamps[t.name])}")
    return "\n".join(out)


def _stamps(path: str, period_ns: int) -> dict[str, StampReport]:
    """Stamp reports of the topics on the sample grid (not /diagnostics: its stamps are
    publication times)."""
    return {topic: check_stamps(a.stamp, period_ns=period_ns)
            for topic, a in read_arrays(path).items()
            if a.stamp is not None and topic != "/diagnostics"}


def run_info(args: argparse.Namespace) -> int:
    info = bag_info(args.bag)
    stamps = _stamps(args.bag, args.period_ns) if args.stamps else None
    if args.json:
        j: dict[str, Any] = info.to_dict()
        if stamps is not None:
            j["stamps"] = {t: r.to_dict() for t, r in stamps.items()}
        print(json.dumps(j))
    else:
        print(info_table(info, stamps))
    return 0


def reindex_table(r: ReindexReport) -> str:
    """A readable account of a repair (what ``hydro bag reindex`` prints without --json)."""
    where = "in place" if r.in_place else f"into {r.bag}"
    state = ("it was closed normally; index and metadata rebuilt" if r.was_complete
             else "it was not closed (no summary/footer)")
    out = [f"reindexed {r.source} {where}: {state}",
           f"  recovered {r.message_count} messages"
           + (f" ({r.salvaged_messages} from the chunk cut short)" if r.salvaged_messages
              else "")
           + f"; dropped {r.bytes_dropped} of {r.bytes_total} bytes"]
    width = max((len(t) for t in r.messages), default=0)
    out += [f"  {topic:<{width}}  {n:>9}" for topic, n in sorted(r.messages.items())]
    out += [f"  problem: {p}" for p in r.problems]
    if r.original is not None:
        out.append(f"  original kept as {r.original}")
    return "\n".join(out)


def run_reindex(args: argparse.Namespace) -> int:
    report = reindex(args.bag, out=args.out, keep_original=args.keep_original)
    print(json.dumps(report.to_dict()) if args.json else reindex_table(report))
    return 0


def play_ros_args(args: argparse.Namespace) -> list[str]:
    """The ``--ros-args`` of ``player_node`` for ``hydro bag play`` options.

    Values are written as JSON, which the ROS argument parser reads as YAML, so a bag
    directory named ``2024`` stays a string.
    """
    params: dict[str, object] = {
        "bag": str(args.bag), "rate": float(args.rate), "topics": list(args.topics),
        "remap_prefix": args.remap_prefix, "loop": bool(args.loop),
        "start_offset": float(args.start_offset),
        "wait_for_subscribers": int(args.wait_for_subscribers),
        "stats_file": args.stats_file}
    out = ["--ros-args"]
    for name, value in params.items():
        if value == []:
            continue  # an empty list has no type on the command line; [] is the default
        out += ["-p", f"{name}:={json.dumps(value)}"]
    return out


def run_play(args: argparse.Namespace) -> int:
    from hydro_bag import player_node  # imports rclpy: only when playing

    return player_node.main(play_ros_args(args))
