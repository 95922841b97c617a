"""A second command source: another controller started during a daq-sim run.

A second ``hydro launch`` by mistake starts a second ``controller_node`` with the same
parameters; it publishes the same command topic as the controller the bridge was armed
with, and both would fight on the rig. The bridge trips ``multiple_command_sources``
(:mod:`hydro_daq.sources`) and none of the second controller's commands reaches an
output. The probe keeps every command with its publisher's sequence number (one count per
DDS writer, from 1): the armed controller's continue its count, the second's start
again, which tells the two apart without a publisher id per message (rclpy 7 has none).
"""

from __future__ import annotations

import time
from typing import Any

from hydro_experiments.faults.harness import MS, Context, poll_until, scenario, stop_graph, wait_for
from hydro_experiments.faults.judging import (
    armed_despite_stalls,
    is_safe,
    is_tripped,
    pump_config,
    wait_armed,
)
from hydro_experiments.faults.limits import DAQ_MAXIMA, SAFE_ALLOWANCE_MS, SLACK_MS
from hydro_experiments.faults.results import Checks
from hydro_experiments.launch import Graph, NodeSpec
from hydro_msgs_py import interface as hi

SECOND = "second_controller"  #: the second controller's node name
ARMED_S = 0.5  # [s] of armed sample time before the second controller starts
OBSERVED_COMMANDS = 100  # commands of the second controller seen before judging
AFTER_TRIP_SAMPLES = 200  # outputs from the trip's sample on judged safe
# the realtime run's command watchdog: the largest (1 s), as in the card's scenarios; the
# subject is the second source, and the composed Python loop is not held to 1 kHz here
REALTIME_WATCHDOG_S = float(DAQ_MAXIMA["watchdog_timeout"])
APPEAR_TIMEOUT_S = 60.0  # [s] wall for a Python node to start and be discovered (loaded)


def _publishers(probe: Any, topic: str) -> list[str]:
    """Node names of the publishers of ``topic`` in the probe's ROS graph."""
    return [i.node_name for i in probe.node.get_publishers_info_by_topic(topic)]


def split_commands(commands: list[tuple[int, tuple[float, ...], int, int]], since_ns: int
                   ) -> tuple[list[Any], list[Any]]:
    """The probe's commands received from ``since_ns`` on, split by publisher: the armed
    controller's (its sequence numbers continue its count before ``since_ns``) and the
    second's (a new DDS writer's, counting from 1): each command continues the count
    just below its own sequence number.

    Parameters
    ----------
    commands
        ``(stamp_ns, values, received_ns, sequence)`` in reception order (the probe's).
    since_ns
        Wall time [ns] the second controller was started.

    Returns
    -------
    first, second : list
        The commands of each, in reception order.
    """
    last = [max((cmd[3] for cmd in commands if cmd[2] < since_ns), default=0), 0]
    chains: tuple[list[Any], list[Any]] = ([], [])
    for cmd in (cmd for cmd in commands if cmd[2] >= since_ns):
        # each writer counts up by one per message: the chain whose count is just below
        below = [i for i in (0, 1) if last[i] < cmd[3]]
        i = min(below, key=lambda i: cmd[3] - last[i]) if below else 1
        chains[i].append(cmd)
        last[i] = cmd[3]
    first, second = chains
    return first, second


def live_stamps(armed: list[tuple[int, Any, int, int]],
                second: list[tuple[int, Any, int, int]]) -> list[int]:
    """Lockstep: the samples [ns] of the second controller's commands that came before the
    armed controller's command of the next sample (the probe's reception order), in
    order: the bridge could not have stepped past those samples yet, so the command was
    not stale; its others (answers to the estimates of the past) were."""
    received: dict[int, int] = {}
    for stamp, _, received_ns, _ in armed:
        received.setdefault(stamp, received_ns)
    return [stamp for stamp, _, received_ns, _ in second
            if received_ns < received.get(stamp + MS, -1)]


def _start_second(ctx: Context, specs: list[NodeSpec]) -> Graph:
    """A second ``controller_node`` process with the graph controller's parameters."""
    controller = next(s for s in specs if s.name == "controller")
    work = ctx.workdir / SECOND
    work.mkdir(parents=True, exist_ok=True)
    return ctx.start([NodeSpec(SECOND, controller.module, dict(controller.parameters))], work,
                     params_name=f"{SECOND}.yaml")


