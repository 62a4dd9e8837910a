"""Fallback rules (control/fallback.py): the rule language, the state machine, the supervisor's
hooks, the printed law guarded by a fallback in process, and one launched lockstep run."""

from __future__ import annotations

import builtins
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.control import fallback as fb
from zentrack.control import supervisor as sup
from zentrack.control.limits import limit
from zentrack.deploy.experiments.simulate_cmd import simulate_one

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
T = 0.1
ALL_NAN = dict(ex=math.nan, ey=math.nan, kx=math.nan, ky=math.nan)


def env(**kw: float | bool) -> dict[str, float | bool]:
    base: dict[str, float | bool] = {
        n: (False if t == "bool" else 0.0) for n, (t, _) in fb.QUANTITIES.items()
    }
    base.update(kw)
    return base


# ---------------------------------------------------------------------------------------------
# the language
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "values", "expected"),
    [
        ("abs(kx) > 10", {"kx": -11.0}, True),
        ("abs(kx) > 10", {"kx": 9.0}, False),
        ("sat_w", {"sat_w": True}, True),
        ("not late and (rho < 0.05 or min(kx, ky) < 0)", {"rho": 1.0, "ky": -1.0}, True),
        ("not late and (rho < 0.05 or min(kx, ky) < 0)", {"late": True, "ky": -1.0}, False),
        ("0 < rho <= 1", {"rho": 1.0}, True),
        ("0 < rho <= 1", {"rho": 1.5}, False),
        ("-kx > 2 * ky - 1 / 2", {"kx": -1.0, "ky": 0.7}, True),
        ("max(v, w, 1) >= 1.5", {"w": 2.0}, True),
        ("v / 0 > 1 or v / 0 <= 1", {"v": 1.0}, False),  # x / 0 is NaN
        ("kx != kx", {"kx": math.nan}, True),  # IEEE: NaN is the one value not equal to itself
        ("max(kx, 1) > 0", {"kx": math.nan}, False),  # min/max of a NaN: NaN, in any order
        ("max(1, kx) > 0", {"kx": math.nan}, False),
        ("error_growth > 0.5 for 1 s", {"error_growth": 0.6}, True),
    ],
)
def test_rules_parse_and_evaluate(text: str, values: dict, expected: bool) -> None:
    rule = fb.parse_rule(text, "when[0]", T)
    assert rule.cond(env(**values)) is expected
    assert set(rule.names) <= set(fb.QUANTITIES)


@pytest.mark.parametrize(
    ("text", "ticks"),
    [("kx > 1", 1), ("kx > 1 for 0 s", 1), ("kx > 1 for 1 s", 10), ("sat_w for 2 s", 20),
     ("kx > 1 for 0.25s", 2), ("kx > 1   for 3 s  ", 30)],
)  # fmt: skip
def test_for_durations_count_in_ticks(text: str, ticks: int) -> None:
    assert fb.parse_rule(text, "when[0]", T).ticks == ticks


