"""Scheduled plant events (``PlantParams.events``): the plant in force at each tick, the runs
that change from the event on only, bad events named, a sweep of them, one launched run."""

from __future__ import annotations

import copy
import re
from dataclasses import replace

import numpy as np
import pytest

from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.control.kinematics import BasePose
from zentrack.control.plant import (
    THETA_SETS,
    PlantEvent,
    PlantParams,
    PlantValues,
    params_at,
    plant_init,
    plant_measure,
    plant_step,
)
from zentrack.control.simulate import simulate_robot

T = 0.1


def step(at: float, **vals: object) -> PlantEvent:
    return PlantEvent(at=at, set=PlantValues(**vals))  # type: ignore[arg-type]


def ramp(t0: float, t1: float, **vals: object) -> PlantEvent:
    return PlantEvent(t0=t0, t1=t1, ramp=PlantValues(**vals))  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# pure: the parameters in force at tick k (k·T)
# ---------------------------------------------------------------------------------------------


def test_a_step_holds_from_the_tick_at_exactly_its_time() -> None:
    p = PlantParams(gain_v=0.9, events=(step(1.0, gain_v=0.7, slip=0.1),))
    got = [params_at(p, k * T) for k in range(20)]
    # 10·0.1 is 1.0000000000000002 and 0.1·10 summed is 0.9999999999999999: both are "at" 1 s
    assert [q.gain_v for q in got] == [0.9] * 10 + [0.7] * 10
    assert [q.slip for q in got] == [0.0] * 10 + [0.1] * 10
    assert all(q.events == () and q.gain_w == 1.0 for q in got)
    t_sum = sum([T] * 10)
    assert t_sum < 1.0 and params_at(p, t_sum).gain_v == 0.7
    assert params_at(PlantParams(), 5.0) == PlantParams()


def test_a_ramp_goes_linearly_from_the_value_in_force_to_its_value_and_holds() -> None:
    p = PlantParams(gain_v=1.0, events=(ramp(5.0, 15.0, gain_v=0.6),))
    g = np.array([params_at(p, k * T).gain_v for k in range(251)])
    t = np.arange(251) * T
    want = np.interp(t, [5.0, 15.0], [1.0, 0.6])  # 1 before t0, 0.6 after t1
    assert np.allclose(g, want, atol=1e-12, rtol=0)
    assert g[50] == 1.0 and g[150] == 0.6 and g[-1] == 0.6  # the endpoints exactly
    assert np.all(np.diff(g[50:151]) < 0) and np.all(g[:51] == 1.0)


def test_events_compose_in_start_order() -> None:
    """A ramp starts from what an earlier step made; a later step overrides a ramp; a named θ
    set replaces explicit θ; θ ramps element by element."""
    th = THETA_SETS["p3dx_2018"]
    p = PlantParams(
        model="dynamic",
        events=(
            ramp(2.0, 4.0, gain_w=1.5),  # listed first, starts after the step below
            step(1.0, gain_w=0.5),
            step(3.0, gain_w=0.8),
            step(5.0, theta=(0.5, 0.5, 0.0, 1.0, 0.0, 1.0)),
            ramp(6.0, 8.0, theta=tuple(2 * x for x in (0.5, 0.5, 0.0, 1.0, 0.0, 1.0))),
            step(9.0, theta_set="p3dx_2018"),
        ),
    )
    assert params_at(p, 0.5).gain_w == 1.0
    assert params_at(p, 1.0).gain_w == 0.5
    assert params_at(p, 2.5).gain_w == pytest.approx(0.75)  # 0.5 → 1.5 over [2, 4]
    assert params_at(p, 3.0).gain_w == 0.8 and params_at(p, 4.5).gain_w == 0.8
    assert params_at(p, 4.9).thetas == THETA_SETS["p3dx_lrf"]
    assert params_at(p, 5.0).thetas == (0.5, 0.5, 0.0, 1.0, 0.0, 1.0)
    assert params_at(p, 7.0).thetas == pytest.approx((0.75, 0.75, 0.0, 1.5, 0.0, 1.5))
    assert params_at(p, 9.0).thetas == th and params_at(p, 9.0).theta == ()


