"""When the DAQ bridge may arm: the operator's activation and ``autostart``, without ROS.

* An activation (``hydro daq arm``) on the realtime clock is refused when the newest
  command is older than ``watchdog_timeout`` (:func:`command_age_refusal`): the
  supervisor would trip on its command watchdog at once.
* ``autostart`` arms once the node is configured (lifecycle *inactive*), a controller
  publishes the command topic and — realtime only, where startup latency is long — the
  commands have come without a gap of half the watchdog time for
  ``AUTOSTART_STEADY_NS`` of sample time (:class:`SteadyCommands`,
  :func:`autostart_ready`). Lockstep arms at once: sample time waits for the commands.
* With the real card (backend ``nidaqmx``) an activation is refused unless DDS discovery
  stays on the host (:func:`network_refusal`): ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
  or ``OFF`` with explicit ``ROS_STATIC_PEERS``, or the parameter ``allow_network: true``.
  Anything else (unset: the rmw default ``SUBNET``) lets any machine of the lab network
  that joins the domain publish commands to the rig.
* Exactly one publisher of the command topic: :func:`hydro_daq.sources.arming_source`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from hydro_daq.sources import Source, arming_source

__all__ = ["AUTOSTART_STEADY_NS", "SteadyCommands", "activation", "autostart_ready",
           "command_age_refusal", "network_refusal"]

#: Realtime autostart: the commands must have come steadily for this long [ns].
AUTOSTART_STEADY_NS = 200_000_000


@dataclass
class SteadyCommands:
    """Since when the realtime loop has taken commands without a gap of ``gap_ns``.

    Attributes
    ----------
    gap_ns : int
        A gap this long between two samples that took a command ends the steady run
        (half the watchdog time) [ns].
    since_ns : int or None
        Sample time since which commands have come steadily, ``None`` when not [ns].
    last_taken_ns : int or None
        Sample time of the last sample that took a command [ns].
    """

    gap_ns: int
    since_ns: int | None = None
    last_taken_ns: int | None = None

    def note(self, ns: int, *, taken: bool) -> None:
        """Sample ``ns`` [ns] was stepped, with a new command when ``taken``."""
        if taken:
            self.last_taken_ns = ns
        last = self.last_taken_ns
        if last is None or ns - last >= self.gap_ns:
            self.since_ns = None
        elif self.since_ns is None:
            self.since_ns = ns

    def steady(self, now_ns: int, *, for_ns: int = AUTOSTART_STEADY_NS) -> bool:
        """Whether commands have come steadily for at least ``for_ns`` up to ``now_ns``."""
        return self.since_ns is not None and now_ns - self.since_ns >= for_ns


def autostart_ready(*, inactive: bool, publishers: int, lockstep: bool, running: bool,
                    steady: bool) -> bool:
    """Whether ``autostart`` arms now.

    Parameters
    ----------
    inactive
        The lifecycle state is *inactive* (configured, not armed).
    publishers
        Publishers of the command topic.
    lockstep
        The clock is lockstep (arms without waiting for steady commands).
    running
        Realtime: the sample loop runs.
    steady
        Realtime: :meth:`SteadyCommands.steady` at the newest sample.
    """
    if not inactive or publishers < 1:
        return False
    return lockstep or (running and steady)


def command_age_refusal(now_ns: int, newest_ns: int | None, timeout_ns: int) -> str | None:
    """Why a realtime activation is refused for the age of the newest command, or ``None``.

    Parameters
    ----------
    now_ns
        Stamp of the newest sample [ns].
    newest_ns
        Stamp of the newest command received, ``None`` when none came [ns].
    timeout_ns
        ``watchdog_timeout`` [ns]; a command exactly this old is still accepted.
    """
    if newest_ns is not None and now_ns - newest_ns <= timeout_ns:
        return None
    age = "none received" if newest_ns is None else f"{(now_ns - newest_ns) / 1e6:.0f} ms old"
    return (f"arm() refused: the newest command is {age} (allowed: < {timeout_ns / 1e6:g} ms; "
            f"the controller is not keeping up)")


def network_refusal(env: Mapping[str, str], *, allow_network: bool) -> str | None:
    """Why a rig (backend ``nidaqmx``) may not be armed with this DDS discovery, or ``None``.

    Parameters
    ----------
    env
        The process environment (``os.environ``).
    allow_network
        The parameter ``allow_network``: discovery beyond the host was chosen on purpose.

    Returns
    -------
    str or None
        The refusal, naming the variable and its value; ``None`` when discovery stays on
        the host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, or ``OFF`` with a non-empty
        ``ROS_STATIC_PEERS``) or ``allow_network`` is set.
    """
    if allow_network:
        return None
    discovery = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    peers = env.get("ROS_STATIC_PEERS", "").strip()
    if discovery == "LOCALHOST" or (discovery == "OFF" and peers):
        return None
    shown = repr(discovery) if discovery else "unset (the rmw default: SUBNET)"
    why = ("OFF needs explicit peers in ROS_STATIC_PEERS (it is empty)" if discovery == "OFF"
           else "DDS discovery reaches the network: any machine on the domain could command "
                "the rig")
    return (f"arm() refused: ROS_AUTOMATIC_DISCOVERY_RANGE = {shown}: {why}; set "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (or OFF with ROS_STATIC_PEERS), or the "
            f"parameter allow_network: true")


def activation(publishers: Sequence[Source], matched: int, *, topic: str,
               env: Mapping[str, str] | None, allow_network: bool, now_ns: int,
               newest_ns: int | None, timeout_ns: int | None
               ) -> tuple[Source | None, str | None]:
    """The command source to arm with, or why arming is refused, in this order: the
    network exposure (``env`` given: the nidaqmx backend, :func:`network_refusal`), the
    command sources (:func:`~hydro_daq.sources.arming_source`), the newest command's age
    (``timeout_ns`` given: realtime, :func:`command_age_refusal`)."""
    exposed = None if env is None else network_refusal(env, allow_network=allow_network)
    source, refusal = arming_source(publishers, matched, topic=topic)
    refusal = exposed or refusal
    if refusal is None and timeout_ns is not None:
        refusal = command_age_refusal(now_ns, newest_ns, timeout_ns)
    return source, refusal
