"""daq_node: the DAQ bridge — the rig's card (or its simulation) as the graph's sample source.

The sibling of ``plant_node`` (:mod:`hydro_plant.node`): the same measurement topics
(:class:`~hydro_msgs_py.sample_source.MeasurementPublisher`), the same lockstep /
realtime protocol (:class:`~hydro_msgs_py.sample_source.SampleLoop`) and the same
parameters where they mean the same thing, so ``hydro launch --source daq-sim`` runs
the graph of ``--source sim`` with the bridge in place of the plant. Each sample the
node reads the backend (volts), converts to engineering units (the calibration),
publishes the measurements (the sim backend also the truth on ``/hydro/sim/state``),
passes the newest command through the safety supervisor
(:class:`hydro_daq.safety.Supervisor`: safe values, limited command, or the command),
converts to volts and writes them (:class:`hydro_daq.bridge.Bridge`); what it wrote is
published on ``/hydro/daq/outputs`` (volts per output, ``enable`` 1/0).

Lifecycle (``rclpy.lifecycle``; ``hydro daq arm|disarm|status`` drives it)
--------------------------------------------------------------------------
* **configure**: load the channel map, calibration and limits, open the backend with
  every output at its safe value and the enables off, create the publishers and the
  command subscription. The loop runs from here on (the card's AI task samples
  continuously once started), *disarmed*: measurements are published and checked,
  commands reach nothing. A failure (bad file, missing ``nidaqmx`` package or NI-DAQmx
  driver: the :class:`~hydro_daq.errors.DaqError`'s message) is logged as
  ``configure failed: ...``, goes through the error transition (safe values, backend
  closed) and leaves the node unconfigured.
* **activate** = *arm*: refused (with the reason logged and in the diagnostics) when
  nothing publishes the command topic, the newest command is older than
  ``watchdog_timeout`` (realtime), or the last measurements fail a check; from a
  trip, the activation acknowledges it (``Supervisor.reset``) — but only once the
  measurements pass again, otherwise the trip stays latched. Then the supervisor arms
  and the enable lines switch on.
* **deactivate** = *disarm*: safe values and enables off first, then the supervisor.
* **cleanup / shutdown / error** and the process' exit: safe values before anything
  is closed (an E Series analog output keeps its last value when its task closes).

A **trip** (command watchdog, NaN/inf/stale/out-of-range command, over-pressure, stroke
limit, wire break, DAQ error) writes the safe values in the same cycle, is logged,
published at once on ``/diagnostics`` (level ERROR, ``trip_reason`` = the
:class:`~hydro_daq.safety.Reason` code, ``trip_message``) and so recorded in the bag,
and stays while the lifecycle state stays *active*: re-arming is ``deactivate`` then
``activate`` (what ``hydro daq arm`` does).

Clocks
------
* ``realtime``: a 1 kHz loop thread; per sample: read, publish, step the supervisor
  with the newest command, write. The nidaqmx backend paces it by its blocking
  hardware-timed read (``SampleLoop.run_realtime(paced=True)``); the sim backend by
  the loop's wall-clock sleep. The supervisor's command watchdog runs on the sample
  clock, which here is the wall clock: ``watchdog_timeout`` after the last accepted
  command the outputs are safe and the trip latched. A command applies from the
  sample after the one it was computed from (one sample later than ``plant_node``'s
  idealised realtime loop: a card cannot apply a command retroactively).
* ``lockstep`` (sim backend only; refused with ``backend: nidaqmx``): the plant's
  protocol — ``/clock``, sample k goes out and the rig advances when the command
  stamped k arrives, so a run is deterministic and tracks ``--source sim``. Sample
  time stands still while the node waits, so the supervisor's own watchdog cannot see
  a dead controller; a **wall-clock watchdog thread** does. Once a command has been
  accepted after arming, ``watchdog_timeout`` of wall-clock silence (no command for
  the sample sent) writes the safe values and drops the enables at once (a *hold*);
  ``lockstep_trip_timeout`` of silence latches a ``command_timeout`` trip. A command
  that arrives between the two (a slow graph, not a dead one) is applied normally:
  the simulated rig only advances on a command, which rewrites the outputs, so a hold
  changes nothing the plant sees and slow runs stay deterministic. When the
  controller dies, the outputs are safe within ``watchdog_timeout`` either way, the
  run stops advancing, and the trip follows. The thread asks for SCHED_FIFO priority
  (best effort) so that a loaded machine does not delay it. In lockstep, commands stamped neither
  with the current sample nor within ``watchdog_timeout`` before it (a resend crossing
  the next sample) are judged by the supervisor at the current sample (a stale or
  future stamp: safe values, trip); commands stamped just before it are duplicates
  and ignored.

``duration`` counts from the first arming (0: run until stopped), so on the rig the
run is as long as asked however long the operator took to arm.

Limits are those of :func:`hydro_daq.safety.default_safety_config` with the node's
parameters, except that a pump speed command is *valid* up to the pumps'
``max_speed_rpm`` (the controller's saturation, 65 rev/s), beyond the drive's command
span (+-10 V = +-50 rev/s) to which it is clipped: a saturated controller is not a
fault; only values no controller asks for are ``command_out_of_range``.

``autostart`` (default false) configures at start and arms as soon as the loop runs
and a controller publishes commands (realtime: once they have come without a gap of
half the watchdog time for 0.2 s), then runs unattended; a refused arming, or none
within ``start_timeout``, ends the run (exit status 1). It is a convenience for
``--source daq-sim``. With
``backend: nidaqmx`` it is refused unless ``allow_autostart_on_hardware`` is also
true: arming energises real drives, which must follow an operator's decision
(cylinder clear, supply on, external watchdog relay wired), not a process start, and
a respawned node must not re-arm a rig by itself.

Simulated faults (sim backend): ``sim_fault`` (see :func:`hydro_daq.bridge.parse_sim_faults`)
is injected at ``sim_fault_time`` of sample time, and is writable: setting it through
``/daq/set_parameters`` replaces the faults at the next sample (empty clears them).

Diagnostics (``/diagnostics``, status ``hydro/daq``, every ``diagnostics_period`` and at
once after a transition or a trip): ``lifecycle``, ``supervisor``, ``trip_reason``,
``trip_message``, ``measurement_faults``, the volts on each output (``out_<signal>_V``),
``enable``, ``outputs_safe``, ``safe_since_wall_ns`` (wall clock of the first safe write
since the outputs last followed a command), ``last_command_wall_ns`` and
``last_command_sample_ns`` (wall clock and sample of the last new command that
reached the outputs), ``trip_sample_ns`` and ``trip_wall_ns``, counters
(``commands_received``/``applied``/``ignored``, ``rejected_<reason>``, ``trips``,
``watchdog_holds``), the loop statistics
of :class:`~hydro_msgs_py.sample_source.SampleLoop` (latency, missed deadlines,
resends), backend health (``backend_open``, ``backend_errors``, ``last_error``, the
hardware watchdog) and ``last_transition`` / ``transition_count`` (why an arming was
refused: the lifecycle service only answers true or false).
"""

