"""Which references the trajectory generator publishes per pose (control/lookahead.py)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from zentrack.control.lookahead import Ahead, plan


def run(seqs: list[int], n: int) -> list[list[int]]:
    s, out = Ahead(), []
    for k in seqs:
        s, r = plan(s, k, n)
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


@given(st.lists(st.integers(0, 30), max_size=60), st.integers(0, 4))
def test_every_pose_has_its_tick_published_by_then(seqs: list[int], n: int) -> None:
    """Whatever the order of poses, by the time pose k is handled the references of ticks
    k … k+n have been published since the pose stream last went back."""
    s = Ahead()
    since: set[int] = set()
    last = None
    for k in seqs:
        if last is not None and k <= last:
            since = set()
        s, r = plan(s, k, n)
        since |= set(r)
        assert set(range(k, k + n + 1)) <= since
        last = k
