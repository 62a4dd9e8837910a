"""Which references the trajectory generator publishes per pose (control/lookahead.py)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from zentrack.control.lookahead import Ahead, check, plan


def run(seqs: list[int], n: int, b: int = 1) -> list[list[int]]:
    s, out = Ahead(), []
    for k in seqs:
        s, r = plan(s, k, n, b)
        out.append(list(r))
    return out


def test_zero_lookahead_answers_each_pose() -> None:
    assert run([0, 1, 2, 5], 0) == [[0], [1], [2], [5]]


def test_lookahead_publishes_ahead_once() -> None:
    assert run([0, 1, 2, 3], 2) == [[0, 1, 2], [3], [4], [5]]


def test_restart_and_jumps_start_over() -> None:
    # robot restarted (seq back to 0), a repeated pose, a jump past what was published
    assert run([0, 1, 0, 0, 9], 1) == [[0, 1], [2], [0, 1], [0, 1], [9, 10]]


def test_a_skipped_tick_within_what_was_published() -> None:
    assert run([0, 2, 3], 2) == [[0, 1, 2], [3, 4], [5]]


def test_bad_lookahead() -> None:
    with pytest.raises(ValueError, match="lookahead"):
        plan(Ahead(), 0, -1)


def test_a_burst_goes_out_on_one_pose_in_b() -> None:
    # lookahead 1, burst 4: pose 0 publishes 0..4; poses 1-3 find tick k+1 out; pose 4 needs 5
    assert run(list(range(10)), 1, 4) == [
        [0, 1, 2, 3, 4], [], [], [], [5, 6, 7, 8], [], [], [], [9, 10, 11, 12], [],
    ]  # fmt: skip


def test_a_burst_keeps_the_lookahead_across_a_slow_link() -> None:
    # lookahead 3: every pose finds ticks k..k+3 out, a burst adds to that, never replaces it
    assert run(list(range(6)), 3, 2) == [[0, 1, 2, 3, 4], [], [5, 6], [], [7, 8], []]


def test_bad_burst_and_a_burst_past_what_a_controller_holds() -> None:
    with pytest.raises(ValueError, match="burst: must be >= 1"):
        plan(Ahead(), 0, 1, 0)
    check(1, 255, 256)
    with pytest.raises(ValueError, match=r"lookahead \+ burst: must be <= 256"):
        check(1, 256, 256)


@given(st.lists(st.integers(0, 30), max_size=60), st.integers(0, 4), st.integers(1, 6))
def test_every_pose_has_its_tick_published_by_then(seqs: list[int], n: int, b: int) -> None:
    """Whatever the order of poses, by the time pose k is handled the references of ticks
    k … k+n have been published since the pose stream last went back — with bursts of b as
    without (b = 1) — and never more than n + b - 1 ticks ahead of k."""
    s = Ahead()
    since: set[int] = set()
    last = None
    for k in seqs:
        if last is not None and k <= last:
            since = set()
        s, r = plan(s, k, n, b)
        since |= set(r)
        assert set(range(k, k + n + 1)) <= since
        assert s.next_tick <= k + n + b
        last = k
