"""Which references a trajectory generator publishes on each pose (pure).

Tick k of a robot has stamp k·T, and the reference depends on time only, so the reference of a
later tick can be published before that tick's pose exists.  With ``lookahead`` N, pose k
makes the generator publish the references of ticks k … k+N that it has not published yet:
after the first pose, tick k's reference was published at pose k−N, so a controller already
has it when pose k arrives and answers at once — one hop less per tick (pose → controller →
robot instead of pose → trajectory → controller → robot).  N = 0 is "answer each pose".

A pose whose seq does not follow the previous one forwards (a restarted robot counting from 0
again, a repeated pose, a jump past what was published) starts over at its own tick, so every
tick still gets its reference.
"""

from __future__ import annotations

from typing import NamedTuple


class Ahead(NamedTuple):
    last_pose: int | None = None  # seq of the previous pose
    next_tick: int = 0  # first tick whose reference is not published yet


def plan(s: Ahead, k: int, lookahead: int) -> tuple[Ahead, range]:
    """(new state, ticks to publish now) for pose ``k``."""
    if lookahead < 0:
        raise ValueError(f"lookahead: must be >= 0, got {lookahead}")
    fresh = s.last_pose is None or k <= s.last_pose or k > s.next_tick
    start = k if fresh else max(s.next_tick, k)
    end = k + lookahead + 1  # exclusive
    return Ahead(last_pose=k, next_tick=max(end, start)), range(start, end)