@pytest.mark.parametrize(
    ("text", "reason", "column"),
    [
        ("abs(kz) > 10", "unknown name 'kz' (known: kx, ky, ex, ey, rho", 5),
        ("kx.__class__ > 1", "not allowed in a rule: Attribute", 1),
        ("kx[0] > 1", "not allowed in a rule: Subscript", 1),
        ("__import__('os').system('true') > 0", "call not allowed: Attribute", 1),
        ("open('x') > 0", "call not allowed: open", 1),
        ("(lambda: 1)() > 0", "call not allowed: Lambda", 1),
        ("kx > 'a'", "only numbers are allowed, not 'a'", 6),
        ("kx > True", "only numbers are allowed, not True", 6),
        ("kx ** 2 > 1", "operator not allowed: Pow", 1),
        ("kx // 2 > 1", "operator not allowed: FloorDiv", 1),
        ("~kx > 1", "operator not allowed: ~", 1),
        ("kx in ky", "comparison not allowed: In", 1),
        ("kx and ky", "and needs a condition (true/false), got a number", 1),
        ("kx + late > 1", "arithmetic needs a number, got a condition", 6),
        ("not kx", "not needs a condition", 1),
        ("kx + 1", "a rule must be a condition", 0),
        ("kx > > 1", "syntax error: invalid syntax", 6),
        ("kx > 1 )", "syntax error: unmatched ')'", 8),
        ("min(kx) > 1", "min() takes 2 to 8 arguments", 1),
        ("max(kx, ky, key=1) > 1", "call not allowed: max", 1),
        ("(kx := 1) > 0", "not allowed in a rule: NamedExpr", 2),
        ("[kx for kx in v] > 1", "expected 'CONDITION for D s'", 0),
        ("kx > 1 for x s", "for: a duration in seconds >= 0, got 'x'", 12),
        ("kx > 1 for -1 s", "for: a duration in seconds >= 0", 12),
        ("   ", "empty rule", 0),
        ("kx > 1 or " * 40 + "kx > 1", "longer than 300 characters", 0),
    ],
)
def test_rules_refused_with_path_reason_and_column(text: str, reason: str, column: int) -> None:
    with pytest.raises(fb.RuleError) as ei:
        fb.parse_rule(text, "when[1]", T)
    e = ei.value
    assert e.where == "when[1]" and str(e).startswith("when[1]: ")
    assert e.reason.startswith(reason), e.reason
    assert e.column == column, str(e)


def test_nothing_is_evaluated_outside_the_whitelist(monkeypatch, tmp_path) -> None:
    """No eval/exec, compile only to an AST; a refused rule's calls never run."""
    real_compile = builtins.compile
    compiled: list[int] = []

    def only_ast(src, filename, mode, flags=0, *args, **kw):  # type: ignore[no-untyped-def]
        assert flags & 0x400, "compile() used for anything but an AST (ast.PyCF_ONLY_AST)"
        compiled.append(flags)
        return real_compile(src, filename, mode, flags, *args, **kw)

    def refuse(*a, **kw):  # type: ignore[no-untyped-def]
        raise AssertionError("eval/exec called")

    monkeypatch.setattr(builtins, "compile", only_ast)
    monkeypatch.setattr(builtins, "eval", refuse)
    monkeypatch.setattr(builtins, "exec", refuse)
    marker = tmp_path / "ran"
    with pytest.raises(fb.RuleError):
        fb.parse_rule(f"__import__('pathlib').Path({str(marker)!r}).touch() > 0", "when[0]", T)
    assert not marker.exists()
    rule = fb.parse_rule("abs(kx) > 10 and not late", "when[0]", T)
    assert rule.cond(env(kx=-12.0)) is True and compiled


def scenario(fallback: dict, controllers: tuple[str, ...] = ("paper", "fl")) -> dict:
    laws = {"paper": "paper", "fl": "fl", "fixed": "fixed"}
    return {
        "name": "fb",
        "duration": 1.0,
        "robots": [
            {
                "name": "r1",
                "trajectory": {"shape": "lissajous"},
                "controllers": [{"name": c, "law": laws[c]} for c in controllers],
                "fallback": fallback,
            }
        ],
    }


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            {"to": "fl", "when": ["kx > 1", "abs(kz) > 10"]},
            "robots[0].fallback.when[1]: unknown name 'kz' (known: kx, ky,",
        ),
        (
            {"to": "fl", "when": ["kx > 1"], "back_when": ["rho < 1 for s"]},
            "robots[0].fallback.back_when[0]: ",
        ),
        ({"to": "mit", "when": ["kx > 1"]}, "robots[0].fallback.to: 'mit' is not one of"),
        ({"to": "fl", "when": []}, "robots[0].fallback.when: expected a list of at least 1"),
        ({"to": "fl", "when": ["kx > 1"], "bogus": 1}, "robots[0].fallback.bogus: unknown field"),
        ({"to": "fl", "when": [1]}, "robots[0].fallback.when[0]: expected a string"),
    ],
)
def test_scenario_errors_name_the_rule(table: dict, message: str) -> None:
    with pytest.raises(ScenarioError) as ei:
        load_scenario(scenario(table))
    assert str(ei.value).startswith(message), str(ei.value)


