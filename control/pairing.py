"""Pairing poses with the references that answer them (pure: no I/O, the clock is an argument).

The controller process's core.  A *tick* is one pose with sequence number ``k``; the reference
that answers it carries ``pose_seq = k``.  The two halves may arrive in either order; the law is
stepped once per pair, in arrival order of the second half.  The rules (docs/runtime.md,
"Pairing"):

- **first reference wins.** The first reference claiming ``pose_seq = k`` pairs with tick ``k``.
  A later reference for the same ``k`` — while the first is still waiting for its pose, or after
  the tick was answered — is refused and counted ``duplicate``: a tick is answered at most once,
  and an answered tick is never revised.  (Two references per tick mean two trajectory
  generators, or a replay; neither may steer the robot twice.)
- **a new pose of seq k is a new tick.** A pose with the seq of an answered tick opens tick
  ``k`` anew, so its reference is accepted once more; a pose older than the last answered tick
  (a restarted robot counts from 0 again) forgets every answered tick.  A pose replacing a pose
  of the same seq that is still waiting replaces it (the older one is counted ``unpaired``).
- **seq order.** Answering tick ``k`` drops every half still waiting for a tick older than ``k``
  (counted ``unpaired``): an old tick is never answered after a newer one.
- **staleness.** A pair whose pose arrived more than ``stale_after`` seconds before its
  reference is consumed but not answered (counted ``stale``): a frozen trajectory's backlog
  must not become commands for a robot that has moved on.  A reference waiting for its pose is
  never stale by itself (a generator may publish references ahead, control/lookahead.py: they
  depend on time only).  Lockstep uses ``stale_after = inf``.
- **bounded.** At most ``window`` halves wait on each side; beyond that the one that arrived
  first is dropped (counted ``unpaired``) — never the newest, so a flood of references for
  far-future ticks cannot push out the one the next pose needs.  The memory of answered ticks
  (for refusing duplicates) holds the last ``window`` ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Generic, NamedTuple, TypeVar

P = TypeVar("P")
R = TypeVar("R")

#: halves waiting for their partner, per side, and answered ticks remembered
PAIR_WINDOW = 256


class Pair(NamedTuple, Generic[P, R]):
    seq: int
    pose: P
    ref: R


@dataclass
class PairingStats:
    paired: int = 0  # pairs handed out to be answered
    stale: int = 0  # pairs consumed but too old to answer
    duplicate: int = 0  # references refused: their tick already had one
    unpaired: int = 0  # halves dropped without a partner (older tick answered, or window)
    replaced: int = 0  # poses replaced by a newer pose of the same seq while waiting

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Pairing(Generic[P, R]):
    """Poses and references in, pairs out.  ``now`` (seconds, any monotonic clock) is passed
    to every call, so a test drives it with made-up times and a log can be replayed."""

    stale_after: float = math.inf
    window: int = PAIR_WINDOW
    stats: PairingStats = field(default_factory=PairingStats)
    _poses: dict[int, P] = field(default_factory=dict)
    _refs: dict[int, R] = field(default_factory=dict)
    _pose_at: dict[int, float] = field(default_factory=dict)  # seq -> its pose's arrival
    _answered: dict[int, None] = field(default_factory=dict)  # ordered set, bounded

    def __post_init__(self) -> None:
        if not self.stale_after > 0:
            raise ValueError(f"stale_after: must be > 0, got {self.stale_after}")
        if self.window < 1:
            raise ValueError(f"window: must be >= 1, got {self.window}")

    # ---- inputs --------------------------------------------------------------------------

    def on_pose(self, seq: int, pose: P, now: float) -> Pair[P, R] | None:
        """A pose of tick ``seq`` arrived: the pair if its reference is already here."""
        if self._answered and seq < next(reversed(self._answered)):
            self._answered.clear()  # the pose stream went back: a restarted robot
        self._answered.pop(seq, None)  # a new pose of this seq: a new tick
        if seq in self._poses:
            del self._poses[seq]  # re-insert: the newest arrival goes last
            self.stats.replaced += 1
            self.stats.unpaired += 1
        self._poses[seq] = pose
        self._pose_at[seq] = now
        if seq not in self._refs:
            self._bound(self._poses)
            return None
        return self._take(seq, now)

    def on_ref(self, seq: int, ref: R, now: float) -> Pair[P, R] | None:
        """A reference for tick ``seq`` arrived: the pair if its pose is already here; None
        also when it is refused as a duplicate (see ``stats.duplicate``)."""
        if seq in self._refs or seq in self._answered:
            self.stats.duplicate += 1
            return None
        self._refs[seq] = ref
        if seq not in self._poses:
            self._bound(self._refs)
            return None
        return self._take(seq, now)

    # ---- state ---------------------------------------------------------------------------

    @property
    def waiting(self) -> tuple[int, int]:
        """(poses, references) waiting for their partner."""
        return len(self._poses), len(self._refs)

    # ---- internals -----------------------------------------------------------------------

    def _take(self, k: int, now: float) -> Pair[P, R] | None:
        pose, ref = self._poses.pop(k), self._refs.pop(k)
        pose_at = self._pose_at.pop(k, now)
        for d in (self._poses, self._refs):
            for old in [s for s in d if s < k]:
                del d[old]
                self._pose_at.pop(old, None)
                self.stats.unpaired += 1
        self._answered[k] = None
        while len(self._answered) > self.window:
            del self._answered[next(iter(self._answered))]
        if now - pose_at > self.stale_after:
            self.stats.stale += 1
            return None
        self.stats.paired += 1
        return Pair(k, pose, ref)

    def _bound(self, d: dict[int, P] | dict[int, R]) -> None:
        while len(d) > self.window:
            oldest = next(iter(d))  # insertion order == arrival order
            del d[oldest]
            if oldest not in self._poses:
                self._pose_at.pop(oldest, None)
            self.stats.unpaired += 1
