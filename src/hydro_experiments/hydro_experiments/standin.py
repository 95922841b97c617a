"""Stand-in controllers: small, fast command sources for the DAQ bridge at 1 kHz.

The Python estimator and controller do not keep up with a realtime 1 kHz loop on a busy
2-core machine (they run lockstep at about 600 samples/s), so the realtime fault
scenarios and tests drive the DAQ bridge with one of these instead — one process, one
subscription (``/hydro/rod/position``), rclpy's EventsExecutor::

    python -m hydro_experiments.standin --mode pump --clock realtime [--law zero]
    python -m hydro_experiments.standin --law proportional --reference 0.055 [--gain 1]
    python -m hydro_experiments.standin --law flood --rate 10000

* ``zero``: answers every sample with a zero command (pump speeds 0, spool 0 V).
* ``proportional``: the proportional law of :mod:`hydro_controller.laws` (the friction
  test's, 5.1.2; ``K = [gain, 0, 0]``) on the *measured* position against a constant
  ``--reference`` [m] (no estimator), so that a realtime run tracks a reference.
* ``flood``: answers every sample with a command, and publishes more in between, at
  ``--rate`` [Hz] in all (10x the loop rate by default), each stamped with the newest
  sample received: the proportional law
  (``--gain``, default 1.5) on that sample's measured position against a square-wave
  reference (``--reference`` +- :data:`FLOOD_STEP_MM`, 1 Hz), *not* saturated at the
  drives' span but only at the valid command range (+-64 rev/s, +-9.9 V), so that the
  bridge's magnitude clip (+-50 rev/s = 10 V) and rate limit both act after each step
  while the rod stays inside the stroke (1.5 x 40 mm = 60 rev/s after a step; the
  loop's crossover, 23 rad/s, keeps its phase margin through the ~100 ms stalls of
  a busy machine, where gain 3 went unstable into the soft limits). Every command of a
  sample differs a little; the extra ones pause while the newest sample is older than
  :data:`FLOOD_FRESH_S`.
  With ``--wait-signal`` only the per-sample answers go out until SIGUSR2 (a baseline).
  After SIGUSR1 every command is stamped ``--stale-ms`` (100 ms) earlier:
  wrong stamps. At exit (SIGINT/SIGTERM) it prints one JSON line: commands published,
  valid and stale, and the rate achieved since the flood began.

Exit status 0 after SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["main", "FLOOD_STEP_MM", "FLOOD_MAX_REV_S", "FLOOD_MAX_V"]

FLOOD_STEP_MM = 20.0
"""The flood's reference: +- this around ``--reference``, a 1 Hz square wave [mm]."""
FLOOD_MAX_REV_S = 64.0
"""The flood's pump commands stay inside the valid range (65 rev/s) [rev/s]."""
FLOOD_MAX_V = 9.9
"""The flood's spool commands stay inside the valid range (10 V) [V]."""
PERIOD_NS = 1_000_000
FLOOD_FRESH_S = 0.005
"""The flood's extra commands answer a sample at most this old (monotonic time since it
arrived) [s]: when the stand-in's own sample subscription stalls (a busy machine), it
pauses instead of driving the rig for up to the bridge's command age on an old position
(a CI run under load hit the stroke end that way)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hydro_experiments.standin",
                                description="a stand-in command source for the DAQ bridge")
    p.add_argument("--mode", default="pump", choices=("pump", "valve"))
    p.add_argument("--clock", default="realtime", choices=("lockstep", "realtime"))
    p.add_argument("--law", default="zero", choices=("zero", "proportional", "flood"))
    p.add_argument("--reference", type=float, default=0.05, metavar="M",
                   help="proportional: constant position reference [m] (default 0.05)")
    p.add_argument("--gain", type=float, default=None,
                   help="proportional law gain [rev/(s mm)] or [V/mm] (default 1; flood 1.5)")
    p.add_argument("--params", metavar="FILE", help="rig parameter file (default: defaults)")
    p.add_argument("--rate", type=float, default=10_000.0, metavar="HZ",
                   help="flood: commands per second (default 10000)")
    p.add_argument("--wait-signal", action="store_true",
                   help="flood: only the per-sample commands until SIGUSR2 (a baseline)")
    p.add_argument("--stale-ms", type=float, default=100.0, metavar="MS",
                   help="flood: after SIGUSR1, stamps this much older (default 100)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (see the module docstring)."""
    args = _parser().parse_args(argv)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from hydro_controller.laws import LawConfig, make_law
    from hydro_msgs_py import interface as hi
    from hydro_plant.linear import pump_offset_speeds
    from hydro_plant.params import load_params

    rig = load_params(args.params or None)
    rclpy.init()
    node = rclpy.create_node(f"standin_{args.law}")
    msgs = hi.Messages()
    pub = node.create_publisher(JointState, hi.command_topic(args.mode), hi.DATA_QOS)
    newest: list[Any] = [None, 50.0, 0.0]  # stamp [ns], position [mm], arrival (monotonic) [s]
    gain = args.gain if args.gain is not None else (1.5 if args.law == "flood" else 1.0)
    stats: dict[str, Any] = {"published": 0, "valid": 0, "stale": 0}

    if args.law == "proportional":
        law: Any = make_law(rig, args.mode, LawConfig(law="proportional",
                                                      proportional_gain=gain))
        ref_mm = args.reference * 1e3

    gamma = rig.cylinder.gamma
    n1o, n2o = pump_offset_speeds(rig, 12.0, p_static=rig.static_load_pressure_MPa)
    stale_ns = int(round(args.stale_ms * 1e6))
    center_mm = args.reference * 1e3
    # the per-sample answers and the extra commands come from two threads: one lock around
    # "newest sample -> command -> publish" keeps the published stamps in order
    publishing = threading.Lock()
    stale = threading.Event()
    extra = 0

    def flood_command(ns: int, x_mm: float, n: int) -> JointState:
        """The flood's command number ``n`` for sample ``ns`` (a fresh message)."""
        high = (ns // 500_000_000) % 2 == 0  # the reference's half period: 0.5 s
        error = x_mm - (center_mm + (FLOOD_STEP_MM if high else -FLOOD_STEP_MM))
        wobble = 1e-4 * (n % 10)  # every command of a sample differs
        bad = stale.is_set()
        stamp = ns - stale_ns if bad else ns
        stats["published"] += 1
        stats["stale" if bad else "valid"] += 1
        if args.mode == "pump":
            dyn = -gain * error + wobble  # (4.27), K = [gain, 0, 0]
            n1 = min(max((gamma - 1.0) * dyn + n1o, -FLOOD_MAX_REV_S),
                     FLOOD_MAX_REV_S)  # (3.4) + (3.36)
            n2 = min(max(dyn + n2o, -FLOOD_MAX_REV_S), FLOOD_MAX_REV_S)
            return hi.Messages().pump_speeds(stamp, n1, n2)
        u = min(max(-gain * error + wobble, -FLOOD_MAX_V), FLOOD_MAX_V)
        return hi.Messages().spool(stamp, u)

    def on_sample(msg: JointState) -> None:
        ns = hi.stamp_ns(msg.header.stamp)
        if args.law == "flood":  # a controller's answer to every sample, and more
            x_mm = msgs.stamped_rod_position(msg)[1]
            with publishing:
                newest[:] = [ns, x_mm, time.monotonic()]
                pub.publish(flood_command(ns, x_mm, 0))
            return
        newest[0] = ns
        if args.law == "zero":
            out = (msgs.pump_speeds(ns, 0.0, 0.0) if args.mode == "pump"
                   else msgs.spool(ns, 0.0))
        else:
            x_mm = msgs.stamped_rod_position(msg)[1]
            command = law.command(ref_mm, x_mm, 0.0, 0.0)
            out = (msgs.pump_speeds(ns, command[0], command[1]) if args.mode == "pump"
                   else msgs.spool(ns, command))
        pub.publish(out)

    node.create_subscription(JointState, hi.ROD_POSITION, on_sample, hi.input_qos(args.clock))
    executor = EventsExecutor()
    executor.add_node(node)
    stop = threading.Event()
    flooding = threading.Event()
    signal.signal(signal.SIGUSR1, lambda *_: stale.set())
    signal.signal(signal.SIGUSR2, lambda *_: flooding.set())
    if not args.wait_signal:
        flooding.set()
    try:
        if args.law != "flood":
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        else:
            def spin() -> None:
                while rclpy.ok() and not stop.is_set():
                    try:
                        executor.spin_once(timeout_sec=0.05)
                    except Exception:  # noqa: BLE001 - the context went down at exit
                        return

            sys.setswitchinterval(2e-4)  # the sample subscription gets the GIL between bursts
            thread = threading.Thread(target=spin, daemon=True)
            thread.start()
            extra_rate = max(0.0, args.rate - 1000.0)  # beyond one per sample
            t_last: float | None = None
            target = 0.0  # extra commands due so far
            while rclpy.ok():
                now = time.monotonic()
                if (newest[0] is None or not flooding.is_set()
                        or now - newest[2] > FLOOD_FRESH_S):
                    t_last = None if t_last is None else now  # no backlog after a pause
                    time.sleep(0.001)
                    continue
                if t_last is None:
                    t_last = now
                    stats["flood_start"] = stats["published"]
                    stats["flood_t0"] = now
                target += (now - t_last) * extra_rate
                t_last = now
                while extra < int(target):
                    extra += 1
                    with publishing:
                        ns, x_mm = newest[:2]
                        pub.publish(flood_command(ns, x_mm, extra))
                time.sleep(0.0005)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.set()
        if args.law == "flood":
            end = time.monotonic()
            t0 = stats.pop("flood_t0", end)
            flooded = stats["published"] - stats.pop("flood_start", stats["published"])
            stats["flood_seconds"] = end - t0
            stats["rate_hz"] = flooded / (end - t0) if end > t0 else 0.0
            stats["extra"] = extra
            print(json.dumps(stats), flush=True)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
