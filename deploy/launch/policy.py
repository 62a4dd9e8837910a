"""The launcher's supervision rules as pure objects (the clock is an argument): restart
backoff and the hung-component watchdog.  ``deploy/launch/launcher.py`` feeds them events and acts
on their answers; the tests drive them with made-up times.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from zentrack.config.scenario import Supervision


@dataclass(frozen=True)
class RestartPolicy:
    """Exponential backoff with a burst limit in a sliding window (``[supervision]``)."""

    delay: float
    delay_max: float
    burst: int
    interval: float

    @classmethod
    def of(cls, sup: Supervision) -> RestartPolicy:
        return cls(
            sup.restart_delay, sup.restart_delay_max, sup.restart_burst, sup.restart_interval
        )

    def recent(self, restarts: Iterable[float], now: float) -> int:
        """How many of the earlier restarts (their times) are within the window."""
        return sum(1 for t in restarts if now - t < self.interval)

    def next_delay(self, restarts: Sequence[float], now: float) -> float | None:
        """How long to wait before restarting a component that just exited at ``now`` after
        ``restarts`` (times of its earlier restarts); None: the burst is used up, give up."""
        n = self.recent(restarts, now)
        if n >= self.burst:
            return None
        return min(self.delay * 2.0**n, self.delay_max)


@dataclass
class Heartbeats:
    """Which running components went silent (beats and checks from Zenoh's and the watch
    thread, arm/disarm from the launcher's: each a single dict operation).  Each component has
    output keys (what it puts on every tick) and its needs: the groups of input keys it
    answers together — a controller needs a robot's pose *and* its reference, a trajectory a
    robot's pose; one group per robot it serves; none for a robot.  A component is hung when,
    ``hung_after`` s after it was armed (it became ready), none of its outputs has arrived for
    ``hung_after`` s while every input of one of its groups has: a controller without
    references (its trajectory stopped) has nothing to answer and is idle, not hung.  Each
    hang is reported once, until the component is re-armed (restarted and ready again: the
    launcher arms it on every start) or beats again."""

    hung_after: float
    outputs: dict[str, tuple[str, ...]] = field(default_factory=dict)
    needs: dict[str, tuple[tuple[str, ...], ...]] = field(default_factory=dict)
    last: dict[str, float] = field(default_factory=dict)  # key -> last arrival
    armed: dict[str, float] = field(default_factory=dict)  # label -> when
    reported: set[str] = field(default_factory=set)

    def watch(
        self, label: str, outputs: Sequence[str], needs: Sequence[Sequence[str]] = ()
    ) -> None:
        """Watch ``label``: its ``outputs``, and ``needs`` (groups of input keys, each
        answered only once all of its keys arrive)."""
        if isinstance(needs, str) or any(isinstance(g, str) for g in needs):
            raise TypeError(f"{label}: needs is a sequence of key groups, got {needs!r}")
        self.outputs[label] = tuple(outputs)
        self.needs[label] = tuple(tuple(g) for g in needs)

    def keys(self) -> set[str]:
        ins = (k for groups in self.needs.values() for g in groups for k in g)
        return {*(k for ks in self.outputs.values() for k in ks), *ins}

    def watched(self, label: str) -> bool:
        return label in self.outputs

    def beat(self, key: str, now: float) -> None:
        self.last[key] = now

    def arm(self, label: str, now: float) -> None:
        """(Re)start watching ``label`` from ``now`` (it became ready, or was restarted)."""
        self.armed[label] = now
        self.reported.discard(label)

    def disarm(self, label: str) -> None:
        self.armed.pop(label, None)

    def _fresh(self, key: str, since: float, now: float) -> bool:
        return self.last.get(key, -1e300) >= max(since, now - self.hung_after)

    def check(self, now: float) -> list[str]:
        """The labels that just became hung."""
        hung = []
        # a copy: the launcher arms and disarms from its own thread (single dict operations)
        for label, t_armed in list(self.armed.items()):
            if label in self.reported or now - t_armed < self.hung_after:
                continue
            outs, needs = self.outputs.get(label, ()), self.needs.get(label, ())
            if not outs or any(self._fresh(k, t_armed, now) for k in outs):
                continue
            if needs and not any(all(self._fresh(k, t_armed, now) for k in g) for g in needs):
                continue  # nothing to answer: idle
            self.reported.add(label)
            hung.append(label)
        return hung

    def silent_for(self, label: str, now: float) -> float:
        """Seconds since the last output of ``label`` (or since it was armed)."""
        t = max(
            [self.armed.get(label, now), *(self.last.get(k, -1e300) for k in self.outputs[label])]
        )
        return now - t


__all__ = ["Heartbeats", "RestartPolicy"]
