"""Shadow trials and the promotion gate (control/shadow.py, ``supervisor.on_select``'s gate,
``Select.force``, ``zentrack select --force``).

Pure scoring on hand-made ticks (each check fails a candidate and names itself, the run of
passing ticks resets), the gate in the supervisor, the gate in ``zentrack simulate`` (a
scheduled select of a saturating candidate is refused, the run goes on unchanged), the wire
field, and one realtime launch where ``zentrack select`` is refused (exit 2, the reason),
forced (exit 0) and, once a candidate has shadowed for the gate's time, accepted.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
from dataclasses import replace

import msgpack
import numpy as np
import pytest

from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.control import shadow as shd
from zentrack.control import supervisor as sup
from zentrack.control.limits import AccelParams
from zentrack.control.supervisor import Cmd, SafetyParams
from zentrack.deploy.experiments.simulate_cmd import simulate_one
from zentrack.messages import wire
from zentrack.messages.wire import Event, Keys, Pose, Select

T = 0.1
SAFETY = SafetyParams()  # |v| ≤ 1, |ω| ≤ 0.6, cmd_timeout 0.3


def run(
    ticks: list[dict[str, Cmd]],
    params: shd.ShadowParams | None = None,
    safety: SafetyParams = SAFETY,
    selected: str = "sel",
    now: list[float] | None = None,
) -> tuple[shd.ShadowState, list[tuple[str, str]]]:
    """Score hand-made ticks (tick k: ``ticks[k]``, the answers known after its decision)."""
    st = shd.init(params or shd.ShadowParams(gate_s=0.5), selected)
    events: list[tuple[str, str]] = []
    for k, answers in enumerate(ticks):
        st, ev = shd.score(st, safety, T, selected, answers, k, None if now is None else now[k])
        events += ev
    assert st is not None
    return st, events


def steady(k: int, v: float = 0.3, w: float = 0.1) -> dict[str, Cmd]:
    return {"sel": Cmd(v, w, k, k * T), "cand": Cmd(v, w, k, k * T)}


def test_a_candidate_that_holds_every_check_passes_and_the_selected_is_not_scored() -> None:
    st, events = run([steady(k) for k in range(10)])
    sc = st.scores["cand"]
    assert "sel" not in st.scores
    assert (sc.ticks, sc.passed, sc.run_ticks, sc.passing) == (10, 10, 10, True)
    assert all(n == 0 for _, n in sc.failed) and sc.last_fail_tick is None
    assert events == [("shadow", "candidate 'cand' passes from tick 0")], "only on change"
    assert math.isclose(shd.passed_s(sc, T), 1.0)


@pytest.mark.parametrize(
    ("bad", "check", "words"),
    [
        (Cmd(0.3, 0.1, 4, 0.4), "late", "no answer to tick 5"),  # answered tick 4, not 5
        (Cmd(math.nan, 0.1, 5, 0.5), "nonfinite", "non-finite"),
        (Cmd(1.5, 0.1, 5, 0.5), "saturated", "saturated v (1.5 > 1)"),
        (Cmd(0.3, -0.9, 5, 0.5), "saturated", "saturated ω (0.9 > 0.6)"),
        (Cmd(0.5, 0.1, 5, 0.5), "rough", "rough v"),  # Δv 0.2 > 1.5 m/s² · 0.1 s
        (Cmd(0.3, 0.45, 5, 0.5), "rough", "rough ω"),  # Δω 0.35 > 3 rad/s² · 0.1 s
    ],
)
def test_each_check_fails_the_candidate_resets_its_run_and_names_itself(
    bad: Cmd, check: str, words: str
) -> None:
    ticks = [steady(k) for k in range(10)]
    ticks[5] = {**ticks[5], "cand": bad}
    st, events = run(ticks)
    sc = st.scores["cand"]
    assert sc.fails(check) >= 1
    # the step back from a spike (or from its limited value) is rough too: tick 6 may fail
    failed = sum(n for _, n in sc.failed)
    assert failed == 1 or (failed == 2 and sc.last_fail_tick == 6 and sc.fails("rough") >= 1)
    assert sc.passed == 10 - failed and sc.ticks == 10
    assert sc.run_ticks == 9 - (sc.last_fail_tick or 0), "the run restarts after a failure"
    details = [d for _, d in events]
    assert details[1].startswith("candidate 'cand' fails at tick 5: ") and words in details[1]
    assert details[-1] == f"candidate 'cand' passes from tick {sc.last_fail_tick + 1}"
    assert len(events) == 3, events


def test_realtime_in_time_means_at_most_cmd_timeout_old() -> None:
    ticks = [
        {"sel": Cmd(0.3, 0.1, k, k * T), "cand": Cmd(0.3, 0.1, min(k, 2), min(k, 2) * T)}
        for k in range(7)
    ]
    now = [k * T + 0.05 for k in range(7)]  # decisions 50 ms after each pose
    st, _ = run(ticks, now=now)
    sc = st.scores["cand"]
    # its last answer is tick 2's: 0.35 s old at tick 5 (> 0.3), in time until tick 4
    assert sc.fails("late") == 2 and sc.last_fail_tick == 6
    assert "old (> cmd_timeout 0.3 s)" in sc.last_reason


def test_smoothness_uses_the_acceleration_limits_when_set() -> None:
    ticks = [steady(k) for k in range(4)]
    ticks[2] = {**ticks[2], "cand": Cmd(0.36, 0.1, 2, 0.2)}  # Δv 0.06: within 1.5·T
    loose, _ = run(ticks)
    assert loose.scores["cand"].passed == 4
    strict, _ = run(ticks, safety=replace(SAFETY, accel=AccelParams(dv=0.3)))  # 0.03 per tick
    sc = strict.scores["cand"]
    assert sc.fails("rough") == 2 and "0.03" in sc.last_reason  # there, and back


def test_saturation_over_a_window_and_the_difference_from_the_selected() -> None:
    ticks = [steady(k) for k in range(10)]
    for k in (2, 6):
        ticks[k] = {**ticks[k], "cand": Cmd(0.3, 0.7, k, k * T)}
    # 1 saturated tick in any 4 is allowed (25 %); the smoothness bound out of the way
    p = shd.ShadowParams(max_sat_fraction=0.25, sat_window=4, max_dw=100.0)
    st, _ = run(ticks, p)
    assert st.scores["cand"].fails("saturated") == 0
    tight = replace(p, max_sat_fraction=0.1, sat_window=10)  # 1 in 10: tick 6 is the 2nd
    st, _ = run(ticks, tight)
    assert st.scores["cand"].fails("saturated") == 1
    assert st.scores["cand"].last_fail_tick == 6
    assert "2 of the last 10 ticks saturated (> 10 %)" in st.scores["cand"].last_reason
    # the difference from the selected: always reported, a failure only with a threshold
    ticks = [steady(k) for k in range(5)]
    ticks[3] = {**ticks[3], "cand": Cmd(0.3, 0.3, 3, 0.3)}
    st, _ = run(ticks, shd.ShadowParams(max_dw=100.0))
    assert st.scores["cand"].passed == 5 and math.isclose(st.scores["cand"].max_diff_w, 0.2)
    st, _ = run(ticks, shd.ShadowParams(max_dw=100.0, max_diff_w=0.1))
    assert st.scores["cand"].fails("diverges") == 1
    assert "|ω − ω_sel| 0.2 > 0.1 rad/s" in st.scores["cand"].last_reason


def test_the_gate_in_the_supervisor() -> None:
    p = shd.ShadowParams(gate_s=0.5, max_dw=100.0)  # the spike fails once (not rough after)
    ticks = [steady(k) for k in range(10)]
    ticks[3] = {**ticks[3], "cand": Cmd(0.3, 0.9, 3, 0.3)}
    alive = {"sel", "cand"}
    st, _ = run(ticks[:6], p)  # passing since tick 4: 0.2 s
    why = shd.refusal(st, "cand", T)
    assert why == (
        "candidate 'cand' has passed 0.2 s of the 0.5 s gate; last failure at tick 3: "
        "saturated ω (0.9 > 0.6)"
    )
    sv = sup.init("sel")
    sv1, ok, reason = sup.on_select(sv, "cand", alive, why)
    assert not ok and reason == why and sv1.pending is None and sv1.refused_selects == 1
    sv2, ok, reason = sup.on_select(sv, "cand", alive, why, force=True)
    assert ok and sv2.pending == "cand" and f"forced past the gate: {why}" in reason
    st, _ = run(ticks[:9], p)  # 5 ticks: 0.5 s
    assert shd.refusal(st, "cand", T) is None
    _, ok, _ = sup.on_select(sv, "cand", alive, shd.refusal(st, "cand", T))
    assert ok
    # never gated: the selected one, the initial one, a robot without a gate
    assert shd.refusal(st, "sel", T) is None
    assert shd.refusal(shd.init(None, "sel"), "cand", T) is None
    assert shd.refusal(run(ticks[:6], shd.ShadowParams())[0], "cand", T) is None
    assert "not scored yet" in (shd.refusal(st, "ghost", T) or "")
    assert sup.on_select(sv, "sel", alive, "gate says no")[1]


def test_trust_is_the_initial_and_the_promoted_not_the_forced_nor_a_fallback_origin() -> None:
    from zentrack.control.robot import fallback_trust

    p = shd.ShadowParams(gate_s=0.5)
    st = shd.init(p, "sel")
    alive = {"sel", "cand", "fl"}
    # a forced select of 'cand' grants no trust, whatever ticks it then runs as the selected
    why = shd.refusal(st, "cand", T)
    sv, ok, _ = sup.on_select(sup.init("sel"), "cand", alive, why, force=True)
    st = shd.promote(st, "cand", ok, why)
    for k in range(3):
        st, _ = shd.score(st, SAFETY, T, "cand", steady(k), k)
    assert ok and "cand" not in st.trusted
    assert shd.refusal(st, "cand", T) is not None, "going back to it later is gated"
    # an accepted select the gate did not object to promotes
    st = shd.promote(st, "fl", True, None)
    assert "fl" in st.trusted and shd.refusal(st, "fl", T) is None
    assert shd.promote(st, "cand", False, None) == st, "a refused select promotes nothing"
    # a fallback away from the initial controller withdraws its trust (a return does not)
    fell = replace(sv, fallback=replace(sv.fallback, active=True, origin="sel"))
    assert fallback_trust(st, fell, (("fallback_return", ""),)) == st
    st = fallback_trust(st, fell, (("fallback", "when[0] ..."),))
    assert st is not None and "sel" not in st.trusted
    assert "passed 0.3 s of the 0.5 s gate" in (shd.refusal(st, "sel", T) or "")


SIM = {
    "name": "shadow_sim",
    "duration": 6.0,
    "robots": [
        {
            "name": "r1",
            "selected": "fixed",
            "shadow": {"gate_s": 2.0},
            "controllers": [
                {"name": "fixed", "law": "fixed", "params": {"kx": 1.0, "ky": 1.0}},
                # high gains: its ω saturates while the robot closes the start's 2.2 m offset
                {"name": "hot", "law": "fixed", "params": {"kx": 20.0, "ky": 20.0}},
            ],
            "switches": [{"t": 1.0, "controller": "hot"}],
        }
    ],
}


def test_simulate_refuses_a_scheduled_select_of_a_saturating_candidate() -> None:
    sc = load_scenario(SIM)
    res = simulate_one(sc, sc.robots[0])
    base = simulate_one(sc, replace(sc.robots[0], switches=()))
    assert res.supervisor.refused_selects == 1 and res.supervisor.switches == 0
    assert set(res.selected) == {"fixed"}, "the run goes on with the old controller"
    for f in ("v", "w"):
        assert np.array_equal(res.applied[f], base.applied[f])
    hot = res.shadow.scores["hot"] if res.shadow else None
    assert hot is not None and hot.fails("saturated") > 0
    # the same select without the gate is accepted
    free = load_scenario(SIM, ["robots.0.shadow.gate_s=0"])
    res = simulate_one(free, free.robots[0])
    assert res.supervisor.switches == 1 and res.selected[-1] == "hot"


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("robots.0.shadow.gate_s=-1", "robots[0].shadow.gate_s"),
        ("robots.0.shadow.max_sat_fraction=1.0", "robots[0].shadow.max_sat_fraction"),
        ("robots.0.shadow.sat_window=0", "robots[0].shadow.sat_window"),
        ("robots.0.shadow.max_diff_v=0", "robots[0].shadow.max_diff_v"),
        ("robots.0.shadow.gate=1", "robots[0].shadow"),
    ],
)
def test_bad_shadow_config_names_the_field(override: str, field: str) -> None:
    with pytest.raises(ScenarioError, match=re.escape(field)):
        load_scenario(SIM, [override])


def test_select_force_is_on_the_wire_only_when_true() -> None:
    plain = Select(stamp=1.0, seq=2, controller="mit")
    v1 = msgpack.packb({"stamp": 1.0, "seq": 2, "controller": "mit"}, use_bin_type=True)
    assert wire.encode(plain) == v1
    assert wire.encode(Select(stamp=1.0, seq=2, controller="mit", force=False)) == v1
    assert Select(stamp=1.0, seq=2, controller="mit", force=False).force is None
    forced = Select(stamp=1.0, seq=2, controller="mit", force=True)
    assert msgpack.unpackb(wire.encode(forced))["force"] is True
    assert wire.decode(Select, wire.encode(forced)).force is True
    assert wire.decode(Select, v1).force is None
    with pytest.raises(wire.WireError):
        wire.decode(Select, msgpack.packb({"stamp": 1.0, "seq": 2, "controller": "a", "force": 1}))


# ---- a launched realtime run ----------------------------------------------------------------

RT = """
name = "rt_shadow"
duration = 60.0
timing = "realtime"

