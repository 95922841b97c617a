"""check_stamps: dropped, duplicate, out-of-order and off-grid samples on the 1 kHz grid."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from hydro_bag import Gap, check_stamps
from hydro_plant.errors import ParameterError

P = 1_000_000  # [ns]
T0 = 1_700_000_000_000_000_000  # [ns]


def test_complete_grid_is_ok() -> None:
    r = check_stamps(T0 + P * np.arange(1000))
    assert r.ok
    assert (r.expected, r.missing, r.gaps) == (1000, 0, ())


def test_gaps_are_located_and_counted() -> None:
    k = np.r_[0:10, 13:20, 21:30]
    r = check_stamps(T0 + P * k)
    assert r.missing == 4
    assert r.gaps == (Gap(T0 + 10 * P, 3), Gap(T0 + 20 * P, 1))


def test_duplicates_and_out_of_order_are_told_apart() -> None:
    k = np.array([0, 1, 3, 2, 4, 4, 5, 2])
    r = check_stamps(T0 + P * k)
    assert r.missing == 0
    assert (r.duplicates, list(r.duplicate_indices)) == (2, [5, 7])
    assert (r.out_of_order, list(r.out_of_order_indices)) == (1, [3])


def test_missing_samples_at_the_ends_need_the_expected_range() -> None:
    k = np.arange(5, 10)
    assert check_stamps(T0 + P * k).missing == 0
    r = check_stamps(T0 + P * k, first_ns=T0, last_ns=T0 + 11 * P)
    assert r.missing == 7
    assert r.gaps == (Gap(T0, 5), Gap(T0 + 10 * P, 2))


def test_samples_outside_the_expected_range_are_counted() -> None:
    r = check_stamps(T0 + P * np.arange(10), first_ns=T0 + 2 * P, last_ns=T0 + 7 * P)
    assert (r.out_of_range, r.missing) == (4, 0)


def test_off_grid_stamps_are_reported_with_their_indices() -> None:
    s = T0 + P * np.arange(6)
    s[2] += 1
    s[4] -= 400_000
    assert list(check_stamps(s).off_grid_indices) == [2, 4]
    assert check_stamps(s, tolerance_ns=1).off_grid == 1


def test_empty_stamps() -> None:
    r = check_stamps(np.array([], dtype=np.int64))
    assert (r.n_samples, r.missing, r.first_ns) == (0, 0, None)
    r = check_stamps(np.array([], dtype=np.int64), first_ns=T0, last_ns=T0 + 9 * P)
    assert (r.missing, r.gaps) == (10, (Gap(T0, 10),))


@pytest.mark.parametrize("stamps, text", [
    (np.zeros((2, 2), dtype=np.int64), "1-D"),
    (np.array([1.0, 2.0]), "integer"),
])
def test_stamps_must_be_1d_integer_ns(stamps: np.ndarray, text: str) -> None:
    with pytest.raises(ParameterError, match=text):
        check_stamps(stamps)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(2, 400), data=st.data())
def test_report_matches_a_set_based_count(n: int, data: st.DataObject) -> None:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    kept = np.sort(rng.choice(n, size=data.draw(st.integers(1, n)), replace=False))
    # Duplicate some samples right after themselves, then swap some neighbours.
    dup_at = rng.random(kept.size) < data.draw(st.floats(0, 0.3))
    seq = np.repeat(kept, np.where(dup_at, 2, 1))
    r = check_stamps(T0 + P * seq)
    slots = set(kept.tolist())
    missing = set(range(int(kept.min()), int(kept.max()) + 1)) - slots
    assert r.missing == len(missing)
    assert r.duplicates == int(dup_at.sum())
    assert r.out_of_order == 0
    covered = {g.first_ns // P - T0 // P + i for g in r.gaps for i in range(g.missing)}
    assert covered == missing
    assert_array_equal(np.sort(T0 + P * seq)[np.r_[False, np.diff(np.sort(seq)) == 0]],
                       np.sort(T0 + P * seq[r.duplicate_indices]))


@settings(max_examples=100, deadline=None)
@given(n=st.integers(3, 300), swaps=st.integers(1, 20), seed=st.integers(0, 2**32 - 1))
def test_swapped_neighbours_are_out_of_order_not_missing(n: int, swaps: int,
                                                         seed: int) -> None:
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    # Swap disjoint neighbour pairs (i, i+1) at even positions.
    pairs = rng.choice(np.arange(0, n - 1, 2), size=min(swaps, n // 2), replace=False)
    for i in pairs:
        k[i], k[i + 1] = k[i + 1], k[i]
    r = check_stamps(T0 + P * k)
    assert (r.missing, r.duplicates) == (0, 0)
    assert r.out_of_order == pairs.size
    assert_array_equal(r.out_of_order_indices, np.sort(pairs + 1))
