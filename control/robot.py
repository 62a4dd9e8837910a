"""One lockstep robot tick, pure: the robot side of a tick that ``zentrack simulate``
(:func:`zentrack.control.simulate.simulate_robot`) and the robot process in lockstep
(``components/robot_process.py``) both run, so a launched lockstep run equals the in-process one by
construction, not only by test.

A tick k: :func:`start_tick` (a select that is due takes effect, the plant is measured: a
pose, or ``None`` for a drop-out); then either :func:`dropout_tick` (nothing was published:
the base holds the command it applied last, over the tick) or, once the controllers answered,
:func:`end_tick` (the supervisor decides on tick k's answers — selection, velocity and
acceleration limits, timeout — and the plant moves under the decision for one period).
The robot process runs :func:`decide_tick` (fallback → decide → shadow) in both timing modes:
lockstep then :func:`advance`s the plant, realtime hands the decision to its backend.  A
robot with fallback rules calls :func:`fallback_tick` just before :func:`end_tick`: the rules
may change the selection at tick k — only to a controller whose answer to tick k is in (in
process every finite one is; over Zenoh the robot waits for the possible targets' answers
before evaluating, docs/control.md).  Where the answers come from — in-process calls or Zenoh — is the
caller's business; so are the selects (they need the set of live controllers).

The plant's scheduled events (``PlantParams.events``: drift, payload steps, slip onset) are
resolved inside ``plant_step`` / ``plant_measure`` at the plant's own time
(``control.plant.params_at``), so this tick, and the realtime robot's steps, see one schedule.

The plant is whatever ``spec.plant`` is — the analytic :class:`~zentrack.control.plant.PlantParams`
or a physics backend's plant (``control.plant.Plant``: init / step / measure on explicit state).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from zentrack.control import fallback as fb
from zentrack.control import shadow as shd
from zentrack.control import supervisor as sup
from zentrack.control.spec import RobotSpec


@dataclass(frozen=True)
class RobotState:
    """The robot between ticks: its plant and its supervisor (whose last decision is the
    command the base holds)."""

    plant: Any
    sv: sup.SupervisorState
    #: the candidates' shadow scores (None: the robot has no ``[robots.shadow]``)
    shadow: shd.ShadowState | None = None

    @property
    def held(self) -> tuple[float, float]:
        """The command the base holds: the supervisor's last decision."""
        return self.sv.applied


def start_tick(
    spec: RobotSpec, s: RobotState
) -> tuple[RobotState, Any, tuple[tuple[str, str], ...]]:
    """(state, measured pose or None for a drop-out, the supervisor's events)."""
    sv, events = sup.begin_tick(s.sv)
    return replace(s, sv=sv), spec.plant.measure(s.plant), events


def dropout_tick(spec: RobotSpec, s: RobotState, T: float) -> RobotState:
    """A tick without a pose: nobody could answer, the base holds its last command."""
    return replace(s, plant=spec.plant.step(s.plant, s.held[0], s.held[1], T))


def fallback_rules(spec: RobotSpec, T: float) -> fb.Rules | None:
    """The robot's checked fallback rules (None: it has none); cached."""
    return None if spec.fallback is None else fb.compile_rules(spec.fallback, T)


def fallback_tick(
    spec: RobotSpec,
    s: RobotState,
    k: int,
    T: float,
    gains: Mapping[str, fb.Gains],
    now: float | None = None,
) -> tuple[RobotState, tuple[tuple[str, str], ...]]:
    """The fallback rules on tick k's answers (``gains``: the controllers' ControllerStates,
    latest per controller; ``now``: None in lockstep, the robot's clock in realtime): (state,
    events — non-empty when the selection changed)."""
    rules = fallback_rules(spec, T)
    if rules is None:
        return s, ()
    if now is None:
        sv, events = sup.fallback_lockstep(s.sv, spec.safety, rules, k, T, gains)
    else:
        sv, events = sup.fallback_realtime(s.sv, spec.safety, rules, now, k, T, gains)
    return replace(s, sv=sv, shadow=fallback_trust(s.shadow, sv, events)), events


def fallback_trust(
    st: shd.ShadowState | None, sv: sup.SupervisorState, events: tuple[tuple[str, str], ...]
) -> shd.ShadowState | None:
    """A ``fallback`` (not a return) withdraws the promotion gate's trust in its origin."""
    if any(kind == "fallback" for kind, _ in events):
        return shd.distrust(st, sv.fallback.origin)
    return st


def _decide(
    spec: RobotSpec, s: RobotState, k: int, T: float, now: float | None
) -> tuple[RobotState, sup.Decision]:
    """The supervisor's decision on tick k (lockstep: on tick k's answers; realtime: at
    ``now``), then the candidates' scores (control/shadow.py; their Events join the
    decision's).  The plant does not move."""
    if now is None:
        sv, dec = sup.decide_lockstep(s.sv, spec.safety, k, T)
    else:
        sv, dec = sup.decide(s.sv, spec.safety, now, k, T)
    sh, sev = shd.score(s.shadow, spec.safety, T, sv.selected, sv.latest, k, now)
    return replace(s, sv=sv, shadow=sh), dec._replace(events=dec.events + sev) if sev else dec


def decide_tick(
    spec: RobotSpec,
    s: RobotState,
    k: int,
    T: float,
    gains: Mapping[str, fb.Gains],
    now: float | None = None,
) -> tuple[RobotState, sup.Decision]:
    """The robot's decision of tick k in both timing modes, in one order: the fallback rules
    (:func:`fallback_tick`), the supervisor's decision, the shadow scores.  ``now``: None in
    lockstep (tick k's answers), the robot's clock in realtime (a command's age decides).
    The decision's events: the fallback's, the supervisor's, the shadow's.  The plant does
    not move: lockstep then :func:`advance`s it; realtime hands the decision to the backend."""
    s, fev = fallback_tick(spec, s, k, T, gains, now)
    s, dec = _decide(spec, s, k, T, now)
    return s, dec._replace(events=fev + dec.events) if fev else dec


def advance(spec: RobotSpec, s: RobotState, dec: sup.Decision, T: float) -> RobotState:
    """The plant moves under the decision for one period."""
    return replace(s, plant=spec.plant.step(s.plant, dec.v, dec.w, T))


def end_tick(spec: RobotSpec, s: RobotState, k: int, T: float) -> tuple[RobotState, sup.Decision]:
    """Decide on tick k's answers (already in ``s.sv`` through ``supervisor.on_cmd``; the
    fallback rules, when the caller has them, already applied: :func:`fallback_tick`), score
    the candidates' answers and move the plant under the decision for one period — what
    :func:`decide_tick` then :func:`advance` do, without the fallback step."""
    s, dec = _decide(spec, s, k, T, None)
    return advance(spec, s, dec, T), dec


__all__ = [
    "RobotState",
    "advance",
    "decide_tick",
    "dropout_tick",
    "end_tick",
    "fallback_rules",
    "fallback_tick",
    "fallback_trust",
    "start_tick",
]
