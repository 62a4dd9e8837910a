"""Which references a trajectory generator publishes on each pose (pure).

Tick k of a robot has stamp k·T, and the reference depends on time only, so the reference of a
later tick can be published before that tick's pose exists.  With ``lookahead`` N, pose k
makes the generator publish the references of ticks k … k+N that it has not published yet:
after the first pose, tick k's reference was published at pose k−N, so a controller already
has it when pose k arrives and answers at once — one hop less per tick (pose → controller →
robot instead of pose → trajectory → controller → robot).  N = 0 is "answer each pose".

With ``burst`` B > 1 the references go out B at a time: a pose that finds the reference of
tick k+N still unpublished publishes ticks up to k+N+B−1, and the next B−1 poses publish
nothing.  Every pose still finds its N ticks ahead published (so B changes no answer); what
changes is the cost.  One burst leaves the generator in one go, so Zenoh sends it in one
batch: one write, one wake-up of each subscriber (controllers, logger) for B references
instead of B — in lockstep, where the generator answers a pose every few hundred µs, that
wake-up per reference was CPU on the core the robot and its controller share (docs/
performance.md, "Reference bursts").  The generator is then up to N+B−1 ticks ahead: what a
frozen generator leaves the robot to run on, which is why realtime keeps B = 1.

A pose whose seq does not follow the previous one forwards (a restarted robot counting from 0
again, a repeated pose, a jump past what was published) starts over at its own tick, so every
tick still gets its reference.
"""

from __future__ import annotations

from typing import NamedTuple

#: the defaults of a timing mode: lookahead N, burst B (a scenario's robot may set either)
DEFAULT_LOOKAHEAD = {"lockstep": 1, "realtime": 0}
DEFAULT_BURST = {"lockstep": 32, "realtime": 1}


def resolve(timing: str, lookahead: int | None, burst: int | None) -> tuple[int, int]:
    """(lookahead, burst): the ones given, else the timing mode's defaults."""
    return (
        DEFAULT_LOOKAHEAD[timing] if lookahead is None else lookahead,
        DEFAULT_BURST[timing] if burst is None else burst,
    )


class Ahead(NamedTuple):
    last_pose: int | None = None  # seq of the previous pose
    next_tick: int = 0  # first tick whose reference is not published yet


def check(lookahead: int, burst: int, window: int | None = None) -> None:
    """ValueError unless ``lookahead`` >= 0, ``burst`` >= 1 and (``window``: the references a
    controller holds per robot) every reference published ahead is kept: at most
    ``lookahead + burst - 1`` of them besides the pose's own."""
    if lookahead < 0:
        raise ValueError(f"lookahead: must be >= 0, got {lookahead}")
    if burst < 1:
        raise ValueError(f"burst: must be >= 1, got {burst}")
    if window is not None and lookahead + burst > window:
        raise ValueError(
            f"lookahead + burst: must be <= {window} (the references a controller holds "
            f"per robot), got {lookahead} + {burst}"
        )


def plan(s: Ahead, k: int, lookahead: int, burst: int = 1) -> tuple[Ahead, range]:
    """(new state, ticks to publish now) for pose ``k``."""
    check(lookahead, burst)
    fresh = s.last_pose is None or k <= s.last_pose or k > s.next_tick
    start = k if fresh else max(s.next_tick, k)
    end = k + lookahead + 1  # exclusive: what must be out by now
    if start < end:  # some of it is not: this pose publishes a burst
        end += burst - 1
    return Ahead(last_pose=k, next_tick=max(end, start)), range(start, end)