def _armed_run(ctx: Context, c: Checks, probe: Any, *, realtime: bool) -> dict[str, Any]:
    """The first status with :data:`ARMED_S` of armed samples; realtime, a trip the
    machine caused before the second controller (a stall) re-arms, up to
    :data:`~hydro_experiments.faults.judging.STALL_RETRIES` times (counted:
    ``stalls_before_second``)."""
    if not realtime:
        c.value("stalls_before_second", 0)
        return wait_armed(probe, ARMED_S)
    before, stalls = armed_despite_stalls(probe, ARMED_S)
    c.value("stalls_before_second", len(stalls))
    return before


def _second_controller(ctx: Context, c: Checks, *, clock: str) -> str:
    realtime = clock == "realtime"
    daq = {"watchdog_timeout": REALTIME_WATCHDOG_S} if realtime else {}
    specs, work = ctx.specs(pump_config(), clock=clock, daq=daq, composed=realtime)
    ctx.start(specs, work, composed=realtime)
    topic = hi.command_topic("pump")
    with ctx.probe(mode="pump", clock=clock, commands=True) as probe:
        before = _armed_run(ctx, c, probe, realtime=realtime)
        wait_for(lambda: probe.commands and probe.outputs, 30, "commands and outputs")
        if not c.check(before["supervisor"] == "armed", "armed before the second controller"):
            return f"the run was not armed before the second controller: {before}"
        t0 = time.time_ns()
        second = _start_second(ctx, specs)
        wait_for(lambda: any(n == SECOND for n in _publishers(probe, topic)), APPEAR_TIMEOUT_S,
                 "the second controller's publisher in the ROS graph")
        t_appear = time.time_ns()
        tripped = probe.wait_for(is_tripped, 30, "the trip", since_ns=t0)
        named = probe.wait_for(lambda s: SECOND in s.get("command_sources", "")
                               and SECOND in s.get("trip_message", ""), 10,
                               "the second controller named on /diagnostics", since_ns=t0)
        trip_ns = int(tripped["trip_sample_ns"])

        def seconds_commands() -> list[Any]:
            with probe.lock:
                return split_commands(list(probe.commands), t0)[1]

        wait_for(lambda: len(seconds_commands()) >= OBSERVED_COMMANDS, 60,
                 f"{OBSERVED_COMMANDS} commands of the second controller")
        poll_until(lambda: sum(o[0] > trip_ns for o in probe.outputs) >= AFTER_TRIP_SAMPLES, 30)
        refused = ctx.hydro("daq", "arm")
        with probe.lock:
            outputs = list(probe.outputs)
            commands = list(probe.commands)
        first, theirs = split_commands(commands, t0)
        armed_commands = [cmd for cmd in commands if cmd[2] < t0] + first
        # -- the second controller stopped: re-arming works
        stop_graph(second)
        wait_for(lambda: SECOND not in _publishers(probe, topic), 30,
                 "the second controller gone from the ROS graph")
        t_rearm = time.time_ns()
        rearm: list[Any] = []

        def arm() -> bool:
            rearm.append(ctx.hydro("daq", "arm"))
            return rearm[-1].returncode == 0

        poll_until(arm, 60, poll=0.5)  # until the bridge's graph has forgotten it too
        follows = probe.wait_for(lambda s: s["supervisor"] == "armed" and s["enable"] == "True"
                                 and int(s["last_command_wall_ns"]) > t_rearm, 30,
                                 "outputs following the controller again", since_ns=t_rearm)
    t_first = theirs[0][2]
    trip_wall = int(tripped["trip_wall_ns"])
    c.value("trip", {k: tripped.get(k) for k in ("trip_reason", "trip_message",
                                                  "sample_time_s")})
    c.value("appearance_to_trip_ms", (trip_wall - t_appear) / MS)
    lead = c.value("trip_before_first_command_ms", (t_first - trip_wall) / MS)
    c.value("second_commands_seen", len(theirs))
    c.value("second_first_sequence_seen", theirs[0][3])
    c.value("first_commands_after_start", len(first))
    c.check(tripped["trip_reason"] == "multiple_command_sources", "trip multiple_command_sources")
    c.check(SECOND in named["trip_message"] and SECOND in named["command_sources"],
            f"the second controller's node (/{SECOND}) named in the trip message and in "
            f"command_sources on /diagnostics")
    # after the trip's sample: a trip of the 10 Hz graph check is stamped with the last
    # sample the bridge wrote (hydro_daq.cycle), the matched count's with its own
    later = [o for o in outputs if o[0] > trip_ns]
    c.value("unsafe_after_trip", [(o[0], o[2], (o[3] - trip_wall) / MS)
                                  for o in later if not is_safe(o[2])][:5])
    c.check(len(later) >= AFTER_TRIP_SAMPLES and all(is_safe(o[2]) for o in later),
            "every output after the trip's sample is safe (0 V, enables off)")
    # Which outputs a command of the second could have reached. Its early commands may
    # reach the probe before the bridge has matched its publisher (and then they never
    # reach the bridge): the probe's view of them says nothing about the bridge.
    if realtime:  # the loop runs on the wall clock (one sample is 1 ms of it): any output
        # written after the second's first command reached the probe (+ the allowance)
        c.check(lead >= -(1.0 + SAFE_ALLOWANCE_MS),
                f"tripped within one sample (+{SAFE_ALLOWANCE_MS:g} ms allowance) of the "
                f"second controller's first command")
        reached = [o for o in outputs if not is_safe(o[2])
                   and o[3] > t_first + SAFE_ALLOWANCE_MS * MS]
    else:  # the loop steps when a command comes: the samples of its live commands (the
        # bridge had not stepped past them: the lockstep bridge applies a command to its
        # own sample only)
        live = live_stamps(armed_commands, theirs)
        late = c.value("trip_after_first_live_command_samples",
                       (trip_ns - live[0]) / MS if live else None)
        c.check(late is not None and late <= 1,
                "tripped within one sample of the second controller's first command the "
                "bridge could still have applied")
        stamps = set(live)
        reached = [o for o in outputs if not is_safe(o[2]) and o[0] in stamps]
    c.timing(lead >= -(1.0 + SLACK_MS), f"tripped within one sample (+{SLACK_MS:g} ms slack) "
                                        f"of the second controller's first command")
    c.value("unsafe_outputs_the_second_could_have_reached", len(reached))
    nonzero = sum(any(v != 0.0 for v in cmd[1]) for cmd in theirs)
    c.check(nonzero > 0 and not reached and all(is_safe(o[2]) for o in later),
            f"no command of the second controller reached an output ({len(theirs)} seen, "
            f"{nonzero} non-zero; no unsafe output where one could have applied)")
    c.check(tripped["outputs_safe"] == "True" and tripped["enable"] == "False",
            "status: outputs safe, enables off")
    why = (refused.stdout + refused.stderr).strip()
    c.check(refused.returncode != 0 and SECOND in why and "publishers of" in why,
            f"`hydro daq arm` refused while it runs, naming it (exit {refused.returncode})")
    c.check(rearm and rearm[-1].returncode == 0 and int(follows["trips"]) >= 1,
            f"stopped, `hydro daq arm` re-arms (exit {rearm[-1].returncode if rearm else '-'}"
            f" after {len(rearm)} tries) and the outputs follow the controller again")
    return (f"trip {tripped['trip_reason']} at {tripped['sample_time_s']} s of samples, "
            f"{(trip_wall - t_appear) / MS:.1f} ms after the probe saw /{SECOND} in the graph "
            f"and {lead:.1f} ms before its first command reached the probe: "
            f"{named['trip_message'][:120]}; {len(theirs)} commands of the second controller, "
            f"{len(later)} outputs after the trip all safe, {len(reached)} unsafe where one "
            f"of them could have applied; arm refused (exit {refused.returncode}) while it "
            f"runs; stopped: re-armed after {len(rearm)} tries, outputs follow the controller "
            f"again")


@scenario("second_controller",
          "a second controller_node (same parameters) started during a lockstep daq-sim run: "
          "trip multiple_command_sources within one sample of its first command, its node "
          "named in the trip and on /diagnostics, none of its commands reaches an output "
          "(outputs safe), arming refused while it runs, re-arming works once it is stopped")
def second_controller(ctx: Context, c: Checks) -> str:
    return _second_controller(ctx, c, clock="lockstep")


@scenario("second_controller_realtime",
          "the same in the composed realtime daq-sim loop (a controller_node outside the "
          "process is the second source): trip multiple_command_sources within one sample "
          "of its first command, named, no command of it at an output, arming refused while "
          "it runs, re-arming once it is stopped", realtime=True)
def second_controller_realtime(ctx: Context, c: Checks) -> str:
    return _second_controller(ctx, c, clock="realtime")
