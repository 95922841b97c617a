"""Isolation: two graphs at the same time on two domain ids."""

from __future__ import annotations

import threading

import numpy as np

from hydro_analysis.runconfig import run_config
from hydro_experiments.faults.harness import Context, scenario
from hydro_experiments.faults.results import Checks
from hydro_experiments.launch import LaunchResult, launch
from hydro_msgs_py import interface as hi


# ------------------------------------------------------------------ 14: two domains
@scenario("two_domains",
          "a pump and a valve lockstep graph at the same time on two domain ids, each "
          "recorded: each bag has only its own mode's topics and plant, every sample, "
          "gap-free stamps, and equals its own offline simulation (position RMS < 1 um)")
def two_domains(ctx: Context, c: Checks) -> str:
    from hydro_analysis.records import records_from_bag
    from hydro_bag import BagReader, bag_info
    from hydro_experiments.simulate import simulate

    other = ctx.extra_domain()
    runs = {"pump": (run_config(mode="pump", reference="chirp", duration=1.5, seed=5),
                     ctx.env),
            "valve": (run_config(mode="valve", reference="step", duration=1.5, seed=6),
                      {**other.env(), "PYTHONUNBUFFERED": "1"})}
    results: dict[str, LaunchResult] = {}
    errors: list[BaseException] = []

    def run(mode: str) -> None:
        config, env = runs[mode]
        try:
            results[mode] = launch(config, record=ctx.workdir / f"{mode}_bag",
                                   workdir=ctx.workdir / mode, env=env)
        except BaseException as err:  # noqa: BLE001 - reported below
            errors.append(err)

    threads = [threading.Thread(target=run, args=(m,), daemon=True) for m in runs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    c.value("domains", {"pump": ctx.domain, "valve": other.domain})
    parts = []
    for mode, (config, _) in runs.items():
        result = results[mode]
        bag = ctx.workdir / f"{mode}_bag"
        c.check(result.ok, f"{mode}: the run finished"
                           f"{'' if result.ok else ': ' + result.message[:300]}")
        topics = {t.name for t in bag_info(bag).topics}
        expected = set(hi.topics_for_mode(mode))
        c.check(topics == expected, f"{mode}: the bag has exactly its mode's topics "
                                    f"(extra {sorted(topics - expected)}, missing "
                                    f"{sorted(expected - topics)})")
        hardware = set()
        with BagReader(bag) as reader:
            for m in reader.messages(topics=[hi.DIAGNOSTICS]):
                for st in reader.deserialize(m).status:
                    if st.name == "hydro/plant":
                        hardware.add(st.hardware_id)
        c.check(hardware == {f"sim-{mode}"}, f"{mode}: only its own plant's diagnostics "
                                             f"({sorted(hardware)})")
        rec = records_from_bag(bag)
        resends = int(result.plant_stats.get("resends", 0))
        stamps = rec["meta"]["stamps"]
        missing = {t: r["missing"] for t, r in stamps.items() if r["missing"]}
        dups = {t: r["duplicates"] for t, r in stamps.items()
                if r["duplicates"] > hi.duplicates_allowed(t, resends)}
        c.check(not missing and not dups, f"{mode}: every sample on every topic, gap-free "
                                          f"(missing {missing}, duplicates {dups})")
        offline = simulate(config, progress=False)
        n = len(offline["t"])
        c.check(int(result.plant_stats.get("samples", 0)) == n and rec["meta"]["samples"] >= n,
                f"{mode}: {n} samples")
        rms = float(np.sqrt(np.mean((rec["x"][:n] - offline["x"]) ** 2)))
        c.value(f"{mode}_position_rms_m", rms)
        c.check(rms < 1e-6, f"{mode}: equals its offline simulation (RMS < 1 um)")
        parts.append(f"{mode} on domain {ctx.domain if mode == 'pump' else other.domain}: "
                     f"{len(topics)} topics (its own), {n} samples, missing "
                     f"{sum(missing.values())}, position RMS vs offline {rms:.1e} m")
    return "; ".join(parts)

