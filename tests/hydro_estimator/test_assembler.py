"""The estimator's sample assembly: stamps, commands, stale/future/duplicate/partial rules.

Pure rules (:mod:`hydro_estimator.assembler`): no rclpy, no filter.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from hydro_estimator.assembler import COUNTERS, SampleAssembler, Verdict

MS = 1_000_000  # one sample period [ns]
Z = (50.0, 4.0, 6.0)  # x [mm], p_A, p_B [MPa]


def assembler(*, lockstep: bool = True, max_pending: int = 10) -> SampleAssembler:
    return SampleAssembler(lockstep=lockstep, max_pending=max_pending, initial_command=0.0)


def add_sample(a: SampleAssembler, ns: int, z: tuple[float, ...] = Z,
               channels: tuple[int, ...] = (0, 1, 2)) -> list[Verdict]:
    return [a.add_channel(ns, c, z[c]) for c in channels]


def drain(a: SampleAssembler) -> list:
    out = []
    while (s := a.pop_ready()) is not None:
        out.append(s)
    return out


def others(a: SampleAssembler, *keep: str) -> dict[str, int]:
    """The counters other than ``keep`` that are not zero."""
    return {k: v for k, v in a.counts.items() if v and k not in keep}


def test_the_counters_are_the_published_ones_and_start_at_zero() -> None:
    a = assembler()
    assert tuple(a.counts) == COUNTERS
    assert set(COUNTERS) == {"samples", "stale_samples", "duplicate_channels",
                             "incomplete_samples", "invalid_commands", "dropped_pending",
                             "stale_commands", "future_commands", "duplicate_commands"}
    assert not any(a.counts.values())


@pytest.mark.parametrize("lockstep", [True, False])
def test_the_first_sample_is_released_once_complete_with_the_initial_command(
        lockstep: bool) -> None:
    a = SampleAssembler(lockstep=lockstep, max_pending=10, initial_command=np.zeros(2))
    assert add_sample(a, 5 * MS, channels=(2, 0)) == [Verdict.ACCEPTED] * 2
    assert a.pop_ready() is None  # p_A is missing
    a.add_channel(5 * MS, 1, Z[1])
    (s,) = drain(a)
    assert (s.ns, s.complete) == (5 * MS, True)
    np.testing.assert_array_equal(s.z, Z)
    np.testing.assert_array_equal(s.command, [0.0, 0.0])
    assert (a.last_ns, a.counts["samples"], a.pending) == (5 * MS, 1, 0)


def test_lockstep_waits_for_the_previous_samples_command() -> None:
    a = assembler()
    add_sample(a, 0)
    drain(a)
    add_sample(a, MS)  # complete, but the command of sample 0 is still on its way
    assert a.pop_ready() is None
    assert a.add_command(0, 1.5) is Verdict.ACCEPTED
    (s,) = drain(a)
    assert (s.ns, s.command) == (MS, 1.5)


def test_lockstep_releases_in_stamp_order_whatever_the_arrival_order() -> None:
    a = assembler()
    add_sample(a, 0)
    drain(a)
    add_sample(a, 2 * MS)
    add_sample(a, MS)
    a.add_command(0, 1.0)
    assert [s.ns for s in drain(a)] == [MS]  # sample 2 needs the command of sample 1
    a.add_command(MS, 2.0)
    assert [(s.ns, s.command) for s in drain(a)] == [(2 * MS, 2.0)]


def test_realtime_uses_the_newest_command_zero_order_hold() -> None:
    a = assembler(lockstep=False)
    add_sample(a, 0)
    drain(a)
    a.add_command(0, 1.0)
    add_sample(a, MS)
    assert [s.command for s in drain(a)] == [1.0]
    add_sample(a, 2 * MS)  # no command for sample 1: the newest is held
    assert [s.command for s in drain(a)] == [1.0]


def test_a_non_finite_channel_is_kept_as_nan() -> None:
    a = assembler()
    add_sample(a, 0, z=(50.0, math.inf, 6.0))
    (s,) = drain(a)
    assert s.complete
    assert math.isnan(s.z[1]) and (s.z[0], s.z[2]) == (50.0, 6.0)


def test_a_duplicate_channel_is_counted_and_the_first_value_wins() -> None:
    a = assembler()
    a.add_channel(0, 1, 4.0)
    assert a.add_channel(0, 1, 9.0) is Verdict.DUPLICATE
    add_sample(a, 0, channels=(0, 2))
    (s,) = drain(a)
    assert s.z[1] == 4.0
    assert a.counts["duplicate_channels"] == 1
    assert others(a, "duplicate_channels", "samples") == {}


@pytest.mark.parametrize(("ns", "channel"), [(MS, 1), (MS, 2), (0, 0), (0, 2)])
def test_a_channel_at_or_before_the_last_released_sample_is_stale(ns: int,
                                                                  channel: int) -> None:
    a = assembler()
    add_sample(a, MS)
    drain(a)
    assert a.add_channel(ns, channel, 1.0) is Verdict.STALE
    assert (a.counts["stale_samples"], a.pending) == (1, 0)
    assert drain(a) == []


def test_the_position_of_the_last_released_sample_again_is_a_resend_not_counted() -> None:
    a = assembler()
    add_sample(a, MS)
    drain(a)
    assert a.add_channel(MS, 0, Z[0]) is Verdict.RESEND
    assert (a.pending, others(a, "samples")) == (0, {})


def test_a_position_before_any_sample_is_released_is_no_resend() -> None:
    a = assembler()
    a.add_channel(MS, 0, Z[0])
    assert a.add_channel(MS, 0, Z[0]) is Verdict.DUPLICATE


@pytest.mark.parametrize("command", [math.nan, math.inf, np.array([1.0, math.nan])])
def test_a_non_finite_command_is_invalid(command) -> None:
    a = assembler()
    add_sample(a, 0)
    drain(a)
    assert a.add_command(0, command) is Verdict.INVALID
    assert a.counts["invalid_commands"] == 1
    assert a.newest_command_ns is None


def test_a_command_before_any_channel_is_from_the_future() -> None:
    a = assembler()
    assert a.add_command(0, 1.0) is Verdict.FUTURE
    assert a.counts["future_commands"] == 1


def test_a_command_ahead_of_the_newest_channel_is_from_the_future() -> None:
    a = assembler()
    add_sample(a, 0)
    a.add_channel(MS, 1, 4.0)  # any channel makes its stamp a sample received
    assert a.add_command(MS, 1.0) is Verdict.ACCEPTED
    assert a.add_command(2 * MS, 1.0) is Verdict.FUTURE
    assert a.counts["future_commands"] == 1
    assert a.newest_command_ns == MS


def test_a_second_command_for_a_stamp_is_a_duplicate_and_the_first_wins() -> None:
    a = assembler()
    add_sample(a, 0)
    drain(a)
    a.add_command(0, 1.0)
    assert a.add_command(0, 7.0) is Verdict.DUPLICATE
    add_sample(a, MS)
    assert [s.command for s in drain(a)] == [1.0]
    assert (a.counts["duplicate_commands"], a.counts["stale_commands"]) == (1, 0)


def test_a_command_older_than_the_newest_command_is_stale() -> None:
    a = assembler()
    add_sample(a, 0)
    add_sample(a, MS)
    a.add_command(MS, 1.0)
    assert a.add_command(0, 2.0) is Verdict.STALE
    assert (a.counts["stale_commands"], a.counts["duplicate_commands"]) == (1, 0)


def test_a_command_older_than_the_last_released_sample_is_stale() -> None:
    a = assembler(lockstep=False)
    add_sample(a, 0)
    add_sample(a, MS)
    assert len(drain(a)) == 2  # zero-order hold: no command needed
    assert a.add_command(0, 1.0) is Verdict.STALE  # newer than any command, but too late
    assert a.counts["stale_commands"] == 1


def test_lockstep_a_command_between_the_last_two_samples_is_stale() -> None:
    a = assembler()
    add_sample(a, 0)
    add_sample(a, 2 * MS)  # sample 1 is lost
    drain(a)
    a.add_command(0, 1.0)
    assert [s.ns for s in drain(a)] == [2 * MS]
    assert a.add_command(MS, 2.0) is Verdict.STALE
    assert a.counts["stale_commands"] == 1


def test_realtime_releases_an_incomplete_sample_partially_when_a_newer_one_is_complete(
        ) -> None:
    a = assembler(lockstep=False)
    add_sample(a, 0, channels=(0, 2))  # p_A of sample 0 is lost
    assert a.pop_ready() is None  # it may still come
    add_sample(a, MS, channels=(0, 1))
    assert a.pop_ready() is None  # sample 1 is not complete either
    a.add_channel(MS, 2, Z[2])
    first, second = drain(a)
    assert (first.ns, first.complete, second.ns, second.complete) == (0, False, MS, True)
    assert math.isnan(first.z[1]) and (first.z[0], first.z[2]) == (Z[0], Z[2])
    assert (a.counts["incomplete_samples"], a.counts["samples"]) == (1, 2)
    assert a.add_channel(0, 1, Z[1]) is Verdict.STALE  # the late channel


def test_lockstep_never_releases_an_incomplete_sample() -> None:
    a = assembler()
    add_sample(a, 0, channels=(0, 2))
    add_sample(a, MS)
    assert a.pop_ready() is None
    assert (a.pending, a.counts["incomplete_samples"]) == (2, 0)


def test_a_full_queue_drops_its_oldest_sample_and_counts_it() -> None:
    a = assembler(max_pending=2)
    add_sample(a, 0, channels=(0,))
    add_sample(a, MS, channels=(0,))
    add_sample(a, 2 * MS, channels=(0,))  # a third stamp: sample 0 goes
    assert (a.pending, a.counts["dropped_pending"]) == (2, 1)
    add_sample(a, MS, channels=(1, 2))
    assert [s.ns for s in drain(a)] == [MS]  # sample 0 no longer blocks the queue


def test_the_assembler_imports_without_rclpy() -> None:
    code = "import sys, hydro_estimator.assembler; sys.exit('rclpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