from __future__ import annotations

import math
import os
import threading
import time
import traceback
from dataclasses import replace
from typing import Any

import numpy as np
from lifecycle_msgs.msg import Transition
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState

from hydro_daq.backends import BACKENDS, make_backend
from hydro_daq.backends.base import Sample
from hydro_daq.bridge import Bridge, BridgeConfig, Cycle, SimFault, parse_sim_faults
from hydro_daq.calibration import default_calibration, load_calibration
from hydro_daq.channels import default_channel_map, load_channel_map
from hydro_daq.errors import DaqError, SafetyError
from hydro_daq.safety import Reason, State, default_safety_config
from hydro_daq.signals import AI, SIGNALS, engineering_key
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import HydroError, ParameterError
from hydro_msgs_py.node_support import (
    COMMON,
    create_housekeeping_timer,
    declare,
    request_stop,
    run_node,
    spec,
    write_stats_file,
)
from hydro_msgs_py.sample_source import (
    RECENT_LATENCIES,
    MeasurementPublisher,
    SampleLoop,
    set_timer_slack_ns,
)
from hydro_plant.params import load_params

PERIOD_NS = hi.SAMPLE_PERIOD_NS
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR
MAX_READ_ERRORS = 100  # consecutive backend read errors before the loop gives up
AUTOSTART_STEADY_NS = 200_000_000  # realtime autostart: commands steady for this long

SPECS = COMMON + (
    spec("backend", "sim", "sim: the rig simulated at the card's terminals; nidaqmx: the "
         "real card (NI-DAQmx driver)", choices=BACKENDS),
    spec("channel_map_file", "", "channel map YAML (hydro_daq.channels); empty: the shipped "
         "Appendix D map of the mode"),
    spec("calibration_file", "", "calibration YAML (hydro_daq.calibration); empty: the "
         "shipped thesis-rig calibration with the drive scale of params_file"),
    spec("watchdog_timeout", 0.020, "command watchdog: outputs safe and a trip when no "
         "command was accepted for this long; also the largest command age", unit="s",
         minimum=0.001, maximum=1.0),
    spec("lockstep_trip_timeout", 2.0, "lockstep: wall-clock silence after which a "
         "command_timeout trip latches (the outputs are safe after watchdog_timeout)",
         unit="s", minimum=0.01, maximum=600.0),
    spec("max_pressure", 0.0, "trip above this chamber (and supply) pressure; 0 = default: "
         "pump 20 MPa, valve supply_pressure + 1 MPa", unit="MPa", minimum=0.0, maximum=40.0),
    spec("stroke_limits", [], "soft limits of the position [lo, hi]; [] = 2 mm inside the "
         "stroke", unit="mm", length=2, minimum=0.0, maximum=10000.0),
    spec("pump_rate_limit", 5000.0, "largest change of a pump speed command per second",
         unit="rev/s^2", minimum=0.0, exclusive_minimum=True),
    spec("spool_rate_limit", 2000.0, "largest change of the spool command per second",
         unit="V/s", minimum=0.0, exclusive_minimum=True),
    spec("bad_command_limit", 0, "bad commands in a row tolerated (each writes the safe "
         "values) before a trip", minimum=0, maximum=1000),
    spec("autostart", False, "configure at start and arm once the loop runs and a "
         "controller publishes commands (simulation convenience)"),
    spec("allow_autostart_on_hardware", False, "also allow autostart with backend "
         "nidaqmx (arms a real rig without an operator)"),
    spec("sim_noise", True, "sim backend: transducer noise (the card's quantisation stays)"),
    spec("sim_fault", "", "sim backend: faults, comma separated: broken_wire:<input>, "
         "stuck:<input>=<V>, offset:<input>=<unit>, pressure:<a|b|s>=<MPa> "
         "(empty: none; setting it empty clears them)", read_only=False),
    spec("sim_fault_time", 0.0, "sim backend: sample time at which the sim_fault given at "
         "start is injected", unit="s", minimum=0.0),
    spec("seed", 0, "noise seed of the simulated transducers", minimum=0),
    spec("p_sum", 12.0, "sim backend, pump drive: chamber pressure sum of the initial state",
         unit="MPa", minimum=0.0, maximum=40.0),
    spec("supply_pressure", 8.3, "valve drive: relief valve set pressure (sim) and the base "
         "of the default pressure trip", unit="MPa", minimum=0.0, exclusive_minimum=True,
         maximum=35.0),
    spec("duration", 0.0, "stop after this much time from the first arming; 0 = run until "
         "stopped", unit="s", minimum=0.0),
    spec("publish_truth", True, "sim backend: publish the true state on /hydro/sim/state"),
    spec("expected_subscribers", 1, "sim backend: subscribers of the rod position to wait "
         "for before the first sample", minimum=0, maximum=100),
    spec("resend_timeout", 0.5, "lockstep: send a sample again when no command came within",
         unit="s", minimum=0.01, maximum=60.0),
    spec("start_timeout", 60.0, "sim backend: give up when the graph is not connected "
         "within", unit="s", minimum=0.1),
    spec("stats_file", "", "write loop statistics (JSON) here when the run ends"),
    spec("diagnostics_period", 0.5, "diagnostics publication period", unit="s",
         minimum=0.05, maximum=60.0),
)