def test_step_and_measure_use_the_plant_in_force_at_the_states_time() -> None:
    """Stepping a plant with events equals stepping, tick by tick, the plant in force then
    (no events): the schedule is a pure function of the state's time, which the state holds."""
    p = PlantParams(
        events=(ramp(0.5, 1.5, gain_v=0.5), step(1.0, slip=0.3, noise_xy=0.01, dropout=0.3)),
    )
    s = e = plant_init(p, BasePose(0.0, 0.0, 0.0), seed=3)
    for k in range(30):
        ms, me = plant_measure(p, s), plant_measure(params_at(p, k * T), e)
        assert (ms is None) == (me is None)
        if ms is not None and me is not None:
            assert np.allclose(ms, me, rtol=0, atol=1e-12)
        s = plant_step(p, s, 0.5, 0.2, T)
        e = plant_step(params_at(p, k * T), e, 0.5, 0.2, T)
        # equal but for the last bit of a ramp: the state's time is a sum of periods
        assert np.allclose([*s.pose, s.v, s.w], [*e.pose, e.v, e.w], rtol=0, atol=1e-12)
        assert (s.k, s.queue, s.t) == (e.k, e.queue, e.t)
    assert s.t == pytest.approx(30 * T)
    assert any(plant_measure(p, s._replace(k=k)) is None for k in range(40))


# ---------------------------------------------------------------------------------------------
# a run changes from the event on, and only from then
# ---------------------------------------------------------------------------------------------

ROBOT = {
    "name": "r",
    "trajectory": {"shape": "circle"},
    "controllers": [{"name": "fixed", "law": "fixed", "params": {"kx": 1.0, "ky": 1.0}}],
}


def robot(plant: dict[str, object]) -> object:
    doc = {"name": "ev", "duration": 6.0, "robots": [{**copy.deepcopy(ROBOT), "plant": plant}]}
    return load_scenario(doc).robots[0]


@pytest.mark.parametrize(
    "model,event",
    [
        ("kinematic", {"at": 3.0, "set": {"gain_v": 0.7}}),
        ("kinematic", {"t0": 3.0, "t1": 4.0, "ramp": {"gain_w": 0.5}}),
        ("kinematic", {"at": 3.0, "set": {"slip": 0.2}}),
        ("dynamic", {"at": 3.0, "set": {"theta": [0.39, 0.38, -0.0005, 0.9965, 0.0026, 1.08]}}),
    ],
    ids=["gain-step", "gain-ramp", "slip-onset", "payload-step"],
)
def test_simulate_differs_from_the_unchanged_plant_from_the_event_on(model, event) -> None:
    base = simulate_robot(robot({"model": model}), T=T, duration=6.0)
    ev = simulate_robot(robot({"model": model, "events": [event]}), T=T, duration=6.0)
    k = 30  # the tick at 3 s: measured before the plant moves under the new parameters
    for f in ("x", "y", "theta", "v", "w"):
        assert np.array_equal(ev.pose[f][: k + 1], base.pose[f][: k + 1]), f
    assert np.array_equal(ev.applied["v"][: k + 1], base.applied["v"][: k + 1])
    moved = [np.abs(ev.pose[f][k + 1 :] - base.pose[f][k + 1 :]).max() for f in ("x", "y")]
    assert max(moved) > 1e-4, "the event changed the run"
    assert not np.array_equal(ev.pose["x"][k + 1 : k + 3], base.pose["x"][k + 1 : k + 3])


