"""The fault campaign: nothing unsafe reaches the actuators, nothing recorded is lost.

Each scenario starts real node processes (the simulated graph; ``daq-sim`` wherever the
DAQ bridge is involved), injects one fault, and judges an *observable* outcome — outputs
safe within a measured time, a counter, an exit status and its message, a bag's
content — against what the design promises. :func:`run_campaign` runs them (``hydro
faults``); ``tests/hydro_experiments/test_faults.py`` runs each as a test, calling the
same functions.

Modules
-------
``harness``
    The scenario's context (work directory, domain, processes, probes), the registry
    (:func:`scenario`, :data:`SCENARIOS`) and :func:`wait_for` (every wait is a polled
    condition with a deadline).
``results``
    Checks, timing targets and measurements; :class:`ScenarioResult`; the JSON report.
``limits``
    The watchdog time, drive scale and rate limit, from the bridge's parameter schema,
    the calibration and the supervisor configuration.
``judging``
    Small shared judgements (supervisor states, safe outputs, gap-free stamps).
``campaign``
    :func:`run_scenario`, :func:`run_campaign`.
``killed``, ``bad_data``, ``flood``, ``sources``, ``sensors``, ``estimation``, ``card``,
``parameters``, ``recording``, ``isolation``
    The scenarios by family: processes killed (and the bridge restarted); bad data
    (NaN/inf, stale and future stamps); a command flood; a second controller; sensor
    faults and the stroke (wire break, over-pressure, a stuck transducer, a reference off
    the stroke); a diverging filter; the card's read timing out or overrunning; invalid
    parameters; the recorder killed and the disk full; two graphs isolated on two
    domains.

Scenarios (name: what it proves)
--------------------------------
``controller_killed``
    SIGKILL of the controller mid-run (lockstep daq-sim graph): the bridge's wall-clock
    watchdog writes the safe values within the watchdog time (the bridge's default
    ``watchdog_timeout``, 20 ms) of the last
    command, measured from the kill to the first safe write and to the first safe
    ``/hydro/daq/outputs`` message; the ``command_timeout`` trip latches.
``controller_killed_realtime``
    The same on the realtime bridge (the rig's case), with a light stand-in controller
    (:mod:`hydro_experiments.standin`; the Python graph cannot hold 1 kHz here): the
    supervisor trips exactly 20 ms of sample time after the last command.
``estimator_killed``
    SIGKILL of the estimator: the controller gets no estimates and stops commanding; the
    watchdog acts as above.
``daq_restarted``
    SIGKILL of the realtime bridge while a stand-in proportional controller tracks a
    reference, then a new bridge process (autostart off, as a respawned node on the rig,
    where autostart is refused): it comes up unconfigured, is configured disarmed with
    the outputs safe while the controller commands, the rod does not move; ``hydro daq
    arm`` arms it, and the loop runs again: commands reach the outputs and the rod
    reaches the reference.
``nan_inf``
    NaN and +-inf on the measurement topics (a publisher injecting them ahead of the
    genuine samples) and on the command topic: no non-finite value reaches an output or
    the filter's state (every estimate is finite), the estimator leaves the channels out
    (partial updates, counted), a non-finite command trips ``command_not_finite`` each
    time (counted; the estimator ignores it, counted) and the bridge is re-armed.
``stale_stamps``
    Stale (-100 ms), out-of-order (-2 ms) and future (+1 s) stamps on measurements and
    commands of a lockstep sim graph: rejected and counted by the plant and the
    estimator, and the run is unaffected: it equals the offline simulation (position RMS
    < 1 um, estimate RMS < 1 nm).
``command_flood``
    10 kHz of valid commands (10x the loop rate; beyond the drives' span, stamped with
    the newest sample) on the realtime bridge: every output stays magnitude- (+-10 V)
    and rate-limited (1 V per sample), the bridge's memory does not grow, no trip (the
    loop's 1 kHz is a reported timing target); then the flood's stamps go wrong (2 s
    old, beyond this scenario's 1 s watchdog time): rejected (``command_stale``), the
    outputs safe.
``second_controller``, ``second_controller_realtime``
    A second ``controller_node`` (``/second_controller``, the controller's parameters:
    a second ``hydro launch`` by mistake) started during a lockstep daq-sim run / the
    composed realtime loop: trip ``multiple_command_sources`` within one sample of its
    first command, its node named in the trip and on /diagnostics, no command of it at
    an output (the probe tells the two publishers' commands apart by their DDS sequence
    numbers), outputs safe, ``hydro daq arm`` refused while it runs and re-arming once
    it is stopped.
``wire_break``
    The position transducer's wire cut (sim backend fault at a known sample): trip
    ``wire_break`` in that same sample, outputs safe; re-arming is refused while the wire
    is broken, the trip stays latched once it is repaired, and ``hydro daq arm`` re-arms.
``over_pressure``
    Chamber A held at 25 MPa (pump limit 20 MPa): trip ``over_pressure`` in that sample,
    outputs safe, re-arming refused while the pressure is there.
``sensor_stuck``
    Chamber A's transducer frozen at its last reading (sim fault ``stuck:pressure_a``):
    trip ``sensor_stuck`` within 50 samples (its exact repeats beyond what its noise
    and the card's 12 bits allow, :mod:`hydro_daq.stuck`), outputs safe; re-arming
    refused while stuck, the trip latched once repaired, ``hydro daq arm`` re-arms.
``estimator_divergence``
    Chamber A's transducer 2 MPa high (sim fault ``offset:pressure_a=2``) with the
    estimator's NIS test on (``nis_window: 50``): flagged within 200 ms of sample time
    (``diverged`` on /diagnostics, level ERROR), no estimate from that sample on, the
    controller stops commanding, the bridge's watchdog makes the outputs safe and
    trips ``command_timeout``.
``daq_read_timeout``, ``daq_overrun``
    The card's read timing out / overrunning (NI-DAQmx -200284 / -200279, sim faults
    ``read_timeout`` / ``overrun``) in the composed realtime loop with a recorder: trip
    ``daq_fault`` naming the error, outputs safe, and the bag holds every sample before
    the fault (its stamp check on every measurement topic).
``reference_outside_stroke``
    A reference 200 mm (0.2 m) on a 100 mm stroke: the controller holds it inside the
    stroke and counts (``reference_clamped``); the bridge's soft limits catch the rest;
    the rod never reaches an end stop (maximum position measured).
``invalid_parameters``
    Every executable (plant, daq, estimator, controller, reference, recorder, player)
    with each kind of invalid parameter — out of range, wrong type, not a choice,
    unknown, a rig ``params_file`` that does not exist or is not YAML, a ROS
    ``--params-file`` that is not YAML: exit status 2 and a message naming the parameter
    (or file) and what it accepts.
``cli_params_not_yaml``
    ``hydro launch --params FILE`` and ``hydro simulate --params FILE`` with a file that
    is not YAML (or does not exist): ``error: ...`` naming the file, exit 2, nothing
    started (no work directory, no output file).
``recorder_killed``
    SIGKILL of the recorder of a running graph, then ``hydro bag reindex``: per topic,
    at least what the recorder last logged as flushed is recovered, and every topic's
    stamps are a gap-free prefix of the run.
``disk_full``
    The recorder's file size limited (``RLIMIT_FSIZE``, SIGXFSZ ignored: the write fails
    with EFBIG as on a full disk): it exits 1 with a message naming the bag and the
    reindex command, the graph runs on, and after ``hydro bag reindex`` the bag holds at
    least every message flushed before the error, as gap-free prefixes.
``two_domains``
    A pump and a valve lockstep graph at the same time on two domain ids: each bag has
    only its own graph's data (its mode's topics, its plant's diagnostics, counts and
    gap-free stamps) and equals its own offline simulation (position RMS < 1 um).

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a domain id of
the scenario's own (:mod:`hydro_experiments.domains`), and is stopped by pid when the
scenario ends, also when it fails. Realtime scenarios run the bridge and a stand-in
(the Python estimator and controller do not keep up with 1 kHz on a 2-core machine),
or the composed graph with the bridge's largest watchdog time; each reports the
host's steal time during it (``host_steal_fraction``, :mod:`hydro_experiments.steal`).
The others run lockstep, which is deterministic.
"""

from __future__ import annotations

from hydro_experiments.faults import (
    bad_data,
    card,
    estimation,
    flood,
    isolation,
    killed,
    parameters,
    recording,
    sensors,
    sources,
)
from hydro_experiments.faults.campaign import run_campaign, run_scenario
from hydro_experiments.faults.harness import SCENARIOS, Context, FaultsError, Scenario, scenario
from hydro_experiments.faults.results import Checks, ScenarioResult

__all__ = ["Scenario", "ScenarioResult", "SCENARIOS", "FAMILIES", "FaultsError", "Checks",
           "Context", "scenario", "run_scenario", "run_campaign"]

FAMILIES = (killed, bad_data, flood, sources, sensors, estimation, card, parameters,
            recording, isolation)
"""The families in the campaign's order; their modules register the scenarios on import
and :data:`SCENARIOS` lists them family by family (within a family, in its order)."""

_rank = {family.__name__: i for i, family in enumerate(FAMILIES)}
for _name in sorted(SCENARIOS, key=lambda n: _rank[SCENARIOS[n].run.__module__]):
    SCENARIOS[_name] = SCENARIOS.pop(_name)
