"""``SampleLoop.spinning_wait``: how a loop in the executor's thread waits for its next
sample (the composed graph's fast path), driven by fake executors and clocks."""

from __future__ import annotations

import time

from hydro_msgs_py.sample_source import PERIOD_NS, SampleLoop


def _loop() -> SampleLoop:
    return SampleLoop(lockstep=False, send=lambda k, ns: None, apply=lambda c: None,
                      finish=lambda: None)


class Spins:
    def __init__(self) -> None:
        self.timeouts: list[float] = []
        self.flushes = 0
        self.housekept = 0

    def spin_once(self, timeout: float) -> None:
        self.timeouts.append(timeout)

    def flush(self) -> None:
        self.flushes += 1

    def housekeeping(self) -> bool:
        self.housekept += 1
        return False


def test_a_loop_on_time_spins_the_executor_until_the_sample_is_due() -> None:
    loop, s = _loop(), Spins()
    wait = loop.spinning_wait(s.spin_once, lambda: False, housekeeping=s.housekeeping,
                              flush=s.flush)
    due = time.time_ns() + 3 * PERIOD_NS
    wait(due)
    assert time.time_ns() >= due
    assert s.timeouts and all(0.0 < t <= 3e-3 for t in s.timeouts)
    assert s.flushes == 0  # spin_once flushes (run_nodes' wrapper)


def test_a_quiet_loop_sleeps_and_spins_the_executor_every_5_ms_without_blocking_in_it() -> None:
    loop, s = _loop(), Spins()
    wait = loop.spinning_wait(s.spin_once, lambda: False, housekeeping=s.housekeeping,
                              flush=s.flush, quiet=True)
    start = time.monotonic_ns()
    for _ in range(20):  # 20 samples on time, 1 ms apart
        due = time.time_ns() + PERIOD_NS
        wait(due)
        assert time.time_ns() >= due
    elapsed_ms = (time.monotonic_ns() - start) / PERIOD_NS
    spins = len(s.timeouts)
    assert s.timeouts == [0.0] * spins  # the executor never blocks the loop
    assert 1 <= spins <= elapsed_ms / 5 + 1
    assert s.flushes >= 20 - spins  # the sample's publications go out before it sleeps


def test_a_loop_behind_flushes_and_spins_the_executor_every_5_ms_only() -> None:
    loop, s = _loop(), Spins()
    wait = loop.spinning_wait(s.spin_once, lambda: False, housekeeping=s.housekeeping,
                              flush=s.flush)
    start = time.monotonic_ns()
    calls = 0
    while time.monotonic_ns() - start < 30 * PERIOD_NS:  # 30 ms of samples all overdue
        wait(0)
        calls += 1
    elapsed_ms = (time.monotonic_ns() - start) / PERIOD_NS
    spins = len(s.timeouts)
    assert s.timeouts == [0.0] * spins  # never blocks
    assert 1 <= spins <= elapsed_ms / 5 + 1  # at most one every 5 ms, and not never
    assert s.flushes == calls - spins and s.housekept == spins


def test_a_card_paced_loop_waits_for_the_sample_not_the_wall_clock() -> None:
    loop, s = _loop(), Spins()
    available = iter([False, False, False, True])
    wait = loop.spinning_wait(s.spin_once, lambda: False, housekeeping=s.housekeeping,
                              flush=s.flush, ready=lambda: next(available))
    wait(0)  # the stamp says overdue; the card says not yet
    assert len(s.timeouts) == 3 and all(t <= 2e-4 for t in s.timeouts)
    assert s.flushes == 0


def test_a_stop_request_ends_the_wait_and_the_loop() -> None:
    loop, s = _loop(), Spins()
    wait = loop.spinning_wait(s.spin_once, lambda: True, housekeeping=s.housekeeping)
    wait(time.time_ns() + 10 ** 12)
    assert loop.stop_event.is_set() and not s.timeouts