# ---------------------------------------------------------------------------------------------
# the state machine, on hand-made ticks
# ---------------------------------------------------------------------------------------------


def obs(
    kx: float = 0.1, ex: float = 1.0, late: bool = False, sat_w: bool = False
) -> fb.Observation:
    if late:
        return fb.Observation(True, math.nan, math.nan, False, False, **ALL_NAN)
    return fb.Observation(False, 0.2, 0.1, False, sat_w, ex=ex, ey=0.0, kx=kx, ky=0.1)


def run(rules: fb.Rules, seq: list[fb.Observation], selected: str = "paper", s=None):
    """Step through the observations, following the switches; [(k, switch)], state, selected."""
    s = fb.FallbackState() if s is None else s
    out = []
    for k, o in enumerate(seq):
        s, sw = fb.step(rules, s, selected, k, T, o)
        if sw is not None:
            out.append((k, sw))
            selected = sw.to
    return out, s, selected


def rules(when: list[str], back: list[str] = ()) -> fb.Rules:  # type: ignore[assignment]
    return fb.compile_rules(fb.FallbackParams("fl", tuple(when), tuple(back)), T)


def test_a_rule_fires_at_the_first_tick_it_holds() -> None:
    r = rules(["abs(kx) > 10"])
    seq = [obs(kx=0.1), obs(kx=5.0), obs(kx=-10.5), obs(kx=20.0), obs(kx=1.0)]
    sw, s, sel = run(r, seq)
    assert [(k, x.kind, x.to) for k, x in sw] == [(2, "fallback", "fl")]
    assert sw[0][1].detail == "when[0] 'abs(kx) > 10' at tick 2: kx=-10.5; paper -> fl"
    assert s.active and s.origin == "paper" and sel == "fl"
    assert (s.fallbacks, s.returns, s.last_switch, s.fired) == (1, 0, 2, (1,))
    # no back_when: it stays on the fallback whatever follows
    more, s2, sel2 = run(r, [obs(kx=0.0)] * 50, "fl", s)
    assert more == [] and s2.active and sel2 == "fl"


def test_for_needs_consecutive_ticks() -> None:
    r = rules(["kx > 10 for 0.3 s"])  # 3 ticks
    held = [obs(kx=11.0 if k in (5, 6, 8, 9, 10, 11) else 0.0) for k in range(14)]
    sw, _, _ = run(r, held)
    assert [k for k, _ in sw] == [10], "5, 6 then a break: not enough; 8, 9, 10: fires at 10"
    assert "held 3 ticks at tick 10" in sw[0][1].detail


def test_return_rule_and_hysteresis() -> None:
    r = rules(["kx > 10"], ["rho < 0.05 for 0.2 s"])
    seq = [obs(kx=11.0)]  # k=0: falls back
    seq += [obs(ex=0.04), obs(ex=0.5), obs(ex=0.01), obs(ex=0.02)]  # back at k=4
    seq += [obs(kx=11.0, ex=0.01)]  # k=5: the when rules are armed again
    sw, s, sel = run(r, seq)
    assert [(k, x.kind, x.to) for k, x in sw] == [
        (0, "fallback", "fl"),
        (4, "fallback_return", "paper"),
        (5, "fallback", "fl"),
    ]
    assert "back_when[0] 'rho < 0.05 for 0.2 s' held 2 ticks at tick 4: rho=0.02" in sw[1][1].detail
    assert (s.fallbacks, s.returns, s.fired) == (2, 1, (2, 1)) and sel == "fl"


