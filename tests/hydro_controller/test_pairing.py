"""The controller's pairing of estimate and reference: which pair, what is dropped and why.

Pure rules (:mod:`hydro_controller.pairing`): no rclpy, no law.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from hydro_controller.pairing import COUNTERS, Pair, Pairing, Verdict

MS = 1_000_000  # one sample period [ns]
EST = (50.0, 3.0, 1.5)  # x [mm], x_dot [mm/s], p_L [MPa]


def pairing(*, lockstep: bool = True, open_loop: bool = False) -> Pairing:
    return Pairing(lockstep=lockstep, open_loop=open_loop)


def nonzero(p: Pairing) -> dict[str, int]:
    return {k: v for k, v in p.counts.items() if v}


def test_the_counters_are_the_published_ones_and_start_at_zero() -> None:
    p = pairing()
    assert tuple(p.counts) == COUNTERS == ("commands", "stale_inputs", "wrong_reference_unit",
                                           "invalid_estimates")
    assert nonzero(p) == {}


@pytest.mark.parametrize("estimate_first", [True, False])
def test_lockstep_pairs_the_estimate_and_reference_of_one_stamp(estimate_first: bool) -> None:
    p = pairing()
    if estimate_first:
        assert p.on_estimate(MS, EST) is Verdict.WAITING
        outcome = p.on_reference(MS, 52.0, "mm")
    else:
        assert p.on_reference(MS, 52.0, "mm") is Verdict.WAITING
        outcome = p.on_estimate(MS, EST)
    assert outcome == Pair(MS, 52.0, EST)
    assert (p.last_ns, p.counts["commands"], p.waiting) == (MS, 1, 0)


def test_lockstep_never_pairs_different_stamps() -> None:
    p = pairing()
    assert p.on_estimate(MS, EST) is Verdict.WAITING
    assert p.on_reference(2 * MS, 52.0, "mm") is Verdict.WAITING
    assert (p.counts["commands"], p.waiting) == (0, 2)


def test_lockstep_forgets_the_unpaired_inputs_older_than_a_pair() -> None:
    p = pairing()
    p.on_estimate(MS, EST)  # its reference was lost
    p.on_reference(2 * MS, 52.0, "mm")
    p.on_reference(3 * MS, 53.0, "mm")  # newer than the pair: kept
    assert p.on_estimate(2 * MS, EST) == Pair(2 * MS, 52.0, EST)
    assert p.waiting == 1
    assert p.on_reference(MS, 51.0, "mm") is Verdict.STALE  # the lost one, late
    assert p.on_estimate(3 * MS, EST) == Pair(3 * MS, 53.0, EST)


def test_lockstep_forgets_an_input_that_came_out_of_stamp_order_once_it_is_old() -> None:
    p = pairing()
    for k in (3, 5, 2):  # 2 after 5: two publishers, or a reordered delivery
        p.on_reference(k * MS, 50.0 + k, "mm")
    assert p.on_estimate(3 * MS, EST) == Pair(3 * MS, 53.0, EST)
    assert p.waiting in (1, 2)  # 5; 2 at the latest once those before it are gone
    assert p.on_estimate(5 * MS, EST) == Pair(5 * MS, 55.0, EST)
    assert p.waiting == 0
    assert p.on_reference(2 * MS, 52.0, "mm") is Verdict.STALE


def test_realtime_pairs_every_estimate_with_the_newest_reference() -> None:
    p = pairing(lockstep=False)
    assert p.on_estimate(MS, EST) is Verdict.UNUSED  # no reference yet
    assert p.on_reference(MS, 52.0, "mm") is Verdict.HELD
    assert p.on_reference(2 * MS, 54.0, "mm") is Verdict.HELD
    assert p.on_estimate(2 * MS, EST) == Pair(2 * MS, 54.0, EST)
    assert p.on_estimate(3 * MS, EST) == Pair(3 * MS, 54.0, EST)  # zero-order hold
    assert p.counts["commands"] == 2


def test_open_loop_pairs_every_reference_with_no_estimate() -> None:
    p = pairing(open_loop=True)
    assert p.on_estimate(MS, EST) is Verdict.UNUSED
    pair = p.on_reference(MS, 2.5, "V")
    assert isinstance(pair, Pair) and (pair.ns, pair.reference) == (MS, 2.5)
    assert all(math.isnan(v) for v in pair.estimate)


@pytest.mark.parametrize(("open_loop", "unit"), [(False, "V"), (True, "mm")])
def test_a_reference_in_the_other_loops_unit_is_dropped_and_counted(open_loop: bool,
                                                                    unit: str) -> None:
    p = pairing(open_loop=open_loop)
    p.on_estimate(MS, EST)
    assert p.on_reference(MS, 1.0, unit) is Verdict.WRONG_UNIT
    assert nonzero(p) == {"wrong_reference_unit": 1}
    assert p.latest_reference is None


def test_the_estimate_of_the_last_pair_again_is_a_resend_not_counted() -> None:
    p = pairing()
    p.on_estimate(MS, EST)
    p.on_reference(MS, 52.0, "mm")
    assert p.on_estimate(MS, EST) is Verdict.RESEND
    assert nonzero(p) == {"commands": 1}


def test_closed_loop_a_reference_of_the_last_pair_again_is_stale() -> None:
    p = pairing()
    p.on_estimate(MS, EST)
    p.on_reference(MS, 52.0, "mm")
    assert p.on_reference(MS, 52.0, "mm") is Verdict.STALE
    assert p.counts["stale_inputs"] == 1


def test_open_loop_the_reference_of_the_last_pair_again_is_a_resend() -> None:
    p = pairing(open_loop=True)
    p.on_reference(MS, 2.5, "V")
    assert p.on_reference(MS, 2.5, "V") is Verdict.RESEND
    assert p.on_estimate(MS, EST) is Verdict.RESEND
    assert p.counts["stale_inputs"] == 0


@pytest.mark.parametrize("lockstep", [True, False])
def test_inputs_older_than_the_last_pair_are_stale(lockstep: bool) -> None:
    p = pairing(lockstep=lockstep)
    p.on_reference(2 * MS, 52.0, "mm")
    assert isinstance(p.on_estimate(2 * MS, EST), Pair)
    assert p.on_estimate(MS, EST) is Verdict.STALE
    assert p.on_reference(MS, 51.0, "mm") is Verdict.STALE
    assert p.counts["stale_inputs"] == 2
    assert p.latest_reference == 52.0  # a stale reference is not held


def test_a_stamp_equal_to_the_initial_last_ns_is_stale_not_a_resend() -> None:
    p = pairing()
    assert p.on_estimate(-1, EST) is Verdict.STALE


@pytest.mark.parametrize("open_loop", [False, True])
def test_a_non_finite_estimate_is_counted_and_still_paired(open_loop: bool) -> None:
    p = pairing(lockstep=False, open_loop=open_loop)
    bad = (50.0, math.nan, 1.5)
    if not open_loop:
        p.on_reference(MS, 52.0, "mm")
        assert p.on_estimate(MS, bad) == Pair(MS, 52.0, bad)
    else:
        assert p.on_estimate(MS, bad) is Verdict.UNUSED
    assert p.counts["invalid_estimates"] == 1


@pytest.mark.parametrize("module", ["hydro_controller.pairing", "hydro_controller.laws"])
def test_the_rules_import_without_rclpy(module: str) -> None:
    code = f"import sys, {module}; sys.exit('rclpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
