"""Recording failures: the recorder killed mid-run, the disk full."""

from __future__ import annotations

import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

from hydro_analysis.runconfig import RunConfig, run_config
from hydro_experiments.faults.harness import (
    Context,
    FaultsError,
    hold,
    poll_until,
    scenario,
    stop_graph,
)
from hydro_experiments.faults.judging import first_line, gap_free_prefix
from hydro_experiments.faults.results import Checks
from hydro_msgs_py import interface as hi


def _recorded_run(ctx: Context, seed: int) -> tuple[RunConfig, Path]:
    """The lockstep run a recording failure records (the pump drive on a 60 s sine, longer
    than the failure takes to come) and its bag's path."""
    return (run_config(mode="pump", reference="sine", duration=60.0, seed=seed),
            ctx.workdir / "bag")


# ------------------------------------------------------------------ 12: recorder killed
_STATUS = re.compile(r"status: (\d+) messages written, (\d+) flushed; per topic (\{.*\})")


def _last_status(text: str) -> tuple[int, dict[str, int]]:
    """The recorder's last complete status line: (flushed, flushed per topic)."""
    found = _STATUS.findall(text)
    for _written, flushed, per_topic in reversed(found):
        try:
            return int(flushed), {k: int(v) for k, v in json.loads(per_topic).items()}
        except json.JSONDecodeError:
            continue  # a line cut by the kill
    return 0, {}


def _recovered(ctx: Context, c: Checks, bag: Path) -> tuple[dict[str, int], dict[str, bool]]:
    """``hydro bag reindex`` the bag; per topic: messages, and stamps a gap-free prefix."""
    from hydro_bag import bag_info, read_arrays

    c.check(not (bag / "metadata.yaml").exists(), "the bag was left unfinished")
    done = ctx.hydro("bag", "reindex", str(bag), timeout=120)
    c.check(done.returncode == 0, f"`hydro bag reindex` exits 0 (exit {done.returncode}: "
                                  f"{done.stderr.strip()[-200:]})")
    counts = {t.name: t.message_count for t in bag_info(bag).topics}
    arrays = read_arrays(bag)
    prefix = {}
    for topic, a in arrays.items():
        if topic == hi.DIAGNOSTICS or a.stamp is None:
            continue
        prefix[topic] = gap_free_prefix(a.stamp)[0]
    return counts, prefix


FLUSHED_BEFORE_KILL = 8000  # messages the recorder reports flushed before it is killed
KILL_AFTER_S = 0.3  # [s] more recording (unflushed messages in its buffers) before the kill


@scenario("recorder_killed",
          "SIGKILL of the recorder of a running lockstep graph, then `hydro bag reindex`: "
          "per topic at least the messages the recorder last logged as flushed, stamps a "
          "gap-free prefix of the run")
def recorder_killed(ctx: Context, c: Checks) -> str:
    config, bag = _recorded_run(ctx, seed=4)
    graph = ctx.graph(config, source="sim", record=bag,
                      overrides={"recorder": {"status_period": 0.05}})
    flushed_or_gone = poll_until(
        lambda: (_last_status(ctx.log_of(graph, "recorder"))[0] >= FLUSHED_BEFORE_KILL
                 or graph.procs["recorder"].poll() is not None), 120)
    if not flushed_or_gone or graph.procs["recorder"].poll() is not None:
        raise FaultsError(f"the recorder did not flush {FLUSHED_BEFORE_KILL} messages: "
                          f"{graph.tail('recorder')}")
    hold(KILL_AFTER_S)
    os.kill(graph.procs["recorder"].pid, signal.SIGKILL)
    graph.procs["recorder"].wait(timeout=5)
    flushed, per_topic = _last_status(ctx.log_of(graph, "recorder"))
    stop_graph(graph)
    counts, prefix = _recovered(ctx, c, bag)
    short = {t: (counts.get(t, 0), n) for t, n in per_topic.items() if counts.get(t, 0) < n}
    total = sum(counts.values())
    c.value("flushed_logged", flushed)
    c.value("flushed_per_topic", per_topic)
    c.value("recovered_per_topic", counts)
    c.check(per_topic and sum(per_topic.values()) == flushed,
            "the last status names every topic's flushed count")
    c.check(total >= flushed, "at least every flushed message recovered")
    c.check(not short, f"per topic at least the flushed count"
                       f"{'' if not short else f': short {short}'}")
    c.check(len(prefix) >= 10 and all(prefix.values()),
            f"stamps a gap-free prefix on every topic "
            f"({', '.join(t for t, ok in prefix.items() if not ok) or 'all'})")
    margin = min((counts.get(t, 0) - n for t, n in per_topic.items()), default=0)
    return (f"killed after {flushed} messages flushed (last status); reindex recovered "
            f"{total} ({total - flushed} more; per topic >= flushed, smallest margin "
            f"{margin}); {sum(prefix.values())}/{len(prefix)} topics gap-free from 0")


