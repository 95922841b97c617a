"""``hydro daq arm|disarm|status``: the operator's commands of the DAQ bridge (``daq_node``).

Through the node's lifecycle services (:class:`hydro_experiments.daq_client.DaqClient`,
no ros2cli):

* ``arm``: configure if unconfigured, then activate (the supervisor arms, the enables
  switch on). After a trip the node is still *active* with its outputs held safe: ``arm``
  re-arms by deactivate, then activate, and the activation acknowledges the trip —
  refused (the trip stays) while the measurements still fail a check, e.g. a broken
  wire not yet repaired. Already armed: nothing to do.
* ``disarm``: deactivate (safe values and enables off first, then the supervisor).
* ``status``: lifecycle state and the node's latest diagnostics: supervisor state, trip
  reason and message, measurement faults, outputs, counters, loop timing, backend.
* ``check``: no ROS; loads a channel map and a calibration (default: the shipped ones)
  as the node does at configure and prints the wiring, the calibration at the ends of
  each channel and the limits the supervisor would use — a file that would make the
  node refuse to configure is an ``error: ...`` here too (exit 2).

Exit status: 0 done (``status``: reachable and not tripped), 1 refused or failed by the
node (``status``: tripped, or unconfigured after an error), 2 the node did not answer
within ``--timeout`` (``error: ...``).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hydro_experiments.daq_client import DaqClient

__all__ = ["add_parser", "run_arm", "run_disarm", "run_status", "run_check", "format_status",
           "check_lines"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("daq", help="arm, disarm or inspect the DAQ bridge (daq_node)")
    psub = p.add_subparsers(dest="daq_command", required=True, metavar="ACTION")
    for name, run, text in (
            ("arm", run_arm, "configure if needed and arm (after a trip: acknowledge and "
                             "re-arm)"),
            ("disarm", run_disarm, "disarm: outputs safe, enables off"),
            ("status", run_status, "lifecycle state, supervisor state, trip reason, "
                                   "counters")):
        q = psub.add_parser(name, help=text)
        q.add_argument("--node", default="/daq", help="the daq node (default /daq)")
        q.add_argument("--timeout", type=float, default=10.0, metavar="S",
                       help="longest wait for the node's services [s] (default 10)")
        if name == "status":
            q.add_argument("--json", action="store_true", help="print one JSON object")
        q.set_defaults(run=run)
    q = psub.add_parser("check", help="validate and show a channel map and calibration "
                                      "(no ROS)")
    q.add_argument("--mode", choices=("pump", "valve"), default="pump")
    q.add_argument("--channel-map", metavar="FILE", help="default: the shipped map of the mode")
    q.add_argument("--calibration", metavar="FILE", help="default: the shipped calibration")
    q.add_argument("--params", metavar="FILE", help="rig parameters (drive scale, limits)")
    q.add_argument("--supply-pressure", type=float, default=8.3, metavar="MPA",
                   help="valve: relief setting, base of the pressure trip (default 8.3)")
    q.set_defaults(run=run_check)


def _say(node: str, text: str, *, error: bool = False) -> None:
    print(f"{node}: {text}", file=sys.stderr if error else sys.stdout, flush=True)


def _trip_text(st: dict[str, Any] | None) -> str:
    if not st or st.get("supervisor") != "tripped":
        return ""
    return f"{st.get('trip_reason', '')}: {st.get('trip_message', '')}"


def run_arm(args: argparse.Namespace) -> int:
    with DaqClient(args.node, timeout=args.timeout) as c:
        node = c.node_name
        state = c.state()
        if state == "unconfigured":
            ok, why = c.change("configure")
            if not ok:
                _say(node, f"configure failed: {why or 'see the node log'}", error=True)
                return 1
            _say(node, "configured (outputs safe, disarmed)")
            state = "inactive"
        if state == "active":
            st = c.status()
            if st is not None and st.get("supervisor") == "armed":
                _say(node, "already armed")
                return 0
            trip = _trip_text(st)
            _say(node, f"tripped ({trip}): acknowledging and re-arming" if trip
                 else "active but not armed: re-arming")
            ok, why = c.change("deactivate")
            if not ok:
                _say(node, f"deactivate failed: {why or 'see the node log'}", error=True)
                return 1
            state = "inactive"
        if state != "inactive":
            _say(node, f"cannot arm in lifecycle state {state} (allowed: unconfigured, "
                       f"inactive, active)", error=True)
            return 1
        ok, why = c.change("activate")
        if not ok:
            _say(node, f"arm refused: {why or 'see the node log'}", error=True)
            return 1
        _say(node, "armed")
        return 0


def run_disarm(args: argparse.Namespace) -> int:
    with DaqClient(args.node, timeout=args.timeout) as c:
        node = c.node_name
        state = c.state()
        if state in ("inactive", "unconfigured"):
            _say(node, f"already disarmed ({state}: outputs safe)")
            return 0
        if state != "active":
            _say(node, f"cannot disarm in lifecycle state {state}", error=True)
            return 1
        ok, why = c.change("deactivate")
        if not ok:
            _say(node, f"disarm failed: {why or 'see the node log'}", error=True)
            return 1
        trip = _trip_text(c.status())
        _say(node, "disarmed: outputs safe, enables off"
             + (f"; still tripped ({trip}) until `hydro daq arm`" if trip else ""))
        return 0


def format_status(state: str, st: dict[str, Any] | None) -> list[str]:
    """Readable lines of a lifecycle state and a diagnostics status."""
    if st is None:
        return [f"lifecycle {state}; no diagnostics received"]
    lines = [f"lifecycle {state}, supervisor {st.get('supervisor', '?')}: {st.get('message', '')}"]
    if st.get("supervisor") == "tripped":
        lines.append(f"trip: {st.get('trip_reason')}: {st.get('trip_message')} (re-arm: "
                     f"hydro daq arm)")
    if st.get("measurement_faults"):
        lines.append(f"measurement faults: {st['measurement_faults']}")
    outs = [(k[4:-2], v) for k, v in st.items() if k.startswith("out_") and k.endswith("_V")]
    if outs:
        lines.append("outputs: " + ", ".join(f"{n} {v} V" for n, v in outs)
                     + f", enable {'on' if st.get('enable') == 'True' else 'off'}")
    rejected = ", ".join(f"{k[9:]} {v}" for k, v in st.items() if k.startswith("rejected_"))
    if "samples" in st:
        lines.append(f"samples {st['samples']} ({st.get('sample_time_s', '?')} s), commands "
                     f"{st.get('commands_received', 0)} received / "
                     f"{st.get('commands_applied', 0)} applied, trips {st.get('trips', 0)}, "
                     f"rejected: {rejected or 'none'}, watchdog holds "
                     f"{st.get('watchdog_holds', 0)}")
    if "command_sources" in st:  # the ROS graph's publishers of the command topic
        lines.append(f"command sources: {st['command_sources'] or 'none'}")
    if "latency_p50_us" in st:
        lines.append(f"latency p50 {float(st['latency_p50_us']):.0f} us, p99 "
                     f"{float(st['latency_p99_us']):.0f} us, max "
                     f"{float(st['latency_max_us']):.0f} us; missed deadlines "
                     f"{st.get('missed_deadlines', 0)}")
    lines.append(f"backend {st.get('backend', '?')} ({st.get('hardware_id', '')}), open "
                 f"{st.get('backend_open', 'False')}, hardware watchdog "
                 f"{st.get('hardware_watchdog', '?')}, errors {st.get('backend_errors', 0)}"
                 + (f"; last error: {st['last_error']}" if st.get("last_error") else ""))
    if st.get("last_transition"):
        lines.append(f"last transition: {st['last_transition']}")
    return lines


def run_status(args: argparse.Namespace) -> int:
    with DaqClient(args.node, timeout=args.timeout) as c:
        state = c.state()
        st = c.status()
        if args.json:
            print(json.dumps({"node": c.node_name, "lifecycle": state, "status": st}))
        else:
            for line in format_status(state, st):
                _say(c.node_name, line)
    if st is None or st.get("supervisor") == "tripped":
        return 1
    if state == "unconfigured" and st.get("last_error"):
        return 1
    return 0


def check_lines(*, mode: str, channel_map: str | None = None, calibration: str | None = None,
                params: str | None = None, supply_pressure: float = 8.3) -> list[str]:
    """What ``hydro daq check`` prints (raises the loaders' :class:`HydroError`)."""
    from hydro_daq.calibration import default_calibration, load_calibration
    from hydro_daq.channels import default_channel_map, load_channel_map
    from hydro_daq.safety import default_safety_config
    from hydro_daq.signals import engineering_key
    from hydro_plant.params import load_params

    rig = load_params(params)
    if mode == "valve":
        rig = rig.with_values({"valve_circuit": {"relief_pressure_MPa": supply_pressure}})
    cmap = load_channel_map(channel_map) if channel_map else default_channel_map(mode)
    if cmap.circuit != mode:
        from hydro_msgs_py.errors import ParameterError

        raise ParameterError(f"{cmap.source} is a {cmap.circuit} circuit map (allowed: a "
                             f"{mode} map, as --mode)")
    cal = load_calibration(calibration) if calibration else default_calibration(rig)
    safety = default_safety_config(cmap, cal, rig)
    limits = {o.key: o for o in safety.outputs}
    lines = [f"channel map {cmap.source}: {cmap.circuit} circuit, {cmap.card.model} "
             f"{cmap.device}, {cmap.timing.sample_rate_Hz:g} Hz; calibration {cal.source}",
             "inputs:"]
    for ai in cmap.inputs:
        c = cal[ai.name]
        v0, v1 = c.signal_V
        wb = f", wire break below {ai.wire_break_below_V:g} V" \
            if ai.wire_break_below_V is not None else ""
        lines.append(f"  {ai.name:22s} {ai.channel:11s} {ai.terminal:4s} pin {ai.pin!s:4s} "
                     f"{v0:g} V = {float(c.to_units(v0)):g} {c.unit}, {v1:g} V = "
                     f"{float(c.to_units(v1)):g} {c.unit}{wb}")
    lines.append("outputs:")
    for ao in cmap.outputs:
        c, o = cal[ao.name], limits[engineering_key(ao.name)]
        lines.append(f"  {ao.name:22s} {ao.channel:11s}      pin {ao.pin!s:4s} safe "
                     f"{ao.safe_V:g} V; limit {o.limit[0]:g} to {o.limit[1]:g} {c.unit} "
                     f"({float(c.to_volts(o.limit[0])):g} to {float(c.to_volts(o.limit[1])):g} "
                     f"V), rate {o.max_rate_per_s:g} {c.unit}/s")
    lines.append("digital lines:")
    for do in cmap.digital:
        lines.append(f"  {do.name:22s} {do.line:17s} pin {do.pin!s:4s} "
                     f"{'active low' if do.active_low else 'active high'}")
    wd = cmap.watchdog
    lines.append(f"hardware watchdog: {'device timer' if wd.device_timer else 'EXTERNAL RELAY'} "
                 f"{wd.timeout_s:g} s" + (f", heartbeat on {wd.heartbeat}" if wd.heartbeat
                                          else ""))
    lines.append(f"trips: pressure above {safety.max_pressure_MPa:g} MPa "
                 f"({', '.join(safety.pressure_keys)}), position outside "
                 f"{safety.stroke_limits_mm[0]:g}-{safety.stroke_limits_mm[1]:g} mm while "
                 f"driving out, command watchdog {safety.command_timeout_ns / 1e6:g} ms")
    return lines


def run_check(args: argparse.Namespace) -> int:
    for line in check_lines(mode=args.mode, channel_map=args.channel_map,
                            calibration=args.calibration, params=args.params,
                            supply_pressure=args.supply_pressure):
        print(line)
    return 0