def test_error_growth_late_and_nan() -> None:
    r = rules(["error_growth > 0.5 for 0.2 s", "late for 0.3 s"])
    # ρ: 1.0, 1.02 (+0.2/s), 1.1 (+0.8/s), 1.2 (+1/s): fires at k=3
    sw, s, _ = run(r, [obs(ex=x) for x in (1.0, 1.02, 1.1, 1.2)])
    assert [k for k, _ in sw] == [3] and "error_growth=1" in sw[0][1].detail
    # late: quantities unknown (NaN never fires a comparison); 'late' does
    sw, s, _ = run(r, [obs(ex=1.0), obs(late=True), obs(late=True), obs(late=True)])
    assert [(k, x.detail.split()[0]) for k, x in sw] == [(3, "when[1]")]
    # growth over a gap: from the last tick with a ρ (k=0) to k=3: (1.9 − 1.0)/0.3 s = 3 m/s
    s = fb.FallbackState()
    for k, o in enumerate([obs(ex=1.0), obs(late=True), obs(late=True)]):
        s, _ = fb.step(rules(["rho > 9"]), s, "paper", k, T, o)
    assert s.rho_tick == 0
    e, tick, _ = fb.environment(s, 3, T, obs(ex=1.9))
    assert e["error_growth"] == pytest.approx(3.0) and tick == 3


def test_an_operator_select_ends_the_fallback() -> None:
    r = rules(["kx > 10"], ["rho < 0.05"])
    _sw, s, _ = run(r, [obs(kx=11.0)])
    assert s.active
    # the operator selected 'paper' again (the supervisor applied it at a tick boundary)
    s, x = fb.step(r, s, "paper", 1, T, obs(kx=0.0, ex=0.01))
    assert x is None and not s.active and s.returns == 0
    # with 'fl' selected by hand, no when rule is watched
    s, x = fb.step(r, s, "fl", 2, T, obs(kx=99.0))
    assert x is None and not s.active


# ---------------------------------------------------------------------------------------------
# the supervisor's hooks
# ---------------------------------------------------------------------------------------------


def test_realtime_hook_sees_the_deadman_as_late() -> None:
    r = rules(["late"])
    p = sup.SafetyParams()
    s = sup.on_cmd(sup.init("paper"), "paper", 0.5, 0.1, 0, 0.0)
    s = sup.on_cmd(s, "fl", 0.3, 0.2, 4, 0.4)
    g = {"paper": fb.Gains(0, 1.0, 0.0, 0.1, 0.1)}
    s1, ev = sup.fallback_realtime(s, p, r, 0.1, 1, T, g)  # fresh: no switch
    assert ev == () and s1.selected == "paper"
    s2, ev = sup.fallback_realtime(s1, p, r, 0.45, 4, T, g)  # 0.45 s old > cmd_timeout
    assert [k for k, _ in ev] == ["fallback"] and s2.selected == "fl"
    _s3, dec = sup.decide(s2, p, 0.45, 4, T)
    assert (dec.source, dec.v, dec.w) == ("fl", 0.3, 0.2), "this tick decides on fl's command"


def test_lockstep_hook_uses_only_the_state_of_the_tick() -> None:
    r = rules(["kx > 10"])
    p = sup.SafetyParams()
    s = sup.on_cmd(sup.init("paper"), "paper", 0.5, 0.1, 7, 0.7)
    s = sup.on_cmd(s, "fl", 0.3, 0.2, 7, 0.7)
    _, ev = sup.fallback_lockstep(s, p, r, 7, T, {"paper": fb.Gains(6, 0.0, 0.0, 50.0, 0.1)})
    assert ev == (), "a ControllerState of another tick is not this tick's"
    s2, ev = sup.fallback_lockstep(s, p, r, 7, T, {"paper": fb.Gains(7, 0.0, 0.0, 50.0, 0.1)})
    assert s2.selected == "fl" and "kx=50" in ev[0][1]


