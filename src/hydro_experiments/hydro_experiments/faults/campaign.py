"""Running the campaign: one scenario (:func:`run_scenario`, what each test calls) or
several in order (:func:`run_campaign`, ``hydro faults``)."""

from __future__ import annotations

import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from hydro_experiments.domains import DomainLease, lease_domain
from hydro_experiments.faults.harness import SCENARIOS, Context, FaultsError, ros_environment
from hydro_experiments.faults.results import Checks, ScenarioResult
from hydro_experiments.steal import StealMeter

__all__ = ["run_scenario", "run_campaign"]


def run_scenario(name: str, *, workdir: str | Path, domain: int | None = None
                 ) -> ScenarioResult:
    """Run one scenario; every process it started is stopped before this returns.

    Parameters
    ----------
    name
        One of :data:`SCENARIOS`.
    workdir
        The scenario's directory (created; logs, params, bags stay there).
    domain
        A ROS domain id the caller holds (e.g. the ``ros_domain`` test fixture's);
        default: one leased for the scenario.

    Returns
    -------
    ScenarioResult
        ``passed`` is false when a check failed or the scenario could not run (the
        error in ``observed``). A realtime scenario's details hold the host's steal
        time during it (``host_steal_fraction``, :class:`StealMeter`).

    Raises
    ------
    FaultsError
        For an unknown name.
    """
    if name not in SCENARIOS:
        raise FaultsError(f"scenario {name!r} does not exist (allowed: "
                          f"{', '.join(SCENARIOS)})")
    sc = SCENARIOS[name]
    lease = lease_domain() if domain is None else DomainLease.borrowed(domain)
    checks = Checks()
    start = time.monotonic()
    ctx = Context(Path(workdir), lease)
    steal = StealMeter() if sc.realtime else None
    try:
        with ros_environment(lease.domain):
            try:
                observed = sc.run(ctx, checks)
            except Exception as err:  # noqa: BLE001 - a scenario that cannot run fails
                checks.check(False, f"the scenario ran to its end ({type(err).__name__})")
                observed = f"{type(err).__name__}: {err}"
                checks.value("traceback", traceback.format_exc(limit=6))
            finally:
                ctx.close()
    finally:
        lease.release()
    if steal is not None:
        for key, value in steal.read().items():
            checks.value(key, value)
    failed = checks.failed()
    if failed:
        observed += " | FAILED: " + "; ".join(failed)
    missed = checks.timings_missed()
    if missed:
        observed += " | timing targets missed (reported, not judged): " + "; ".join(missed)
    return ScenarioResult(name, sc.expected, observed, checks.passed,
                          time.monotonic() - start, {**checks.details(),
                                                     "domain": lease.domain,
                                                     "workdir": str(workdir)})


def run_campaign(names: Sequence[str] | None = None, *, workdir: str | Path | None = None,
                 progress: Callable[[str], None] | None = None) -> list[ScenarioResult]:
    """Run the scenarios ``names`` (default all, in order); one result each.

    Parameters
    ----------
    workdir
        Where each scenario gets its directory (default: a new temporary directory).
    progress
        Called with a line before and after each scenario (the CLI prints it).

    Raises
    ------
    FaultsError
        For an unknown scenario name.
    """
    chosen = list(names) if names else list(SCENARIOS)
    unknown = [n for n in chosen if n not in SCENARIOS]
    if unknown:
        raise FaultsError(f"scenario(s) {', '.join(repr(u) for u in unknown)} do not exist "
                          f"(allowed: {', '.join(SCENARIOS)})")
    root = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="hydro-faults-"))
    root.mkdir(parents=True, exist_ok=True)
    results = []
    for i, name in enumerate(chosen):
        if progress:
            progress(f"[{i + 1}/{len(chosen)}] {name} ...")
        result = run_scenario(name, workdir=root / name)
        results.append(result)
        if progress:
            progress(f"[{i + 1}/{len(chosen)}] {name}: {'PASS' if result.passed else 'FAIL'} "
                     f"({result.seconds:.1f} s)")
    return results