[[robots]]
name = "r1"
selected = "fixed"
trajectory = { shape = "circle" }
# on the circle, heading along it: no controller saturates, every candidate passes
start = { offset_x = 0.0, offset_y = 0.0, theta = 1.5707963267948966 }
shadow = { gate_s = 1.0 }
[[robots.controllers]]
name = "fixed"
law = "fixed"
params = { kx = 1.0, ky = 1.0 }
[[robots.controllers]]
name = "a"
law = "fl"
[[robots.controllers]]
name = "b"
law = "fixed"
params = { kx = 2.0, ky = 2.0 }
"""


def _select(rt, lc, controller: str, *flags: str) -> subprocess.CompletedProcess[str]:
    argv = rt.zentrack_argv(
        "select",
        "r1",
        controller,
        "--connect",
        lc.endpoint,
        "--mode",
        "client",
        "--timeout",
        "10",
        *flags,
    )
    return subprocess.run(argv, capture_output=True, text=True, timeout=60)


@pytest.mark.integration
def test_launched_select_refused_forced_and_accepted_after_the_gate(launch, rt, tmp_path) -> None:
    """Candidate ``a`` is frozen (SIGSTOP): it fails ``late`` every tick, so the gate refuses
    it whatever the machine's timing — ``zentrack select`` exits 2 with the robot's reason;
    ``--force`` is accepted (exit 0, the switch; the deadman holds the robot while ``a`` is
    frozen).  Candidate ``b`` passes throughout: once its passing run covers the gate, an
    unforced select of it is accepted.  Then Ctrl-C: the sim's summary has the totals."""
    path = rt.write_scenario(tmp_path / "rt_shadow.toml", RT)
    lc = launch(path)
    keys = Keys("r1")
    pid_a = None
    with rt.client_session(lc.endpoint) as s:
        poses = rt.Recorder(s, keys.pose, Pose)
        events = rt.Recorder(s, keys.event, Event)
        poses.wait_for(lambda p: p.seq == 0, 60)
        events.wait_for(lambda e: e.detail.startswith("candidate 'a' passes"), 30)
        pids = re.findall(r"started r1/a \(pid (\d+)\)", lc.child.text)
        pid_a = int(pids[-1])
        os.kill(pid_a, signal.SIGSTOP)
        try:
            _, fail = events.wait_for(lambda e: e.detail.startswith("candidate 'a' fails"), 10)
            assert "cmd_timeout" in fail.detail, fail.detail
            res = _select(rt, lc, "a")
            assert res.returncode == 2, (res.stdout, res.stderr)
            assert (
                "the robot refused: candidate 'a' has passed 0.0 s of the 1.0 s gate; "
                "last failure at tick" in res.stderr
            ), res.stderr
            assert "old (> cmd_timeout 0.3 s)" in res.stderr
            res = _select(rt, lc, "a", "--force")
            assert res.returncode == 0, (res.stdout, res.stderr)
            assert "switched: fixed -> a" in res.stdout and "forced past the gate" in res.stdout
            events.wait_for(lambda e: e.kind == "switch" and e.detail == "fixed -> a", 10)
        finally:
            os.kill(pid_a, signal.SIGCONT)
        # b: its passing run (its latest shadow Event) covers the gate (1.0 s) plus a margin

        def b_gate_open(p: Pose) -> bool:
            evs = [e for _, e in events.snapshot() if e.detail.startswith("candidate 'b' ")]
            if not evs or " passes from tick " not in evs[-1].detail:
                return False
            return p.seq >= int(evs[-1].detail.rsplit(" ", 1)[1]) + 12

        poses.wait_for(b_gate_open, 30)
        res = _select(rt, lc, "b")
        assert res.returncode == 0, (res.stdout, res.stderr)
        assert "switched: a -> b" in res.stdout and "forced" not in res.stdout
        # back to the initial controller: trusted, never gated ('a', forced in, is not trusted:
        # the pure test above shows it; here its run after unfreezing would race the gate)
        res = _select(rt, lc, "fixed")
        assert res.returncode == 0 and "switched: b -> fixed" in res.stdout, (
            res.stdout,
            res.stderr,
        )
    os.killpg(lc.child.proc.pid, signal.SIGINT)
    assert lc.child.wait(60) == 128 + signal.SIGINT, lc.child.text[-4000:]
    summaries = json.loads((lc.out / "summaries.json").read_text())
    sim = next(x for x in summaries if x["component"] == "sim")
    totals = sim["shadow"]
    assert sim["refused_selects"] == 1 and sim["switches"] == 3
    assert totals["a"]["failed"]["late"] >= 1 and totals["b"]["ticks"] > 12
    assert "cmd_timeout" in totals["a"]["last_failure"]
    log = rt.read_log(lc.mcap)
    kinds = [e.kind for e in log.msgs("zentrack/r1/event")]
    assert kinds.count("shadow") >= 3 and "select_refused" in kinds
    assert "deadman" in kinds, "the forced, frozen candidate: the deadman held the robot"