def test_no_switch_to_a_controller_without_an_answer_it_retries_and_counts() -> None:
    r = rules(["kx > 10"], ["rho < 0.05"])
    p = sup.SafetyParams()
    big = {"paper": fb.Gains(7, 1.0, 0.0, 50.0, 0.1)}
    s = sup.on_cmd(sup.init("paper"), "paper", 0.5, 0.1, 7, 0.7)
    s = sup.on_cmd(s, "fl", 0.3, 0.2, 6, 0.6)  # fl's last answer is tick 6's (7's was NaN)
    s1, ev = sup.fallback_lockstep(s, p, r, 7, T, big)
    assert ev == () and s1.selected == "paper" and not s1.fallback.active
    assert s1.fallback.blocked == 1 and s1.fallback.counts[0] == 1, "blocked, count kept"
    assert fb.summary(r, s1.fallback)["fallback_blocked"] == 1
    # tick 8: fl answers again, the rule (still holding) switches now
    s2 = sup.on_cmd(sup.on_cmd(s1, "paper", 0.5, 0.1, 8, 0.8), "fl", 0.3, 0.2, 8, 0.8)
    s2, ev = sup.fallback_lockstep(s2, p, r, 8, T, {"paper": big["paper"]._replace(pose_seq=8)})
    assert [k for k, _ in ev] == ["fallback"] and s2.selected == "fl"
    assert sup.decide_lockstep(s2, p, 8, T)[1].source == "fl"
    # the return waits for the origin's answer too (paper's last is tick 8)
    s3 = sup.on_cmd(s2, "fl", 0.3, 0.2, 9, 0.9)
    s3, ev = sup.fallback_lockstep(s3, p, r, 9, T, {"fl": fb.Gains(9, 0.01, 0.0, 1.0, 1.0)})
    assert ev == () and s3.selected == "fl" and s3.fallback.blocked == 2
    # realtime: the target's command must be within cmd_timeout at now
    s4, ev = sup.fallback_realtime(s, p, r, 0.95, 7, T, big)  # fl's 0.35 s old
    assert ev == () and s4.fallback.blocked == 1
    s5, ev = sup.fallback_realtime(s, p, r, 0.85, 7, T, big)  # 0.25 s: usable
    assert s5.selected == "fl" and ev


def test_selecting_the_fallback_controller_ends_the_fallback() -> None:
    r = rules(["kx > 10"], ["rho < 0.05"])
    s = sup.on_cmd(sup.on_cmd(sup.init("paper"), "paper", 0.5, 0.1, 0, 0.0), "fl", 0.3, 0.2, 0, 0)
    s, _ = sup.fallback_lockstep(
        s, sup.SafetyParams(), r, 0, T, {"paper": fb.Gains(0, 1, 0, 50, 1)}
    )
    assert s.selected == "fl" and s.fallback.active and s.fallback.origin == "paper"
    s, ok, reason = sup.on_select(s, "fl", {"paper", "fl"})
    assert ok and "fallback ends" in reason and s.pending is None
    assert not s.fallback.active and s.fallback.origin == ""
    # the return rule holds, but no fallback is active: it stays on fl
    f, x = fb.step(r, s.fallback, "fl", 1, T, obs(ex=0.01))
    assert x is None and not f.active and f.returns == 0


def _robot(tmp_path: Path, timing: str):  # type: ignore[no-untyped-def]
    """The launched robot's tick-loop state (components/tick_loop.py), without Zenoh."""
    import logging

    from zentrack.components.common import SessionConfig
    from zentrack.components.robot_process import RobotProcessConfig, robots_of

    path = tmp_path / f"{timing}.toml"
    path.write_text(LAUNCHED.replace('timing = "lockstep"', f'timing = "{timing}"'))
    cfg = RobotProcessConfig(
        session=SessionConfig(prefix="zt"),
        robots=("r1",),
        scenario=str(path),
        overrides=("lockstep_timeout=0.01",),
    )
    (r,) = robots_of(cfg, logging.getLogger("test_fallback"))
    r.alive = {"paper", "fl"}
    return r