class DaqNode(LifecycleNode):
    """The DAQ bridge (see the module docstring)."""

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("daq", cli_args=cli_args)
        p = declare(self, SPECS, on_change=self.on_change)
        self.p = p
        self.mode: str = p["mode"]
        self.lockstep = p["clock"] == "lockstep"
        self.executor_kind = p["executor"]
        self.hardware = p["backend"] == "nidaqmx"
        if self.hardware and self.lockstep:
            raise ParameterError("parameter 'clock' = 'lockstep' is not allowed with backend: "
                                 "nidaqmx (allowed: realtime; the card's sample clock paces "
                                 "the loop, lockstep is for the simulated backend)")
        if self.hardware and p["autostart"] and not p["allow_autostart_on_hardware"]:
            raise ParameterError("parameter 'autostart' = true is not allowed with backend: "
                                 "nidaqmx (allowed: false; arm with `hydro daq arm`, or set "
                                 "allow_autostart_on_hardware: true as well)")
        if self.hardware and p["sim_fault"]:
            raise ParameterError(f"parameter 'sim_fault' = {p['sim_fault']!r} is not allowed "
                                 f"with backend: nidaqmx (allowed: empty)")
        parse_sim_faults(p["sim_fault"], inputs=_ALL_INPUTS)  # the syntax, early
        self.timeout_ns = int(round(p["watchdog_timeout"] * 1e9))
        self.trip_timeout_ns = int(round(p["lockstep_trip_timeout"] * 1e9))
        self.duration_ns = int(round(p["duration"] * 1e9))
        self.stats_file: str = p["stats_file"]
        self.exit_code = 0
        self._lock = threading.RLock()  # backend, supervisor, message builders
        self._cmd_lock = threading.Lock()  # realtime: the newest command
        self.bridge: Bridge | None = None
        self.loop: SampleLoop | None = None
        self.out: MeasurementPublisher | None = None
        self.msgs = hi.Messages()
        self.pub_outputs: Any = None
        self.sub_cmd: Any = None
        self._thread: threading.Thread | None = None
        self._wd_thread: threading.Thread | None = None
        self._wd_stop = threading.Event()
        self._sample: Sample | None = None
        self._units: dict[str, float] = {}
        self._pending: Any = None  # realtime: newest command not yet stepped
        self._lockstep_cmd: Any = None  # lockstep: the command of the current sample
        self._sim_faults: tuple[SimFault, ...] = ()
        self._faults_due_ns: int | None = None
        self._output_names: tuple[str, ...] = ()
        self._reset_run_state()
        self.last_error = ""
        self.last_transition = ""
        self.transition_count = 0
        self._publish_soon = False
        self._finished = False
        self._autostart = bool(p["autostart"])
        self.pub_diag = self.create_publisher(hi.DiagnosticArray, hi.DIAGNOSTICS,
                                              hi.DIAGNOSTICS_QOS)
        self._guard_change_state()
        self.started = time.monotonic()
        create_housekeeping_timer(self, p["diagnostics_period"], self.publish_diagnostics)
        self.create_timer(0.01, self.tick)
        self.get_logger().info(f"{self.mode} DAQ bridge, {p['backend']} backend, {p['clock']} "
                               f"clock, watchdog {p['watchdog_timeout'] * 1e3:g} ms; "
                               f"unconfigured")
        if self._autostart:
            self._trigger("configure", self.trigger_configure)
            if self.bridge is None:
                raise DaqError(f"autostart: configure failed: {self.last_error}", code="config")

    def _reset_run_state(self) -> None:
        self.counts: dict[str, int] = {"commands_received": 0, "commands_applied": 0,
                                       "commands_ignored": 0, "watchdog_holds": 0,
                                       "backend_errors": 0, "outputs_published": 0}
        self.rejected: dict[str, int] = {}
        self.trip_info: dict[str, Any] = {}
        self.last_command_wall_ns = 0
        self.last_command_sample_ns = 0
        self.safe_since_wall_ns = 0
        self._was_safe = True
        self._held = False
        self._cmd_seen_since_arm = False
        self._awaiting_since = time.monotonic_ns()
        self.max_response_ns = 0
        self._armed_once = False
        self._read_errors_in_row = 0
        self._trips_seen = 0
        # realtime: since when commands have come without a gap of half the watchdog time
        self._steady_since_ns: int | None = None
        self._last_taken_ns: int | None = None
        self._newest_stamp_ns: int | None = None  # newest command stamp received

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("configure", self._on_configure)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("activate", self._on_activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("deactivate", self._on_deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("cleanup", self._on_cleanup)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._callback("shutdown", self._on_shutdown)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().error("error processing: outputs safe, backend closed; unconfigured")
        self._publish_soon = True
        return SUCCESS

    def _callback(self, label: str, body: Any) -> TransitionCallbackReturn:
        """Run a transition; an unexpected exception is logged (rclpy would turn it into
        ERROR silently) and leads through ``on_error``: safe values, backend closed."""
        try:
            return body()  # type: ignore[no-any-return]
        except HydroError as err:
            return self._failed(label, err)
        except Exception as err:  # noqa: BLE001 - a bug must still leave the rig safe
            self.get_logger().error(f"{label}: {type(err).__name__}\n{traceback.format_exc()}")
            return self._failed(label, err)

    def _on_configure(self) -> TransitionCallbackReturn:
        with self._lock:
            self._configure()
        self._done("configure", "configured, disarmed: outputs safe, enables off")
        return SUCCESS

    def _configure(self) -> None:
        p = self.p
        rig = load_params(p["params_file"] or None)
        if self.mode == "valve":
            rig = rig.with_values({"valve_circuit": {"relief_pressure_MPa": p["supply_pressure"]}})
        cmap = (load_channel_map(p["channel_map_file"]) if p["channel_map_file"]
                else default_channel_map(self.mode))
        if cmap.circuit != self.mode:
            raise ParameterError(f"parameter 'channel_map_file' = {p['channel_map_file']!r} is "
                                 f"a {cmap.circuit} circuit map (allowed: a {self.mode} map, "
                                 f"as parameter 'mode')")
        cal = (load_calibration(p["calibration_file"]) if p["calibration_file"]
               else default_calibration(rig))
        safety = default_safety_config(
            cmap, cal, rig, command_timeout_s=p["watchdog_timeout"],
            pump_rate_rev_per_s2=p["pump_rate_limit"], spool_rate_V_per_s=p["spool_rate_limit"])
        # A controller saturates pump speeds at max_speed_rpm (Table 3-2, 65 rev/s), above
        # the drive command span (+-10 V = +-50 rev/s): such a command is clipped to the span,
        # not refused; only values no controller can ask for are out of range.
        max_speed = rig.pump_circuit.max_speed_rpm / 60.0
        outputs = tuple(
            replace(o, valid=(min(o.valid[0], -max_speed), max(o.valid[1], max_speed)))
            if o.key.endswith("_rev_per_s") else o for o in safety.outputs)
        changes: dict[str, Any] = {"bad_command_limit": p["bad_command_limit"],
                                   "outputs": outputs}
        if self.lockstep:  # no command can be for a sample that was not sent yet
            changes["max_command_lead_ns"] = 0
        if p["max_pressure"] > 0:
            changes["max_pressure_MPa"] = p["max_pressure"]
        if p["stroke_limits"]:
            changes["stroke_limits_mm"] = tuple(p["stroke_limits"])
        safety = replace(safety, **changes)
        fixed = {}
        if "supply_speed_command" in cmap.output_names:
            fixed[engineering_key("supply_speed_command")] = \
                rig.valve_circuit.supply_pump_speed_rpm / 60.0
        faults = parse_sim_faults(p["sim_fault"], inputs=cmap.input_names)
        if self.hardware:
            backend = make_backend("nidaqmx", cmap)
        else:
            backend = make_backend("sim", cmap, calibration=cal, params=rig, seed=p["seed"],
                                   noise=p["sim_noise"], p_sum=p["p_sum"])
        bridge = Bridge(BridgeConfig(cmap, cal, safety, fixed), backend)
        self.msgs = hi.Messages(area_a_mm2=rig.cylinder.area_a_mm2,
                                area_b_mm2=rig.cylinder.area_b_mm2,
                                pressure_variance_mpa2=rig.sensors.pressure_a_noise_variance_MPa2)
        self._reset_run_state()
        self._output_names = (*cmap.output_names, "enable")
        self._sim_faults = faults
        self._faults_due_ns = int(round(p["sim_fault_time"] * 1e9)) if faults else None
        self.out = MeasurementPublisher(self, self.mode, self.msgs, clock=self.lockstep,
                                        truth=p["publish_truth"] and not self.hardware)
        self.pub_outputs = self.create_publisher(JointState, hi.DAQ_OUTPUTS, hi.DATA_QOS)
        self.loop = SampleLoop(lockstep=self.lockstep, send=self._send,
                               apply=self._apply if self.lockstep else _ignore,
                               finish=self.finish, duration_ns=0,
                               resend_ns=int(p["resend_timeout"] * 1e9))
        self.sub_cmd = hi.subscribe_serialized(self, JointState, hi.command_topic(self.mode),
                                               self._on_command, hi.input_qos(p["clock"]),
                                               self.counts)
        # last: the card's AI task samples from open() on, and the loop must keep up
        bridge.open()  # outputs safe, enables off (raises DaqError without the driver)
        self.bridge = bridge
        self._maybe_inject(0)
        if self.lockstep:  # sample 0 is the state at open; check it so that arming can
            self._sample, self._units = bridge.read()  # happen before the run starts
            self._after_cycle(0, bridge.step(0, self._sample, self._units, None))
            self._wd_stop.clear()
            self._wd_thread = threading.Thread(target=self._watchdog_loop,
                                               name="daq-watchdog", daemon=True)
            self._wd_thread.start()
        elif self.hardware:  # the AI task samples from now on: read every sample
            self._start_realtime(paced=True)
        hw_watchdog = ("device timer" if cmap.watchdog.device_timer
                       else f"external relay on {cmap.watchdog.heartbeat}")
        self.get_logger().info(
            f"configured: {cmap.source}, {cal.source}; limits: pressure "
            f"{safety.max_pressure_MPa:g} MPa, stroke {safety.stroke_limits_mm[0]:g}-"
            f"{safety.stroke_limits_mm[1]:g} mm, watchdog {safety.command_timeout_ns / 1e6:g} "
            f"ms; hardware watchdog: {hw_watchdog}")

    def _on_activate(self) -> TransitionCallbackReturn:
        with self._lock:
            bridge, loop = self.bridge, self.loop
            if bridge is None or loop is None:
                return self._refused("activate", "not configured")
            if self.sub_cmd.get_publisher_count() < 1:
                return self._refused("activate", f"arm() refused: nothing publishes "
                                                 f"{hi.command_topic(self.mode)} (start the "
                                                 f"controller first)")
            was = bridge.supervisor.trip_reason
            now = self._now_ns()
            newest = self._newest_stamp_ns
            if not self.lockstep and (newest is None or now - newest > self.timeout_ns):
                age = "none received" if newest is None else f"{(now - newest) / 1e6:.0f} ms old"
                return self._refused("activate", f"arm() refused: the newest command is {age} "
                                                 f"(allowed: < {self.timeout_ns / 1e6:g} ms; the "
                                                 f"controller is not keeping up)")
            try:
                events = bridge.arm(now)
            except (SafetyError, DaqError) as err:
                self._publish_outputs(now)
                return self._refused("activate", str(err))
            self._cmd_seen_since_arm = False
            self._held = False
            if not self._armed_once:
                self._armed_once = True
                if self.duration_ns:
                    loop.duration_ns = loop.k * PERIOD_NS + self.duration_ns
            self._handle_events(events)
            self._publish_outputs(now)
        self._done("activate", "armed" + (f" (trip {was.value} acknowledged)" if was else ""))
        return SUCCESS

    def _on_deactivate(self) -> TransitionCallbackReturn:
        with self._lock:
            if self.bridge is not None:
                now = self._now_ns()
                ev = self.bridge.disarm(now)
                self._publish_outputs(now)
                self._handle_events([ev] if ev else [])
        tripped = self.bridge is not None and self.bridge.supervisor.state == State.TRIPPED
        self._done("deactivate", "disarmed: outputs safe, enables off"
                   + (" (the trip stays until arm)" if tripped else ""))
        return SUCCESS

    def _on_cleanup(self) -> TransitionCallbackReturn:
        self._release()
        self._done("cleanup", "backend closed (outputs safe first)")
        return SUCCESS

    def _on_shutdown(self) -> TransitionCallbackReturn:
        self._release()
        self._done("shutdown", "backend closed (outputs safe first)")
        return SUCCESS

    def _release(self) -> None:
        """Stop the threads, write the safe values, close the backend, drop the topics."""
        loop = self.loop
        if loop is not None:
            loop.stop_event.set()
        self._wd_stop.set()
        for t in (self._thread, self._wd_thread):
            if t is not None and t is not threading.current_thread():
                t.join(timeout=2.0)
        self._thread = self._wd_thread = None
        with self._lock:
            if self.bridge is not None:
                self.bridge.close()  # safe values first, then released
                self.write_stats()
            self.bridge = None
            self.loop = None
            try:  # best effort: at process exit the context may be down already
                for pub in (self.pub_outputs, *(self._measurement_publishers())):
                    if pub is not None:
                        self.destroy_publisher(pub)
                if self.sub_cmd is not None:
                    self.destroy_subscription(self.sub_cmd)
            except Exception:  # noqa: BLE001
                pass
            self.out = self.pub_outputs = self.sub_cmd = None

    def _measurement_publishers(self) -> list[Any]:
        o = self.out
        if o is None:
            return []
        return [o.pub_clock, o.pub_x, o.pub_pa, o.pub_pb, o.pub_ps, o.pub_drive, o.pub_truth]

    # ------------------------------------------------------------------ transitions
    def _guard_change_state(self) -> None:
        """An invalid transition request (activate while unconfigured, ...) raises inside
        rclpy's service callback and would stop the executor; answer it with
        ``success: false`` instead."""
        srv = getattr(self, "_service_change_state", None)
        if srv is None:
            return
        inner = srv.callback

        def guarded(req: Any, resp: Any) -> Any:
            try:
                return inner(req, resp)
            except RuntimeError as err:  # rclpy's RCLError: transition not registered
                label = req.transition.label or _TRANSITION_LABELS.get(
                    req.transition.id, str(req.transition.id))
                self.last_transition = f"{label}: not allowed in state {self.lifecycle_state()}"
                self.transition_count += 1
                self._publish_soon = True
                self.get_logger().warning(f"transition {label} refused in state "
                                          f"{self.lifecycle_state()}: {str(err).split(',')[0]}")
                resp.success = False
                return resp

        srv.callback = guarded

    def _trigger(self, label: str, fn: Any) -> bool:
        try:
            return bool(fn() == SUCCESS)
        except RuntimeError as err:
            self.get_logger().error(f"{label}: not allowed in state {self.lifecycle_state()}: "
                                    f"{err}")
            return False

    def _done(self, label: str, what: str) -> None:
        self.last_transition = f"{label}: ok"
        self.transition_count += 1
        self._publish_soon = True
        self.get_logger().info(f"{label}: {what}")

    def _refused(self, label: str, reason: str) -> TransitionCallbackReturn:
        self.last_transition = f"{label}: refused: {reason}"
        self.transition_count += 1
        self._publish_soon = True
        self.get_logger().error(f"{label} refused: {reason}")
        return FAILURE

    def _failed(self, label: str, err: BaseException) -> TransitionCallbackReturn:
        self.last_error = str(err)
        self.last_transition = f"{label}: failed: {err}"
        self.transition_count += 1
        self._publish_soon = True
        self.get_logger().error(f"{label} failed: {err}")
        return ERROR  # -> on_error: safe values, closed, unconfigured

    def lifecycle_state(self) -> str:
        """Label of the current lifecycle state (``unconfigured``, ``inactive``, ...)."""
        try:
            return str(self._state_machine.current_state[1])
        except Exception:  # noqa: BLE001 - diagnostics only
            return "unknown"

    # ------------------------------------------------------------------ parameters
    def on_change(self, changed: dict[str, Any]) -> str | None:
        """``sim_fault`` at run time: injected at the next sample (empty: cleared)."""
        if "sim_fault" not in changed:
            return None
        text = changed["sim_fault"]
        if self.hardware:
            return "parameter 'sim_fault' needs backend: sim"
        with self._lock:
            inputs = self.bridge.config.channel_map.input_names if self.bridge else _ALL_INPUTS
            try:
                faults = parse_sim_faults(text, inputs=inputs)
            except SafetyError as err:
                return str(err)
            self._sim_faults = faults
            self._faults_due_ns = -1  # at the next sample
            if self.bridge is not None and not faults:
                self.bridge.apply_sim_faults(())
                self._faults_due_ns = None
        self.get_logger().warning(f"sim faults: {text or 'cleared'}")
        return None

    def _maybe_inject(self, rel_ns: int) -> None:
        due = self._faults_due_ns
        if due is not None and rel_ns >= due and self.bridge is not None:
            self.bridge.apply_sim_faults(self._sim_faults)
            self._faults_due_ns = None
            self.get_logger().warning(
                f"sim faults injected at {rel_ns / 1e9:.3f} s: "
                f"{', '.join(f'{f.kind}:{f.target}' for f in self._sim_faults) or 'none'}")

    # ------------------------------------------------------------------ the loop
    def tick(self) -> None:
        """10 ms: autostart, start the run once the graph is connected, lockstep resends."""
        if self._publish_soon:
            self._publish_soon = False
            self.publish_diagnostics()
        loop = self.loop
        if loop is None or self._finished:
            return
        if self._autostart and self._autostart_ready(loop):
            self._autostart = False
            if not self._trigger("activate", self.trigger_activate):
                self.get_logger().error(f"autostart: arming refused ({self.last_transition}); "
                                        f"the run ends")
                self.finish(exit_code=1)
                return
        elif (self._autostart and loop.running_since is not None
              and time.monotonic() - loop.running_since > self.p["start_timeout"]):
            self.get_logger().error(f"autostart: not armed within start_timeout = "
                                    f"{self.p['start_timeout']:g} s of the first sample (the "
                                    f"controller's commands did not come steadily)")
            self.finish(exit_code=1)
            return
        if loop.state == "waiting" and not self.hardware:
            if (self.sub_cmd.get_publisher_count() >= 1
                    and self.out is not None
                    and self.out.subscribers() >= self.p["expected_subscribers"]):
                if self.lockstep:
                    with self._lock:
                        self._awaiting_since = time.monotonic_ns()
                        loop.start()
                else:
                    self._start_realtime(paced=False)
            elif time.monotonic() - self.started > self.p["start_timeout"]:
                self.get_logger().error(
                    f"graph not connected within {self.p['start_timeout']:g} s (command "
                    f"publishers {self.sub_cmd.get_publisher_count()}, measurement "
                    f"subscribers {self.out.subscribers() if self.out else 0} of "
                    f"{self.p['expected_subscribers']})")
                self.finish(exit_code=1)
        elif self.lockstep and loop.state == "running":
            with self._lock:
                loop.resend_if_quiet()

    def _autostart_ready(self, loop: SampleLoop) -> bool:
        if self.lifecycle_state() != "inactive" or self.sub_cmd.get_publisher_count() < 1:
            return False
        # realtime: only once the controller keeps up (startup latency is long)
        return self.lockstep or (loop.state == "running" and self._steady_since_ns is not None
                                 and self._now_ns() - self._steady_since_ns >= AUTOSTART_STEADY_NS)

    def _start_realtime(self, *, paced: bool) -> None:
        loop = self.loop
        if loop is None:
            return
        loop.state = "starting"
        self._thread = threading.Thread(
            target=lambda: loop.run_realtime(delay_s=0.0 if paced else 0.2, paced=paced),
            name="daq-1kHz", daemon=True)
        self._thread.start()

    def _now_ns(self) -> int:
        """Stamp of the newest sample (the supervisor's time line)."""
        loop = self.loop
        return 0 if loop is None else loop.t0 + loop.k * PERIOD_NS

    def _send(self, k: int, ns: int) -> None:
        """SampleLoop's ``send``: lockstep publishes the current sample; realtime reads,
        publishes, steps and writes one sample."""
        with self._lock:
            bridge, loop = self.bridge, self.loop
            if bridge is None or loop is None:
                return
            if self.lockstep:
                self._publish_measurements(ns)
                return
            try:
                self._sample, self._units = bridge.read()
                self._read_errors_in_row = 0
            except DaqError as err:
                self._read_error(ns, err)
                return
            self._publish_measurements(ns)
            self._maybe_inject(ns - loop.t0)
            with self._cmd_lock:
                command, self._pending = self._pending, None
            self._note_steady(ns, command)
            self._after_cycle(ns, bridge.step(ns, self._sample, self._units, command), command)

    def _note_steady(self, ns: int, command: Any) -> None:
        """Realtime: track since when no command gap reached half the watchdog time."""
        if command is not None:
            self._last_taken_ns = ns
        last = self._last_taken_ns
        if last is None or ns - last >= self.timeout_ns // 2:
            self._steady_since_ns = None
        elif self._steady_since_ns is None:
            self._steady_since_ns = ns

    def _apply(self, _: np.ndarray) -> None:
        """Lockstep: the command of the current sample arrived: step, write, advance."""
        bridge, loop = self.bridge, self.loop
        if bridge is None or loop is None or self._sample is None:
            return
        ns = loop.k * PERIOD_NS
        command, self._lockstep_cmd = self._lockstep_cmd, None
        self._after_cycle(ns, bridge.step(ns, self._sample, self._units, command), command)
        self._maybe_inject(ns + PERIOD_NS)
        try:
            self._sample, self._units = bridge.read()  # the rig advances one sample
        except DaqError as err:  # not from the simulation; kept for completeness
            self._read_error(ns, err)
        self._awaiting_since = time.monotonic_ns()

    def _on_command(self, msg: bytes) -> None:
        ns = hi.message_stamp_ns(msg)
        arrived = time.monotonic_ns()
        bridge, loop = self.bridge, self.loop
        if bridge is None or loop is None:
            return
        self.counts["commands_received"] += 1
        if bridge.supervisor.state != State.ARMED:
            self.counts["commands_ignored"] += 1  # they reach nothing (safe values)
        values, array = self._command_values(msg)
        command = bridge.command(ns, values)
        self._newest_stamp_ns = ns
        if not self.lockstep:
            with self._cmd_lock:
                self._pending = command
            loop.on_command(ns, array)
            return
        with self._lock:
            expected = loop.k * PERIOD_NS
            if loop.state == "running" and ns == expected:
                self.max_response_ns = max(self.max_response_ns, arrived - self._awaiting_since)
                self._lockstep_cmd = command
                loop.on_command(ns, array)  # -> _apply, then _send of the next sample
            else:
                loop.on_command(ns, array)  # counted (stale or future), not applied
                duplicate = expected - self.timeout_ns <= ns < expected
                if loop.state == "running" and not duplicate and self._sample is not None:
                    self._after_cycle(expected, bridge.step(expected, self._sample,
                                                            self._units, command), command)

    def _command_values(self, msg: bytes) -> tuple[dict[str, float], np.ndarray]:
        """Engineering values of a command message (keys missing when the message lacks
        them: the supervisor refuses it as malformed) and SampleLoop's array."""
        _names, position, velocity, _effort = hi.joint_arrays(msg)
        if self.mode == "pump":
            if len(velocity) < 2:
                return {}, np.full(2, math.nan)
            n1, n2 = self.msgs.read_pump_speeds(msg)
            return ({"pump1_speed_command_rev_per_s": n1, "pump2_speed_command_rev_per_s": n2},
                    np.array([n1, n2]))
        if len(position) < 1:
            return {}, np.full(2, math.nan)
        u = self.msgs.read_spool(msg)
        return {"spool_command_V": u}, np.array([u, 0.0])

    def _after_cycle(self, ns: int, cycle: Cycle, command: Any = None) -> None:
        """Book-keeping after the card was written: outputs topic, wall times, events."""
        self._held = False
        refused = any(ev.kind in ("bad_command", "trip") for ev in cycle.events)
        if cycle.decision.commanded and command is not None and not refused:
            self.counts["commands_applied"] += 1  # a new command reached the outputs
            self.last_command_wall_ns = time.time_ns()
            self.last_command_sample_ns = ns
            self._cmd_seen_since_arm = True
        if cycle.error is not None:
            self.counts["backend_errors"] += 1
            self.last_error = str(cycle.error)
        self._publish_outputs(ns)
        self._handle_events(cycle.events)

    def _read_error(self, ns: int, err: DaqError) -> None:
        bridge = self.bridge
        self.counts["backend_errors"] += 1
        self._read_errors_in_row += 1
        self.last_error = str(err)
        if bridge is not None:
            events = [bridge.trip(ns, Reason.DAQ_FAULT, str(err))] \
                if bridge.supervisor.state in (State.ARMED, State.DISARMED) else []
            self._publish_outputs(ns)
            self._handle_events(events)
        if self._read_errors_in_row >= MAX_READ_ERRORS and self.loop is not None:
            self.get_logger().error(f"{MAX_READ_ERRORS} read errors in a row, the loop stops "
                                    f"(outputs safe; cleanup and configure to restart): {err}")
            self.loop.stop_event.set()
        else:
            time.sleep(0.001)  # no hot loop on a card in error

    def _publish_measurements(self, ns: int) -> None:
        u, s, out = self._units, self._sample, self.out
        if out is None or s is None:
            return
        nan = math.nan
        if self.mode == "pump":
            aux = (u.get("pump1_speed_rev_per_s", nan), u.get("pump2_speed_rev_per_s", nan))
        else:
            aux = (u.get("spool_position_V", nan), 0.0)
        z = (u.get("position_mm", nan), u.get("pressure_a_MPa", nan),
             u.get("pressure_b_MPa", nan), u.get("pressure_s_MPa", nan), *aux)
        plant = getattr(self.bridge.backend, "plant", None) if self.bridge else None
        out.publish(ns, z, plant.state if plant is not None else None)

    def _publish_outputs(self, ns: int) -> None:
        bridge = self.bridge
        if bridge is None or self.pub_outputs is None:
            return
        volts = [bridge.volts[n] for n in bridge.config.channel_map.output_names]
        self.pub_outputs.publish(self.msgs.daq_outputs(ns, self._output_names,
                                                       [*volts, 1.0 if bridge.enabled else 0.0]))
        self.counts["outputs_published"] += 1
        safe = bridge.outputs_safe
        if safe and not self._was_safe:
            self.safe_since_wall_ns = time.time_ns()
        elif not safe:
            self.safe_since_wall_ns = 0
        self._was_safe = safe

    def _handle_events(self, events: Any) -> None:
        log = self.get_logger()
        for ev in events:
            if ev.kind == "trip":
                trips = self.bridge.supervisor.counters["trips"] if self.bridge else 0
                if trips != self._trips_seen:  # a new trip (not the latched one again)
                    self._trips_seen = trips
                    self.trip_info = {"reason": ev.reason.value if ev.reason else "",
                                      "message": ev.message, "sample_ns": ev.time_ns,
                                      "wall_ns": time.time_ns()}
                    log.error(f"TRIP {self.trip_info['reason']}: {ev.message} (outputs safe; "
                              f"re-arm with `hydro daq arm`)")
                    self._publish_soon = True  # by the 10 ms tick, not from the 1 kHz loop
            elif ev.kind == "bad_command":
                key = ev.reason.value if ev.reason else "unknown"
                self.rejected[key] = self.rejected.get(key, 0) + 1
            elif ev.kind == "fault":
                log.warning(f"measurement fault ({ev.reason.value if ev.reason else ''}): "
                            f"{ev.message}")
            elif ev.kind in ("armed", "disarmed", "reset", "fault_cleared"):
                log.info(f"supervisor: {ev.kind}" + (f" ({ev.message})" if ev.message else ""))

    # ------------------------------------------------------------------ lockstep watchdog
    def _watchdog_loop(self) -> None:
        """Lockstep: outputs safe after ``watchdog_timeout`` of wall-clock silence, a trip
        after ``lockstep_trip_timeout`` (see the module docstring)."""
        set_timer_slack_ns(10_000)
        _realtime_priority()
        while not self._wd_stop.is_set():
            wait_ns = 5_000_000
            with self._lock:
                bridge, loop = self.bridge, self.loop
                if (bridge is not None and loop is not None and loop.state == "running"
                        and bridge.supervisor.state == State.ARMED and self._cmd_seen_since_arm):
                    silent = time.monotonic_ns() - self._awaiting_since
                    ns = loop.k * PERIOD_NS
                    if silent >= self.trip_timeout_ns:
                        ev = bridge.trip(ns, Reason.COMMAND_TIMEOUT,
                                         f"lockstep: no command for sample {loop.k} within "
                                         f"{silent / 1e6:.0f} ms of wall-clock time (allowed: < "
                                         f"{self.trip_timeout_ns / 1e6:g} ms; outputs safe "
                                         f"after {self.timeout_ns / 1e6:g} ms)")
                        self._publish_outputs(ns)
                        self._handle_events([ev])
                    elif silent >= self.timeout_ns:
                        if not self._held:
                            bridge.write_safe()
                            self._held = True
                            self.counts["watchdog_holds"] += 1
                            self._publish_outputs(ns)
                        wait_ns = self.trip_timeout_ns - silent
                    else:
                        wait_ns = self.timeout_ns - silent
            # never longer than the watchdog time: a sample sent while this thread sleeps
            # (the graph went on after a hold) has its deadline after the next wake-up
            wait_ns = min(wait_ns, self.timeout_ns)
            self._wd_stop.wait(max(wait_ns, 100_000) * 1e-9)

    # ------------------------------------------------------------------ health
    def stats(self, recent: int = 0) -> dict[str, Any]:
        """Loop statistics (as the plant's; ``recent``: latency of the newest commands
        only) and the bridge's counters."""
        out: dict[str, Any] = {"mode": self.mode, "backend": self.p["backend"]}
        if self.loop is not None:
            out.update(self.loop.stats(recent))
        bridge = self.bridge
        out.update(self.counts)
        out["max_response_ms"] = self.max_response_ns / 1e6
        if bridge is not None:
            sup = bridge.supervisor
            out.update({"supervisor": sup.state.value, "trips": sup.counters["trips"],
                        "bad_commands": sup.counters["bad_commands"]})
        out.update({f"rejected_{k}": v for k, v in self.rejected.items()})
        if self.trip_info:
            out.update({f"trip_{k}": v for k, v in self.trip_info.items()})
        return out

    def publish_diagnostics(self) -> None:
        """Lifecycle and supervisor state, trip, counters, loop timing, backend health."""
        bridge = self.bridge
        lifecycle = self.lifecycle_state()
        values: dict[str, Any] = {"lifecycle": lifecycle, "backend": self.p["backend"],
                                  "clock": self.p["clock"], "mode": self.mode}
        if bridge is None:
            state, faults = "unconfigured", ""
        else:
            sup = bridge.supervisor
            state = sup.state.value
            faults = ", ".join(r.value for r in sup.measurement_faults)
            values.update(self.stats(recent=RECENT_LATENCIES))
            values.update({f"out_{n}_V": f"{v:.4f}" for n, v in bridge.volts.items()})
            values["enable"] = bridge.enabled
            values["outputs_safe"] = bridge.outputs_safe
            values["backend_open"] = bridge.backend.is_open
            if hasattr(bridge.backend, "watchdog_expired"):
                values["hardware_watchdog_expired"] = bridge.backend.watchdog_expired
            cmap = bridge.config.channel_map
            values["hardware_watchdog"] = ("device timer" if cmap.watchdog.device_timer
                                           else f"external relay on {cmap.watchdog.heartbeat}")
            if self.loop is not None:
                values["sample_time_s"] = f"{self.loop.k * PERIOD_NS * 1e-9:.3f}"
        trip = self.trip_info if state == "tripped" else {}
        values.update({"supervisor": state, "measurement_faults": faults,
                       "trip_reason": trip.get("reason", ""),
                       "trip_message": trip.get("message", ""),
                       "last_command_wall_ns": self.last_command_wall_ns,
                       "last_command_sample_ns": self.last_command_sample_ns,
                       "safe_since_wall_ns": self.safe_since_wall_ns,
                       "last_error": self.last_error, "last_transition": self.last_transition,
                       "transition_count": self.transition_count})
        if state == "tripped":
            level, message = hi.ERROR, f"tripped: {values['trip_reason']}: {values['trip_message']}"
        elif bridge is None:
            level = hi.ERROR if self.last_error else hi.WARN
            message = f"unconfigured: {self.last_error}" if self.last_error else "unconfigured"
        elif state == "armed":
            level, message = hi.OK, "armed"
        else:
            level = hi.WARN
            message = "disarmed" + (f" (measurement faults: {faults})" if faults else "")
        hw = f"{self.p['backend']}-{self.mode}"
        if bridge is not None and self.hardware:
            hw = f"{bridge.config.channel_map.card.model} {bridge.config.channel_map.device}"
        self.pub_diag.publish(hi.diagnostics(
            time.time_ns(), f"hydro{self.get_fully_qualified_name()}", level, message, values,
            hardware_id=hw))

    def finish(self, *, exit_code: int = 0) -> None:
        """End of the run: outputs safe, last diagnostics, statistics file, stop spinning."""
        if self._finished:
            return
        self._finished = True
        with self._lock:
            if self.loop is not None:
                self.loop.end()
                if exit_code:
                    self.loop.state = "failed"
            if self.bridge is not None:
                ev = self.bridge.disarm(self._now_ns())
                self._publish_outputs(self._now_ns())
                self._handle_events([ev] if ev else [])
        self.exit_code = exit_code
        self.publish_diagnostics()
        self.write_stats()
        k = self.loop.k if self.loop is not None else 0
        self.get_logger().info(f"run ended at sample {k}: outputs safe")
        request_stop()

    def write_stats(self) -> None:
        write_stats_file(self.stats_file, self.stats())

    def close(self) -> None:
        """Process exit (end of run, Ctrl-C, SIGTERM): safe values, then released."""
        self._release()


_ALL_INPUTS = tuple(name for name, s in SIGNALS.items() if s.kind == AI)
_TRANSITION_LABELS = {Transition.TRANSITION_CONFIGURE: "configure",
                      Transition.TRANSITION_CLEANUP: "cleanup",
                      Transition.TRANSITION_ACTIVATE: "activate",
                      Transition.TRANSITION_DEACTIVATE: "deactivate"}


def _realtime_priority(priority: int = 10) -> bool:
    """Linux: this thread to SCHED_FIFO (best effort; needs root or CAP_SYS_NICE) so that
    a busy machine cannot delay the wall-clock watchdog; True when granted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return False
    return True


def _ignore(_: np.ndarray) -> None:
    """Realtime: ``send`` does the whole cycle; SampleLoop's ``apply`` has nothing to do."""


def main(args: list[str] | None = None) -> int:
    """Entry point of ``daq_node`` (``ros2 run hydro_daq daq_node``)."""
    return run_node(DaqNode, args, name="daq_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
