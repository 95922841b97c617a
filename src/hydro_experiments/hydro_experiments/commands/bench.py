"""``hydro bench``: per-sample costs, real-time factors, graph throughput and latency."""

from __future__ import annotations

import argparse
import json
import math
import sys

SECTIONS = ("micro", "offline", "lockstep", "realtime", "memory")
DEFAULT_SECTIONS = SECTIONS[:4]  # memory takes minutes: --only memory


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure costs, real-time factors, graph throughput "
                                     "and latency (each next to its baseline)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quick", action="store_true",
                   help="short signals (10 s offline, 3 s lockstep, 5 s realtime)")
    p.add_argument("--only", metavar="SECTION[,SECTION]",
                   help=f"run only these sections ({', '.join(SECTIONS)})")
    p.add_argument("--workdir", metavar="DIR", help="keep the graph runs' logs here")
    p.set_defaults(run=run)


def _nan_to_none(value):  # type: ignore[no-untyped-def]
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def _fmt(v: float, unit: str = "") -> str:
    return "n/a" if isinstance(v, float) and math.isnan(v) else f"{v:.1f}{unit}"


def table(result: dict) -> str:
    """The readable benchmark table (figure, value, baseline, ratio)."""
    d = result["detail"]
    rows = []

    def row(name: str, value: float, base_name: str = "", base: float = math.nan,
            unit: str = "") -> None:
        ratio = base / value if base_name and value and not math.isnan(base) else math.nan
        rows.append(f"  {name:<34} {_fmt(value, unit):>12}   {base_name:<34} "
                    f"{_fmt(base, unit):>12}   {'' if math.isnan(ratio) else f'{ratio:.1f}x'}")

    if "plant_step_us_pump" in d:
        rows.append("per-sample cost [us]")
        row("plant step, pump (RK4, numba)", d["plant_step_us_pump"])
        row("plant step, valve (RK4, numba)", d["plant_step_us_valve"], "valve, solve_ivp",
            d["plant_step_us_valve_solve_ivp"])
        row("KF step (pump)", d["kf_step_us"], "bare filterpy predict+update",
            d["kf_bare_filterpy_us"])
        row("UKF step, batched sigma points", d["ukf_step_us"], "stock filterpy, per point",
            d["ukf_naive_step_us"])
        row("controller step, pump law", d["controller_step_us"], "numpy -K @ e",
            d["controller_numpy_us"])
        row("controller step, valve law", d["controller_step_us_valve"])
    if "offline_rtf_pump" in d:
        rows.append("offline closed-loop chirp [x real time]")
        row("real-time factor, pump", d["offline_rtf_pump"])
        row("real-time factor, valve", d["offline_rtf_valve"])
        s = d["scaling"]
        rows.append(f"  scaling: {s['long_s']:g} s run / {s['short_s']:g} s run = "
                    f"{s['time_ratio']:.2f}x the time; peak memory {s['peak_mib_short']:.1f} -> "
                    f"{s['peak_mib_long']:.1f} MiB (records {s['record_mib_per_s']:.2f} MiB/s)")
    ways = (("fast path", ""), ("composed, DDS", "_dds"), ("separate", "_separate"),
            ("separate, single", "_separate_single"))
    if "lockstep_steps_per_s_pump" in d:
        rows.append("lockstep graph [samples/s]: fast path (one process, direct calls) | "
                    "one process, through DDS | a process per node, events | the same, "
                    "SingleThreadedExecutor | fast path with the recorder")
        for m in ("pump", "valve"):
            rows.append(f"  {m:<5}: " + " | ".join(
                _fmt(d[f"lockstep_steps_per_s_{m}{suffix}"]) for _w, suffix in ways)
                + f" | {_fmt(d[f'lockstep_recorded_steps_per_s_{m}'])}")
        if "lockstep_cpu_us_per_sample_pump" in d:
            rows.append("  CPU time of the plant's thread per sample [us] (on the fast path "
                        "the whole loop's), the same ways:")
            for m in ("pump", "valve"):
                rows.append(f"  {m:<5}: " + " | ".join(
                    _fmt(d[f"lockstep_cpu_us_per_sample_{m}{suffix}"]) for _w, suffix in ways))
    if "realtime_latency_p50_us_pump" in d:
        rows.append("realtime loop, latency sensor stamp -> command [us]; the loop thread's "
                    "CPU time per sample [% of the period]; the host's steal [%]")
        runs = [(m, way, suffix) for m in ("pump", "valve") for way, suffix in ways]
        runs += [(m, "daq-sim, composed", f"_daq_{m}") for m in ("pump", "valve")]
        for m, way, suffix in runs:
            name = f"daq_{m}" if suffix.startswith("_daq") else f"{m}{suffix}"
            rows.append(
                f"  {m}, {way:<17}: p50 {_fmt(d[f'realtime_latency_p50_us_{name}'])}  "
                f"p99 {_fmt(d[f'realtime_latency_p99_us_{name}'])}  "
                f"max {_fmt(d[f'realtime_latency_max_us_{name}'])}  missed "
                f"{_fmt(100 * d[f'realtime_missed_ratio_{name}'], ' %')}  longest run "
                f"{_fmt(d[f'realtime_max_consecutive_misses_{name}'])}  CPU "
                f"{_fmt(100 * d[f'realtime_loop_cpu_fraction_{name}'], ' %')}  steal "
                f"{_fmt(100 * d[f'realtime_steal_ratio_{name}'], ' %')}")
    if "memory_duration_s" in d:
        rows.append(f"memory, lockstep pump run with the recorder, {d['memory_duration_s']:g} s "
                    f"of samples [MiB RSS, a quarter in -> end]")
        for name, (a, b) in sorted(d.get("memory_rss_mib", {}).items()):
            rows.append(f"  {name:<34} {a:>8.1f} -> {b:>8.1f}   "
                        f"({d['memory_growth_mib'][name]:+.2f})")
        if "memory_bag_mib" in d:
            rows.append(f"  bag written: {d['memory_bag_mib']:.1f} MiB")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    from hydro_experiments.bench import run as bench
    from hydro_plant.errors import ParameterError

    sections = tuple(DEFAULT_SECTIONS)
    if args.only:
        sections = tuple(s.strip() for s in args.only.split(","))
        bad = [s for s in sections if s not in SECTIONS]
        if bad:
            raise ParameterError(f"--only {args.only!r}: unknown section(s) {bad} "
                                 f"(allowed: {', '.join(SECTIONS)})")
    result = bench(quick=args.quick, sections=sections, workdir=args.workdir,
                   progress=lambda m: print(f"bench: {m} ...", file=sys.stderr, flush=True))
    if args.json:  # strict JSON: a figure that was not measured is null, not NaN
        print(json.dumps(_nan_to_none(result), default=float, allow_nan=False))
    else:
        print(table(result))
    return 0