def _answer(r, k: int, *names: str, state: tuple[str, ...] = ()) -> None:  # type: ignore[no-untyped-def]
    from zentrack.messages.wire import ControllerState, Twist

    for c in names:
        r.on_twist(c, Twist(stamp=k * T, seq=k, v=0.1, w=0.0, controller=c, pose_seq=k))
    for c in state:
        r.on_state(
            c,
            ControllerState(
                stamp=k * T, seq=k, controller=c, ex=1.0, ey=0.0, kx=1.0, ky=1.0, pose_seq=k
            ),
        )


def test_lockstep_waits_for_the_target_and_not_for_a_missing_state(tmp_path) -> None:
    r = _robot(tmp_path, "lockstep")
    r.shadow = None  # the rules' own waits (shadow trials would wait for every controller)
    assert r.needs_state and r.targets() == {"fl"}
    r.k = 3
    _answer(r, 3, "paper", state=("paper",))
    assert not r.all_answered(3), "the fallback's 'to' is waited for"
    _answer(r, 3, "fl")
    assert r.all_answered(3)
    # tick 4: paper's Twist without its ControllerState: waited for once, then stateless
    r.k = 4
    _answer(r, 4, "paper", "fl")
    assert not r.all_answered(4)
    r.note_lagging(4)
    assert r.stateless == {"paper"} and not r.lagging
    r.k = 5
    _answer(r, 5, "paper", "fl")
    assert r.all_answered(5), "its state is not waited for again"
    # a target that missed a tick's wait is not waited for until it answers
    r.k = 6
    _answer(r, 6, "paper")
    r.note_lagging(6)
    assert r.lagging == {"fl"}
    r.k = 7
    _answer(r, 7, "paper")
    assert r.all_answered(7)


def test_realtime_does_not_wait_for_the_state(tmp_path) -> None:
    r = _robot(tmp_path, "realtime")
    r.k = 3
    r.pose_times[3] = r.now()
    _answer(r, 3, "paper")
    assert r.answered(3), "realtime evaluates on what is there"


# ---------------------------------------------------------------------------------------------
# in process: the printed law on the Lissajous path, with and without the fallback
# ---------------------------------------------------------------------------------------------


def test_paper_on_lissajous_stays_bounded_with_the_fallback() -> None:
    sc = load_scenario(DEPLOY / "paper_lissajous_fallback.toml")
    (robot,) = sc.robots
    with_fb = simulate_one(sc, robot)
    without = simulate_one(sc, replace(robot, fallback=None))

    def rho(res):  # type: ignore[no-untyped-def]
        return np.hypot(res.ref["x"] - res.h["x"], res.ref["y"] - res.h["y"])

    r_fb, r_no = rho(with_fb), rho(without)
    assert set(without.selected) == {"paper"}
    assert r_no.max() > 3 * r_no[0] and r_no[-1] > r_no[0], "the printed law diverges alone"
    assert r_fb.max() <= r_fb[0] + 1e-9 and r_fb[-1] < 0.05, "bounded, and converged"
    k = with_fb.selected.index("fl")
    assert with_fb.selected[:k] == ["paper"] * k and set(with_fb.selected[k:]) == {"fl"}
    # the rule that fired holds at tick k on paper's state, and at no tick before
    kmin = np.minimum(with_fb.cmd["paper"]["kx"], with_fb.cmd["paper"]["ky"])
    assert kmin[k] < 0 and (kmin[:k] >= 0).all()
    # the decision of tick k is fl's answer to tick k (limited)
    lim = limit(with_fb.cmd["fl"]["v"][k], with_fb.cmd["fl"]["w"][k], robot.safety.limits)
    assert with_fb.source[k] == "fl"
    assert (with_fb.applied["v"][k], with_fb.applied["w"][k]) == (lim.v, lim.w)
    f = with_fb.supervisor.fallback
    assert (f.fallbacks, f.returns, f.active, f.last_switch) == (1, 0, True, k)
    assert with_fb.supervisor.switches == 0, "a fallback is not an operator's select"


