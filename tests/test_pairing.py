"""The controller's pairing rules (zentrack.control.pairing), without Zenoh: times are made up."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zentrack.control.pairing import Pair, Pairing


def test_either_order_pairs_once() -> None:
    p: Pairing[str, str] = Pairing()
    assert p.on_pose(0, "p0", 0.0) is None
    assert p.on_ref(0, "r0", 0.01) == Pair(0, "p0", "r0")
    assert p.on_ref(1, "r1", 0.1) is None
    assert p.on_pose(1, "p1", 0.11) == Pair(1, "p1", "r1")
    assert p.stats.paired == 2 and p.waiting == (0, 0)


def test_first_reference_wins_while_waiting_for_its_pose() -> None:
    p: Pairing[str, str] = Pairing()
    assert p.on_ref(5, "first", 0.0) is None
    assert p.on_ref(5, "second", 0.0) is None
    assert p.stats.duplicate == 1
    assert p.on_pose(5, "pose", 0.0) == Pair(5, "pose", "first")


def test_reference_after_the_tick_was_answered_is_a_duplicate() -> None:
    p: Pairing[str, str] = Pairing()
    p.on_ref(5, "mine", 0.0)
    assert p.on_pose(5, "pose", 0.0) == Pair(5, "pose", "mine")
    # the trajectory generator's own answer to the same pose comes later: refused
    assert p.on_ref(5, "trajectory", 0.01) is None
    assert p.stats.duplicate == 1 and p.waiting == (0, 0)


def test_new_pose_of_an_answered_seq_is_a_new_tick() -> None:
    """A restarted robot counts from 0 again: its ticks are answered again."""
    p: Pairing[str, str] = Pairing()
    assert p.on_pose(0, "a", 0.0) is None and p.on_ref(0, "ra", 0.0) is not None
    assert p.on_pose(0, "b", 5.0) is None
    assert p.on_ref(0, "rb", 5.0) == Pair(0, "b", "rb")
    assert p.stats.duplicate == 0


def test_newer_pose_of_the_same_seq_replaces_a_waiting_one() -> None:
    p: Pairing[str, str] = Pairing()
    p.on_pose(3, "old", 0.0)
    p.on_pose(3, "new", 1.0)
    assert p.on_ref(3, "r", 1.0) == Pair(3, "new", "r")
    assert p.stats.replaced == 1 and p.stats.unpaired == 1


def test_seq_order_older_halves_are_dropped() -> None:
    p: Pairing[str, str] = Pairing()
    p.on_pose(1, "p1", 0.0)
    p.on_ref(2, "r2", 0.0)
    p.on_pose(3, "p3", 0.0)
    assert p.on_ref(3, "r3", 0.0) == Pair(3, "p3", "r3")
    assert p.waiting == (0, 0) and p.stats.unpaired == 2
    # tick 2's pose arriving now is kept (a restarted robot), but tick 2's old ref is gone
    assert p.on_pose(2, "p2", 0.0) is None


def test_stale_pair_is_consumed_not_answered() -> None:
    p: Pairing[str, str] = Pairing(stale_after=0.25)
    p.on_pose(7, "p", 0.0)
    assert p.on_ref(7, "r", 0.3) is None
    assert p.stats.stale == 1 and p.waiting == (0, 0)
    assert p.on_ref(7, "again", 0.32) is None and p.stats.duplicate == 1
    p.on_pose(8, "p", 1.0)
    assert p.on_ref(8, "r", 1.25) == Pair(8, "p", "r")  # exactly at the bound: answered


def test_window_drops_the_earliest_arrival_not_the_newest() -> None:
    """A flood of references for far-future ticks cannot push out the next tick's."""
    p: Pairing[str, str] = Pairing(window=4)
    for i in range(4):
        p.on_ref(10**15 + i, "junk", 0.0)
    p.on_ref(42, "needed", 0.0)  # newest arrival, smallest seq
    assert p.stats.unpaired == 1 and p.waiting == (0, 4)
    assert p.on_pose(42, "pose", 0.0) == Pair(42, "pose", "needed")


def test_answered_memory_is_bounded() -> None:
    p: Pairing[int, int] = Pairing(window=8)
    for k in range(100):
        p.on_pose(k, k, 0.0)
        p.on_ref(k, k, 0.0)
    assert len(p._answered) == 8
    assert p.on_ref(99, 0, 0.0) is None and p.stats.duplicate == 1


@pytest.mark.parametrize("kw", [{"stale_after": 0.0}, {"stale_after": -1.0}, {"window": 0}])
def test_bad_parameters_fail_naming_the_field(kw) -> None:
    with pytest.raises(ValueError, match=next(iter(kw))):
        Pairing(**kw)


events = st.lists(
    st.tuples(st.sampled_from(["pose", "ref"]), st.integers(0, 12), st.floats(0, 0.2)),
    max_size=80,
)


@settings(max_examples=300, deadline=None)
@given(events)
def test_properties(evs) -> None:
    """Whatever arrives: each pose answered at most once, with the first reference for its
    tick since that pose; every input accounted for; nothing grows past the window."""
    p: Pairing[tuple[int, int], tuple[int, int]] = Pairing(stale_after=math.inf, window=5)
    now = 0.0
    answered: list[Pair] = []
    for i, (kind, seq, dt) in enumerate(evs):
        now += dt
        out = p.on_pose(seq, (seq, i), now) if kind == "pose" else p.on_ref(seq, (seq, i), now)
        if out is not None:
            answered.append(out)
        assert p.waiting[0] <= 5 and p.waiting[1] <= 5
    poses = [(pr.pose) for pr in answered]
    assert len(poses) == len(set(poses)), "a pose answered twice"
    for pr in answered:
        assert pr.pose[0] == pr.ref[0] == pr.seq
    n_ref = sum(1 for k, *_ in evs if k == "ref")
    s = p.stats
    # each reference: paired (or stale), refused as a duplicate, dropped, or still waiting
    assert n_ref >= s.paired + s.duplicate
    assert s.paired == len(answered)


def test_a_reference_ahead_of_its_pose_is_not_stale() -> None:
    """References may be published ahead (control/lookahead.py): only the pose's age counts."""
    p: Pairing[str, str] = Pairing(stale_after=0.25)
    assert p.on_ref(9, "early", 0.0) is None
    assert p.on_pose(9, "pose", 5.0) == Pair(9, "pose", "early")
    assert p.stats.stale == 0


def test_a_restarted_pose_stream_forgets_answered_ticks() -> None:
    """After a robot restart (seq back to 0), references for ticks answered before the restart
    are accepted again — including those a generator publishes ahead."""
    p: Pairing[str, str] = Pairing()
    for k in range(5):
        p.on_pose(k, f"p{k}", 0.0)
        p.on_ref(k, f"r{k}", 0.0)
    assert p.on_pose(0, "again", 1.0) is None
    assert p.on_ref(0, "r0'", 1.0) == Pair(0, "again", "r0'")
    assert p.on_ref(1, "r1'", 1.0) is None and p.stats.duplicate == 0
    assert p.on_pose(1, "p1'", 1.1) == Pair(1, "p1'", "r1'")