# ------------------------------------------------------------------ 13: disk full
FILE_SIZE_LIMIT = 512 * 1024  # [bytes]


def _limit_file_size() -> None:
    """In the child before exec: writes beyond the limit fail with EFBIG, as on a full
    disk (SIGXFSZ ignored, a disposition exec keeps)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))


@scenario("disk_full",
          "the recorder's file size limited to 512 KiB (RLIMIT_FSIZE: EFBIG as on a full "
          "disk): it exits 1 naming the bag and `hydro bag reindex`, the run goes on; after "
          "reindex the bag holds every message flushed before the error, gap-free")
def disk_full(ctx: Context, c: Checks) -> str:
    config, bag = _recorded_run(ctx, seed=5)
    stats_file = ctx.workdir / "recorder_stats.json"
    specs, work = ctx.specs(config, source="sim", record=bag,
                            overrides={"recorder": {"stats_file": str(stats_file)}})
    graph = ctx.start(specs, work, without=("recorder",))
    from hydro_experiments.probe import ProbeTimeout

    rec = ctx.spawn("recorder", [sys.executable, "-m", "hydro_bag.recorder_node",
                                 "--ros-args", "-r", "__node:=recorder", "--params-file",
                                 str(graph.params_file)], preexec_fn=_limit_file_size)
    with ctx.probe(mode="pump", outputs=False) as probe:
        try:
            code = rec.wait(timeout=120)
        except subprocess.TimeoutExpired:
            code = None
        t = time.time_ns()
        plant0 = probe.wait_for(lambda s: True, 5, "plant diagnostics", since_ns=t,
                                name="hydro/plant")
        sim0 = float(plant0.get("sim_time_s", 0))
        try:
            plant1 = probe.wait_for(lambda s: float(s.get("sim_time_s", 0)) > sim0, 30,
                                    "plant diagnostics of a later sample",
                                    since_ns=int(plant0["received_ns"]) + 1, name="hydro/plant")
        except ProbeTimeout:
            plant1 = plant0
    stop_graph(graph)
    log = ctx.log("recorder")
    stats = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    flushed = int(stats.get("messages_flushed", 0))
    c.value("recorder_exit", code)
    c.value("flushed_before_error", flushed)
    c.value("error", stats.get("error"))
    c.check(code == 1, f"the recorder exits 1 (exit {code})")
    c.check(str(bag) in log and f"hydro bag reindex {bag}" in log,
            "its message names the bag and the reindex command")
    c.check("EFBIG" in log or "too large" in log, "and the reason (EFBIG)")
    progressed = float(plant1.get("sim_time_s", 0)) > float(plant0.get("sim_time_s", 0))
    c.check(progressed, "the run goes on without the recorder")
    c.check(flushed > 0, "messages were flushed before the error")
    counts, prefix = _recovered(ctx, c, bag)
    total = sum(counts.values())
    c.check(total >= flushed, "after reindex: every flushed message is in the bag")
    # the file may fill before every topic reached it (a late recorder first takes each
    # publisher's transient-local history): judge the topics it holds
    c.check(len(prefix) >= 1 and all(prefix.values()), "stamps a gap-free prefix on every "
                                                       "topic in the bag")
    line = first_line(log, "recording stopped")
    return (f"recorder exit {code}: {line[line.find('recording stopped'):][:400]}; run went "
            f"on ({float(plant0.get('sim_time_s', 0)):.2f} -> "
            f"{float(plant1.get('sim_time_s', 0)):.2f} s); reindex: {total} messages "
            f"(>= {flushed} flushed), {sum(prefix.values())}/{len(prefix)} topics gap-free")