def test_simulate_does_not_switch_to_a_controller_whose_command_is_not_finite(
    monkeypatch,
) -> None:
    """``fl`` answers NaN at ticks 79–88 (simulate's on_cmd ignores it, as a process would not
    publish it): the rule, firing from tick 79 on (80 ticks), switches only at tick 89, when fl answers."""
    from zentrack.control import simulate as sim

    real = sim.make_controller

    class NanWhile:
        def __init__(self, inner, ticks: range) -> None:  # type: ignore[no-untyped-def]
            self.inner, self.ticks, self.k = inner, ticks, 0

        @property
        def state(self):  # type: ignore[no-untyped-def]
            return self.inner.state

        def step(self, p, r):  # type: ignore[no-untyped-def]
            out = self.inner.step(p, r)
            self.k += 1
            return out._replace(v=math.nan) if self.k - 1 in self.ticks else out

    def make(robot, c, T_):  # type: ignore[no-untyped-def]
        ctrl = real(robot, c, T_)
        return NanWhile(ctrl, range(79, 89)) if c.name == "fl" else ctrl

    monkeypatch.setattr(sim, "make_controller", make)
    sc = load_scenario(DEPLOY / "paper_lissajous_fallback.toml", ["duration=10"])
    (robot,) = sc.robots
    robot = replace(robot, fallback=fb.FallbackParams("fl", ("late or v == v for 8 s",)))
    res = simulate_one(sc, robot)
    f = res.supervisor.fallback
    assert res.selected.index("fl") == 89 and res.source[89] == "fl"
    assert (f.fallbacks, f.blocked, res.supervisor.timeouts) == (1, 10, 0)


# ---------------------------------------------------------------------------------------------
# launched: lockstep through the processes equals simulate, run after run
# ---------------------------------------------------------------------------------------------

LAUNCHED = """
name = "fallback_launch"
duration = 8.0
timing = "lockstep"
[[robots]]
name = "r1"
selected = "paper"
trajectory = { shape = "lissajous" }
fallback = { to = "fl", when = ["abs(kx) > 10 and rho > 1", "error_growth > 0.5 for 1 s"], back_when = ["rho < 0.05 for 0.5 s"] }
# shadow trials beside the rules (scores only, no gate): both features in one robot's tick
[robots.shadow]
gate_s = 0.0
[[robots.controllers]]
name = "paper"
law = "paper"
[[robots.controllers]]
name = "fl"
law = "fl"
"""


@pytest.mark.integration
def test_launched_fallback_equals_simulate_twice(launch, rt, tmp_path) -> None:
    from zentrack.components.common import parse_summaries
    from zentrack.control import shadow as shd
    from zentrack.messages.wire import Event

    path = rt.write_scenario(tmp_path / "fallback_launch.toml", LAUNCHED)
    sc = load_scenario(path)
    res = simulate_one(sc, sc.robot("r1"))
    f = res.supervisor.fallback
    switch_ticks = [k for k in range(1, len(res.t)) if res.selected[k] != res.selected[k - 1]]
    assert f.fallbacks >= 1 and f.returns >= 1, "the run exercises both directions"
    runs = []
    for i in range(2):
        lc = launch(path, name=f"fb{i}")
        assert lc.child.wait(120) == 0, lc.child.text[-6000:]
        log = rt.read_log(lc.mcap)
        got = rt.check_robot(log, sc, "r1")  # every pose, Applied and its `selected` per tick
        events = [e for e in log.msgs("zentrack/r1/event") if isinstance(e, Event)]
        fbe = [e for e in events if e.kind in ("fallback", "fallback_return")]
        assert [round(e.stamp / sc.T) for e in fbe] == switch_ticks
        assert [e.kind for e in fbe] == (["fallback", "fallback_return"] * 9)[: len(fbe)]
        (sim,) = [s for s in parse_summaries(lc.child.text) if s["component"] == "sim"]
        assert (sim["fallbacks"], sim["fallback_returns"]) == (f.fallbacks, f.returns)
        assert sim["timeouts"] == 0 and sim["switches"] == 0
        assert any("/state/" in key for key in sim["received"]), "it read the states"
        assert sim["shadow"] and sim["shadow"] == shd.totals(res.shadow, sc.T), "simulate's scores"
        runs.append((got, [(e.stamp, e.detail) for e in fbe]))
    for name in runs[0][0]:
        assert np.array_equal(runs[0][0][name], runs[1][0][name]), "runs differ"
    assert runs[0][1] == runs[1][1]