@pytest.mark.integration
def test_launched_lockstep_gate_and_scores_equal_simulate(launch, rt, tmp_path) -> None:
    """The scheduled select of the saturating candidate (``SIM``) through processes: refused
    at the same tick, the run equal to ``zentrack simulate``, the sim's shadow totals equal to
    the in-process ones (the scores are deterministic in lockstep)."""
    toml = rt.write_scenario(tmp_path / "shadow_sim.toml", _toml(SIM))
    sc = load_scenario(toml)
    lc = launch(toml)
    assert lc.child.wait(120) == 0, lc.child.text[-4000:]
    log = rt.read_log(lc.mcap)
    rt.check_robot(log, sc, "r1")
    res = simulate_one(sc, sc.robots[0])
    sim = next(
        x for x in json.loads((lc.out / "summaries.json").read_text()) if x["component"] == "sim"
    )
    assert sim["refused_selects"] == 1 and sim["switches"] == 0
    assert sim["shadow"] == shd.totals(res.shadow, sc.T)
    refused = [e for e in log.msgs("zentrack/r1/event") if e.kind == "select_refused"]
    assert len(refused) == 1 and refused[0].stamp == pytest.approx(1.0)
    assert refused[0].detail.startswith("candidate 'hot' has passed 0.0 s of the 2.0 s gate")
    assert "last failure at tick 9: saturated v (23.6 > 1)" in refused[0].detail


def _toml(doc: dict) -> str:
    """``SIM`` as TOML (the launcher takes a file)."""
    r = doc["robots"][0]
    lines = [f'name = "{doc["name"]}"', f"duration = {doc['duration']}", 'timing = "lockstep"']
    lines += ["[[robots]]", f'name = "{r["name"]}"', f'selected = "{r["selected"]}"']
    lines += [f"shadow = {{ gate_s = {r['shadow']['gate_s']} }}"]
    for c in r["controllers"]:
        params = ", ".join(f"{k} = {v}" for k, v in c["params"].items())
        lines += ["[[robots.controllers]]", f'name = "{c["name"]}"', f'law = "{c["law"]}"']
        lines += [f"params = {{ {params} }}"]
    for s in r["switches"]:
        lines += ["[[robots.switches]]", f"t = {s['t']}", f'controller = "{s["controller"]}"']
    return "\n".join(lines) + "\n"