# ---------------------------------------------------------------------------------------------
# bad events fail at load, naming the field
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "events,where",
    [
        (
            [{"at": 1.0, "set": {"gain_v": 0.5}}, {"at": 2.0, "set": {"gain_v": 12.0}}],
            "robots[0].plant.events[1].set.gain_v: must be <= 10",
        ),
        ([{"at": 1.0, "set": {"slip": 1.0}}], "robots[0].plant.events[0].set.slip: must be < 1"),
        ([{"at": -1.0, "set": {"slip": 0.1}}], "robots[0].plant.events[0].at: must be >= 0"),
        ([{"at": 1.0, "set": {"delay_ticks": 2}}], "robots[0].plant.events[0].set.delay_ticks"),
        ([{"t0": 3.0, "t1": 2.0, "ramp": {"gain_v": 1.0}}], "robots[0].plant.events[0]: t1"),
        ([{"at": 1.0, "ramp": {"gain_v": 1.0}}], "robots[0].plant.events[0]: a step"),
        (
            [{"t0": 1.0, "t1": 2.0, "ramp": {"theta_set": "p3dx_2018"}}],
            "robots[0].plant.events[0]: ramp.theta_set",
        ),
        (
            [{"at": 1.0, "set": {"theta": [1.0, 2.0]}}],
            "robots[0].plant: plant.events[0].set.theta: expected 6",
        ),
        (
            [{"at": 1.0, "set": {"theta": [0.0, 0.2, 0.0, 1.0, 0.0, 1.0]}}],
            "robots[0].plant: plant.events[0].set.theta: θ1 must be > 0",
        ),
    ],
)
def test_a_bad_event_fails_at_load_naming_the_field(events, where) -> None:
    doc = {"robots": [{**copy.deepcopy(ROBOT), "plant": {"events": events}}]}
    with pytest.raises(ScenarioError, match=r"^" + re.escape(where)):
        load_scenario(doc)


def test_the_drift_sweep_carries_its_events_into_its_scenarios() -> None:
    from zentrack.deploy.experiments.sweep.grid import plan, robot_table
    from zentrack.deploy.experiments.sweep.spec import load_sweep

    sw, _ = load_sweep("deploy/sweeps/drift.toml", ["seeds=[0]"])
    cases = [c for lc in plan(sw) for c in lc.cases if c.controller == sw.controllers[0]]
    assert len(cases) == len(sw.trajectories) * 4
    plants = {
        c.plant.name: load_scenario({"robots": [robot_table(sw, c)]}).robots[0].plant for c in cases
    }
    assert plants["nominal"].events == ()
    assert params_at(plants["drift"], 4.9).gain_v == 1.0
    assert params_at(plants["drift"], 20.0).gain_v == 0.6
    assert params_at(plants["dyn-payload"], 10.0).thetas[0] == 0.3906
    assert params_at(plants["slip"], 9.9).slip == 0.0 and params_at(plants["slip"], 10).slip == 0.2
    assert replace(plants["slip"], events=()) == PlantParams()


# ---------------------------------------------------------------------------------------------
# launched lockstep equals simulate, with events
# ---------------------------------------------------------------------------------------------

EVENTS_SCENARIO = """
name = "events"
duration = 4.0
timing = "lockstep"
seed = 5

[[robots]]
name = "ev"
trajectory = { shape = "circle" }
[robots.plant]
model = "dynamic"
slip_std = 0.02
[[robots.plant.events]]
at = 1.0
set = { gain_v = 0.7, theta = [0.39, 0.38, -0.0005, 0.9965, 0.0026, 1.08] }
[[robots.plant.events]]
t0 = 1.5
t1 = 3.0
ramp = { gain_w = 0.6, slip = 0.2 }
[[robots.plant.events]]
at = 2.0
set = { noise_xy = 0.01, dropout = 0.2 }
[[robots.controllers]]
name = "mit"
law = "mit"
"""


@pytest.mark.integration
def test_launched_lockstep_with_events_equals_simulate(launch, rt, tmp_path) -> None:
    path = rt.write_scenario(tmp_path / "events.toml", EVENTS_SCENARIO)
    sc = load_scenario(path)
    lc = launch(path, name="events")
    rc = lc.child.wait(120)
    assert rc == 0, lc.child.text[-6000:]
    log = rt.read_log(lc.mcap)
    rt.check_robot(log, sc, "ev")  # every pose and applied command, tick by tick
    poses = log.msgs("zentrack/ev/pose")
    assert len(poses) < 41, "the drop-outs scheduled from 2 s on happened"
    assert {p.seq for p in poses} >= set(range(20)), "no drop-out before 2 s"