def test_the_study_sentence_is_computed_by_simulate() -> None:
    from zentrack.deploy.experiments.study import numbers as nb
    from zentrack.deploy.experiments.study import render as rd

    facts = nb.fallback_facts(rd.FALLBACK_SCENARIO)
    sc = load_scenario(rd.FALLBACK_SCENARIO)
    (robot,) = sc.robots
    res = simulate_one(sc, robot)
    assert facts["switch_t"] == res.selected.index(robot.fallback.to) * sc.T
    assert set(facts["fired"]) <= set(robot.fallback.when) and facts["fired"]
    assert facts["with"]["final"] < facts["with"]["max"] < facts["without"]["max"]
    assert facts["without"]["final"] > facts["with"]["final"]


def test_both_timing_modes_decide_in_one_order(tmp_path) -> None:
    """``control/robot.decide_tick`` is the tick's decision in both timing modes: fallback,
    then the supervisor, then the shadow scores.  Lockstep (``now`` None) then ``advance`` is
    what ``zentrack simulate`` runs (``fallback_tick`` then ``end_tick``); realtime (``now``)
    takes the same order — the realtime shell no longer orders it by hand."""
    from zentrack.control import shadow as shd
    from zentrack.control.robot import (
        RobotState,
        advance,
        decide_tick,
        end_tick,
        fallback_tick,
    )
    from zentrack.control.spec import initial_pose

    path = tmp_path / "fallback.toml"
    path.write_text(LAUNCHED)
    sc = load_scenario(path)
    spec, k = sc.robots[0], 0
    sv = sup.init("paper")
    for c in ("paper", "fl"):
        sv = sup.on_cmd(sv, c, 0.1, 0.0, k, 0.0)
    s = RobotState(spec.plant.init(initial_pose(spec), 0), sv, shd.init(spec.shadow, "paper"))
    gains = {"paper": fb.Gains(k, 2.0, 0.0, 20.0, 20.0)}  # |kx| > 10, rho > 1: fall back
    a, dec = decide_tick(spec, s, k, sc.T, gains)
    b, fev = fallback_tick(spec, s, k, sc.T, gains)
    b, dec_b = end_tick(spec, b, k, sc.T)
    assert [kind for kind, _ in fev] == ["fallback"] and dec.selected == "fl"
    assert dec.events == fev + dec_b.events and dec._replace(events=()) == dec_b._replace(events=())
    stepped = advance(spec, a, dec, sc.T)
    assert (stepped.sv, stepped.shadow) == (b.sv, b.shadow)
    assert spec.plant.measure(stepped.plant) == spec.plant.measure(b.plant)
    r, rdec = decide_tick(spec, s, k, sc.T, gains, now=0.05)
    assert rdec.events[: len(fev)] == fev and rdec.selected == "fl"
    assert r.plant is s.plant, "realtime: the backend moves the robot, not the decision"
