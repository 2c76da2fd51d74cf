"""rwmu_data.resample: as-of resampling on integer-ns grids, checked against values worked out by hand."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal

from rwmu_data.resample import any_within, frame_grid, latest, next_after, runs, sort_dedup


def col(*v) -> np.ndarray:
    """A one-column value array, shape (n, 1)."""
    return np.asarray(v, dtype=np.float64)[:, None]


# --- sort_dedup -------------------------------------------------------------------------------------


def test_sort_dedup_sorts_counts_out_of_order_and_keeps_the_later_duplicate():
    # Arrival order:   10   30   20   30   40   35      (values = arrival number)
    # diffs:             +20  -10  +10  +10  -5     -> 2 samples earlier than their predecessor
    stamps = np.array([10, 30, 20, 30, 40, 35], dtype=np.int64)
    values = col(1, 2, 3, 4, 5, 6)
    s, v, rep = sort_dedup(stamps, values)
    # Stable sort: 10(1) 20(3) 30(2) 30(4) 35(6) 40(5); of the two 30s the later arrival (4) is kept.
    assert_array_equal(s, [10, 20, 30, 35, 40])
    assert_array_equal(v, col(1, 3, 4, 6, 5))
    assert (rep.out_of_order, rep.duplicates) == (2, 1)


def test_sort_dedup_three_equal_stamps_keep_the_last_arrival():
    # Same stamp three times (a re-sent message): one survives, the third arrival; equal is not "out of order".
    s, v, rep = sort_dedup(np.array([5, 5, 5], dtype=np.int64), col(1, 2, 3))
    assert_array_equal(s, [5])
    assert_array_equal(v, col(3))
    assert (rep.out_of_order, rep.duplicates) == (0, 2)


def test_sort_dedup_empty_and_single():
    s, v, rep = sort_dedup(np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    assert s.shape == (0,) and v.shape == (0, 2) and (rep.out_of_order, rep.duplicates) == (0, 0)
    s, v, rep = sort_dedup(np.array([7], dtype=np.int64), col(1.5))
    assert_array_equal(s, [7])
    assert_array_equal(v, col(1.5))
    assert (rep.out_of_order, rep.duplicates) == (0, 0)


# --- latest (as-of) -----------------------------------------------------------------------------------

STAMPS = np.array([100, 200, 300], dtype=np.int64)
VALUES = col(1, 2, 3)


def test_latest_is_as_of_with_inclusive_max_age():
    grid = np.array([50, 100, 150, 200, 299, 300, 330, 331], dtype=np.int64)
    out, valid, age = latest(STAMPS, VALUES, grid, max_age_ns=30)
    # t=50:  nothing at or before           -> invalid, age -1
    # t=100: sample 100 (equality counts)   -> 1, age 0
    # t=150: sample 100, age 50 > 30        -> invalid (age still reported)
    # t=200: sample 200                     -> 2, age 0
    # t=299: sample 200, age 99             -> invalid (300 is in the future: no look-ahead)
    # t=300: sample 300                     -> 3, age 0
    # t=330: sample 300, age 30 == max_age  -> 3 (boundary inclusive)
    # t=331: sample 300, age 31             -> invalid
    assert_array_equal(valid, [False, True, False, True, False, True, True, False])
    assert_array_equal(age, [-1, 0, 50, 0, 99, 0, 30, 31])
    assert_array_equal(out, col(0, 1, 0, 2, 0, 3, 3, 0))  # invalid rows are zero, never a stale value


def test_latest_on_an_empty_stream_is_invalid_everywhere():
    out, valid, age = latest(np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.array([0, 10]), max_age_ns=5)
    assert out.shape == (2, 2) and not out.any()
    assert_array_equal(valid, [False, False])
    assert_array_equal(age, [-1, -1])


# --- next_after (actions) -----------------------------------------------------------------------------


def test_next_after_takes_first_sample_at_or_after_within_max_age():
    grid = np.array([90, 100, 101, 284, 285, 301], dtype=np.int64)
    out, valid, delay = next_after(STAMPS, VALUES, grid, max_age_ns=15)
    # t=90:  next is 100, delay 10          -> 1
    # t=100: 100 itself (equality counts)   -> 1, delay 0
    # t=101: next is 200, delay 99 > 15     -> invalid
    # t=284: next 300, delay 16             -> invalid
    # t=285: next 300, delay 15 == max_age  -> 3 (inclusive)
    # t=301: nothing after                  -> invalid, delay -1
    assert_array_equal(valid, [True, True, False, False, True, False])
    assert_array_equal(delay, [10, 0, 99, 16, 15, -1])
    assert_array_equal(out, col(1, 1, 0, 0, 3, 0))


def test_next_after_on_an_empty_stream_is_invalid_everywhere():
    out, valid, delay = next_after(np.zeros(0, dtype=np.int64), np.zeros((0, 1)), np.array([0, 10]), 5)
    assert_array_equal(valid, [False, False])
    assert_array_equal(delay, [-1, -1])
    assert_array_equal(out, col(0, 0))


# --- any_within (contacts) ----------------------------------------------------------------------------


def test_any_within_uses_the_half_open_frame_interval_then_falls_back_to_latest():
    # Two contact flags (A, B) sampled at:  0     10     20     30     60
    stamps = np.array([0, 10, 20, 30, 60], dtype=np.int64)
    flags = np.array([[1, 0], [1, 0], [0, 1], [1, 0], [0, 1]], dtype=np.float64)
    grid = np.array([-5, 0, 20, 40, 55, 61, 90, 91], dtype=np.int64)
    out, valid, age = any_within(stamps, flags, grid, period_ns=20, max_age_ns=30)
    # t=-5: (-25, -5] empty, nothing before           -> invalid, age -1
    # t=0:  (-20, 0]  = {0: A}                        -> A
    # t=20: (0, 20]   = {10: A, 20: B}; 0 excluded    -> A and B (latest alone, 20, would say only B)
    # t=40: (20, 40]  = {30: A}; 20 (B) excluded      -> A
    # t=55: (35, 55]  empty -> latest 30 (A), age 25  -> A, age 25
    # t=61: (41, 61]  = {60: B}                       -> B
    # t=90: (70, 90]  empty -> latest 60 (B), age 30  -> B (max_age inclusive)
    # t=91: (71, 91]  empty -> latest 60, age 31      -> invalid
    expected = np.array([[0, 0], [1, 0], [1, 1], [1, 0], [1, 0], [0, 1], [0, 1], [0, 0]], dtype=np.float64)
    assert_array_equal(out, expected)
    assert_array_equal(valid, [False, True, True, True, True, True, True, False])
    assert_array_equal(age, [-1, 0, 0, 0, 25, 0, 30, 31])  # a sample inside the interval counts as fresh


# --- frame_grid and runs ------------------------------------------------------------------------------


def test_frame_grid_is_exact_integer_ns():
    t0 = 1_700_000_000_001_000_000  # 2023-11-14 in ns: float64 spaces such numbers 256 ns apart
    period = 20_000_000  # 50 fps
    # t_end = t0 + 60 ms: k = 0..3; one ns less: k = 0..2 (t_end is inclusive, never exceeded)
    assert_array_equal(frame_grid(t0, t0 + 60_000_000, period), [t0, t0 + 20_000_000, t0 + 40_000_000, t0 + 60_000_000])
    assert_array_equal(frame_grid(t0, t0 + 59_999_999, period), [t0, t0 + 20_000_000, t0 + 40_000_000])
    assert_array_equal(frame_grid(t0, t0, period), [t0])
    assert frame_grid(t0, t0 - 1, period).shape == (0,)
    # One hour at 50 fps: 3600 * 50 + 1 = 180_001 frames, every step exactly 20 ms, the last exactly t0 + 3600 s.
    g = frame_grid(t0, t0 + 3600 * 10**9, period)
    assert g.dtype == np.int64 and len(g) == 180_001
    assert int(g[-1]) == t0 + 3600 * 10**9
    assert (np.diff(g) == period).all()
    assert int(g[12345]) == t0 + 12345 * period


def test_runs_are_half_open_true_ranges():
    assert runs(np.array([False, True, True, False, True])) == [(1, 3), (4, 5)]
    assert runs(np.array([True, True, True])) == [(0, 3)]
    assert runs(np.array([False, False])) == []
    assert runs(np.array([], dtype=bool)) == []
    assert runs(np.array([True, False, False, True])) == [(0, 1), (3, 4)]
