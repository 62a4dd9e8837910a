"""The simulated plant: kinematic and dynamic models, disturbances, seeding, validation."""

from __future__ import annotations

import itertools
import math
import typing
from dataclasses import replace

import numpy as np
import pytest

from zentrack.control.config import convert
from zentrack.control.kinematics import BasePose
from zentrack.control.plant import (
    THETA_SETS,
    PlantParams,
    PlantState,
    ThetaSet,
    plant_init,
    plant_measure,
    plant_step,
)
from zentrack.control.simulate import ControllerSpec, RobotSpec, simulate_robot

T = 0.1
P0 = BasePose(0.3, -0.2, 0.4)


def run(p: PlantParams, cmds, seed: int = 0, pose0: BasePose = P0) -> list[PlantState]:
    """States after 0, 1, … len(cmds) ticks under the command sequence."""
    s = plant_init(p, pose0, seed)
    out = [s]
    for v, w in cmds:
        s = plant_step(p, s, v, w, T)
        out.append(s)
    return out


def random_cmds(n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    return [
        (float(v), float(w))
        for v, w in zip(rng.uniform(-1, 1, n), rng.uniform(-0.6, 0.6, n), strict=True)
    ]


# ---------------------------------------------------------------------------------------------
# kinematic model
# ---------------------------------------------------------------------------------------------


def test_kinematic_plant_is_the_exact_arc():
    v, w = 0.5, 0.4
    states = run(PlantParams(), [(v, w)] * 40)
    r = v / w
    cx, cy = P0.x - r * math.sin(P0.theta), P0.y + r * math.cos(P0.theta)
    for k, s in enumerate(states):
        th = P0.theta + w * k * T
        assert s.pose.theta == pytest.approx(th, abs=1e-12)
        assert s.pose.x == pytest.approx(cx + r * math.sin(th), abs=1e-12)
        assert s.pose.y == pytest.approx(cy - r * math.cos(th), abs=1e-12)
        assert s.k == k
    assert (states[-1].v, states[-1].w) == (v, w)
    m = plant_measure(PlantParams(), states[-1])
    assert tuple(m) == (*states[-1].pose, v, w)


def test_kinematic_straight_line():
    s = run(PlantParams(), [(0.7, 0.0)] * 10, pose0=BasePose(0.0, 0.0, 0.0))[-1]
    assert s.pose == pytest.approx((0.7, 0.0, 0.0), abs=1e-12)


# ---------------------------------------------------------------------------------------------
# dynamic model (Martins et al. 2008)
# ---------------------------------------------------------------------------------------------


def test_dynamic_step_response_equals_the_first_order_limit():
    """θ3 = θ5 = 0 decouples the model into two first-order lags with known solutions."""
    t1, t2, t4, t6 = 0.2604, 0.2509, 0.9965, 1.0768
    p = PlantParams(model="dynamic", theta=(t1, t2, 0.0, t4, 0.0, t6))
    u_ref, w_ref = 0.5, 0.3
    states = run(p, [(u_ref, w_ref)] * 30, pose0=BasePose(0.0, 0.0, 0.0))
    tau_u, tau_w = t1 / t4, t2 / t6
    for k, s in enumerate(states):
        t = k * T
        assert s.v == pytest.approx(u_ref / t4 * (1.0 - math.exp(-t / tau_u)), abs=1e-8)
        assert s.w == pytest.approx(w_ref / t6 * (1.0 - math.exp(-t / tau_w)), abs=1e-8)
        # θ(t) = ∫ω: the pose is integrated together with the velocities
        th = w_ref / t6 * (t - tau_w * (1.0 - math.exp(-t / tau_w)))
        assert s.pose.theta == pytest.approx(th, abs=1e-8)
    assert plant_measure(p, states[-1])[3:] == (states[-1].v, states[-1].w)


def test_dynamic_straight_line_distance_is_the_integral_of_u():
    t1, t4 = 0.2604, 0.9965
    p = PlantParams(model="dynamic", theta=(t1, 0.2509, 0.0, t4, 0.0, 1.0768))
    s = run(p, [(0.4, 0.0)] * 20, pose0=BasePose(0.0, 0.0, 0.0))[-1]
    t, tau = 20 * T, t1 / t4
    assert s.pose.x == pytest.approx(0.4 / t4 * (t - tau * (1.0 - math.exp(-t / tau))), abs=1e-8)
    assert s.pose.y == pytest.approx(0.0, abs=1e-15)


def test_dynamic_p3dx_reaches_the_coupled_equilibrium():
    """With θ3, θ5 ≠ 0 the equilibrium solves θ4 u − θ3 ω² = u_ref, (θ6 + θ5 u) ω = ω_ref."""
    p = PlantParams(model="dynamic")
    _, _, t3, t4, t5, t6 = p.thetas
    u_ref, w_ref = 0.8, 0.5
    s = run(p, [(u_ref, w_ref)] * 100)[-1]
    assert t4 * s.v - t3 * s.w**2 == pytest.approx(u_ref, abs=1e-9)
    assert (t6 + t5 * s.v) * s.w == pytest.approx(w_ref, abs=1e-9)
    # and it is not the decoupled answer (the coupling terms are there, with their signs)
    assert s.v != pytest.approx(u_ref / t4, abs=1e-6)
    assert s.w != pytest.approx(w_ref / t6, abs=1e-6)


def test_dynamic_rk4_substeps_converge():
    cmds = random_cmds(30)
    fine = run(PlantParams(model="dynamic", substeps=200), cmds)[-1]
    default = run(PlantParams(model="dynamic"), cmds)[-1]
    coarse = run(PlantParams(model="dynamic", substeps=1), cmds)[-1]

    def err(s):
        return max(
            abs(a - b)
            for a, b in zip((*s.pose, s.v, s.w), (*fine.pose, fine.v, fine.w), strict=True)
        )

    assert err(default) < 1e-7
    assert err(default) < err(coarse)


def test_dynamic_model_lags_the_kinematic_one():
    cmds = [(0.5, 0.0)] * 5
    kin = run(PlantParams(), cmds)[-1]
    dyn = run(PlantParams(model="dynamic"), cmds)[-1]
    assert 0.0 < dyn.v < kin.v

    def d(s):
        return math.hypot(s.pose.x - P0.x, s.pose.y - P0.y)

    assert d(dyn) < 0.8 * d(kin)


# ---------------------------------------------------------------------------------------------
# disturbances
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_gain_error_scales_the_motion(model):
    base = PlantParams(model=model)
    theta = base.thetas
    cmds = [(0.5, 0.0)] * 60
    s1 = run(base, cmds, pose0=BasePose(0, 0, 0))[-1]
    s08 = run(replace(base, gain_v=0.8), cmds, pose0=BasePose(0, 0, 0))[-1]
    assert s08.pose.x == pytest.approx(0.8 * s1.pose.x, rel=1e-9)
    assert s08.v == pytest.approx(0.8 * s1.v, rel=1e-9)
    rot = [(0.0, 0.4)] * 60
    r1 = run(base, rot, pose0=BasePose(0, 0, 0))[-1]
    r12 = run(replace(base, gain_w=1.2), rot, pose0=BasePose(0, 0, 0))[-1]
    # dynamic: exact up to the θ3·ω² → u → θ5·u·ω coupling, which is not linear in the gain
    assert r12.pose.theta == pytest.approx(
        1.2 * r1.pose.theta, rel=1e-9 if model == "kinematic" else 1e-5
    )
    if model == "kinematic":
        assert s08.v == pytest.approx(0.4) and r12.w == pytest.approx(0.48)
    else:
        assert r12.w == pytest.approx(1.2 * 0.4 / theta[5], rel=1e-6)  # steady state


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
@pytest.mark.parametrize("d", [1, 3])
def test_delay_shifts_the_command_by_exactly_d_ticks(model, d):
    cmds = random_cmds(40)
    now = run(PlantParams(model=model), cmds)
    late = run(PlantParams(model=model, delay_ticks=d), cmds)
    # the first d ticks execute the zero commands the delay line starts with
    for s in late[: d + 1]:
        assert s.pose == P0 and (s.v, s.w) == (0.0, 0.0)
    # afterwards: the delayed plant is the undelayed one, d ticks later, exactly
    for k in range(len(cmds) - d + 1):
        a, b = late[k + d], now[k]
        assert a.pose == pytest.approx(b.pose, abs=1e-12)
        assert (a.v, a.w) == pytest.approx((b.v, b.w), abs=1e-12)
    assert len(late[-1].queue) == d
    assert late[-1].queue == tuple(cmds[-d:])


def test_delay_must_not_be_one_tick_too_many():
    cmds = [(0.5, 0.0)] + [(0.0, 0.0)] * 5
    late = run(PlantParams(delay_ticks=2), cmds)
    moved = [k for k in range(1, len(late)) if late[k].pose != late[k - 1].pose]
    assert moved == [3]  # the command of tick 0 runs during tick 2, seen at k = 3


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_slip_reduces_the_distance_not_the_encoder_velocity(model):
    cmds = [(0.5, 0.2)] * 50
    s0 = run(PlantParams(model=model), cmds, pose0=BasePose(0, 0, 0))
    s1 = run(PlantParams(model=model, slip=0.25), cmds, pose0=BasePose(0, 0, 0))

    def path(ss):
        return sum(math.dist(a.pose[:2], b.pose[:2]) for a, b in itertools.pairwise(ss))

    assert path(s1) == pytest.approx(0.75 * path(s0), rel=1e-4)
    assert s1[-1].pose.theta == pytest.approx(0.75 * s0[-1].pose.theta, rel=1e-9)
    assert (s1[-1].v, s1[-1].w) == pytest.approx((s0[-1].v, s0[-1].w), rel=1e-12)


def test_stochastic_slip_is_seeded_and_loses_motion():
    p = PlantParams(slip=0.2, slip_std=0.1)
    cmds = [(0.5, 0.0)] * 100
    a = run(p, cmds, seed=1, pose0=BasePose(0, 0, 0))[-1]
    b = run(p, cmds, seed=1, pose0=BasePose(0, 0, 0))[-1]
    c = run(p, cmds, seed=2, pose0=BasePose(0, 0, 0))[-1]
    assert a == b
    assert a.pose != c.pose
    nominal = 0.5 * 100 * T
    assert 0.75 * nominal < a.pose.x < 0.85 * nominal
    steps = np.diff([s.pose.x for s in run(p, cmds, seed=3, pose0=BasePose(0, 0, 0))])
    assert np.std(steps / (0.5 * T)) > 0.05  # it does vary from tick to tick
    assert np.all(steps >= 0.0) and np.all(steps <= 0.5 * T + 1e-15)


def test_odometry_noise_is_seeded_and_leaves_the_true_state_alone():
    p = PlantParams(noise_xy=0.02, noise_theta=0.01)
    cmds = random_cmds(20)
    clean = run(PlantParams(), cmds)
    noisy = run(p, cmds)
    assert [s.pose for s in noisy] == [s.pose for s in clean]
    m1 = [plant_measure(p, s) for s in run(p, cmds, seed=5)]
    m2 = [plant_measure(p, s) for s in run(p, cmds, seed=5)]
    m3 = [plant_measure(p, s) for s in run(p, cmds, seed=6)]
    assert m1 == m2
    assert all(a[:3] != b[:3] for a, b in zip(m1, m3, strict=True))
    s = noisy[-1]
    assert plant_measure(p, s) == plant_measure(p, s)  # a pure function of the state
    assert plant_measure(p, s)[:3] != tuple(s.pose)


def test_odometry_noise_has_the_configured_std():
    sxy, sth, n = 0.03, 0.02, 4000
    p = PlantParams(noise_xy=sxy, noise_theta=sth)
    s0 = plant_init(p, P0, seed=11)
    e = np.array([np.subtract(plant_measure(p, s0._replace(k=k))[:3], P0) for k in range(n)])
    for col, std in ((0, sxy), (1, sxy), (2, sth)):
        assert abs(e[:, col].mean()) < 4 * std / math.sqrt(n)
        assert e[:, col].std() == pytest.approx(std, rel=0.08)
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 0.1
    # velocities are reported as they are
    assert all(plant_measure(p, s0._replace(k=k))[3:] == (0.0, 0.0) for k in range(10))


def test_dropout_rate_roughly_matches_and_is_seeded():
    p = PlantParams(dropout=0.2)
    n = 5000
    s0 = plant_init(p, P0, seed=3)
    drops = [plant_measure(p, s0._replace(k=k)) is None for k in range(n)]
    assert sum(drops) / n == pytest.approx(0.2, abs=0.03)
    again = [plant_measure(p, s0._replace(k=k)) is None for k in range(n)]
    other = [plant_measure(p, s0._replace(k=k, seed=4)) is None for k in range(n)]
    assert drops == again and drops != other
    assert all(plant_measure(PlantParams(), s0._replace(k=k)) is not None for k in range(100))
    assert all(
        plant_measure(PlantParams(dropout=1.0), s0._replace(k=k)) is None for k in range(100)
    )


def test_disturbances_compose_and_runs_are_pure_functions_of_the_seed():
    p = PlantParams(
        model="dynamic",
        gain_v=0.9,
        gain_w=1.1,
        slip=0.05,
        slip_std=0.02,
        delay_ticks=2,
        noise_xy=0.01,
        noise_theta=0.005,
        dropout=0.1,
    )
    cmds = random_cmds(50)
    a = run(p, cmds, seed=9)
    b = run(p, cmds, seed=9)
    c = run(p, cmds, seed=10)
    assert a == b and a[-1] != c[-1]
    assert [plant_measure(p, s) for s in a] == [plant_measure(p, s) for s in b]
    assert all(math.isfinite(x) for x in (*a[-1].pose, a[-1].v, a[-1].w))


def test_negative_seeds_are_accepted_deterministically():
    p = PlantParams(noise_xy=0.1)
    assert plant_measure(p, plant_init(p, P0, -1)) == plant_measure(p, plant_init(p, P0, -1))


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------


def test_the_cited_p3dx_parameters():
    assert THETA_SETS["p3dx_lrf"] == (0.2604, 0.2509, -0.0005, 0.9965, 0.0026, 1.0768)
    assert THETA_SETS["p3dx_2018"] == (0.5338, 0.2168, -0.0134, 0.9560, -0.0843, 1.0590)
    assert PlantParams().thetas == THETA_SETS["p3dx_lrf"]
    assert PlantParams(theta_set="p3dx_2018").thetas == THETA_SETS["p3dx_2018"]
    p = plant_params({"theta": [1, 2, 3, 4, 5, 6]})  # a list (TOML) becomes a tuple of floats
    assert p.theta == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0) and p.thetas == p.theta
    assert all(type(t) is float for t in p.theta)
    hash(p)
    assert set(typing.get_args(ThetaSet)) == set(THETA_SETS)  # the Literal names every set


def plant_params(table: dict) -> PlantParams:
    """A ``plant`` table as the scenario loader converts it (errors name ``plant.<field>``)."""
    return convert({"plant": table}, RobotSpec).plant


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"model": "bicycle"}, "plant.model"),
        ({"theta_set": "p2dx"}, "plant.theta_set"),
        ({"theta": (1.0, 2.0)}, "plant.theta"),
        ({"theta": [1.0, 2.0, 3.0, 4.0, 5.0, math.nan]}, "plant.theta"),
        ({"theta": (0.0, 0.25, 0.0, 1.0, 0.0, 1.0)}, "plant.theta"),
        ({"theta": (0.26, 0.25, 0.0, -1.0, 0.0, 1.0)}, "plant.theta"),
        ({"theta": "abc"}, "plant.theta"),
        ({"substeps": 0}, "plant.substeps"),
        ({"substeps": 2.0}, "plant.substeps"),
        ({"gain_v": 0.0}, "plant.gain_v"),
        ({"gain_v": math.inf}, "plant.gain_v"),
        ({"gain_w": -1.0}, "plant.gain_w"),
        ({"gain_w": "1"}, "plant.gain_w"),
        ({"slip": 1.0}, "plant.slip"),
        ({"slip": -0.1}, "plant.slip"),
        ({"slip_std": -0.1}, "plant.slip_std"),
        ({"delay_ticks": -1}, "plant.delay_ticks"),
        ({"delay_ticks": 1.5}, "plant.delay_ticks"),
        ({"delay_ticks": True}, "plant.delay_ticks"),
        ({"noise_xy": -0.01}, "plant.noise_xy"),
        ({"noise_theta": math.nan}, "plant.noise_theta"),
        ({"dropout": 1.5}, "plant.dropout"),
        ({"dropout": -0.1}, "plant.dropout"),
    ],
)
def test_bad_fields_are_named(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.") + r"(\[\d\])?:"):
        plant_params(kwargs)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"model": "bicycle"}, "plant.model: one of ('dynamic', 'kinematic'), got 'bicycle'"),
        ({"substeps": 0}, "plant.substeps: must be >= 1, got 0"),
        ({"substeps": 2000}, "plant.substeps: must be <= 1000, got 2000"),
        ({"gain_v": 0.0}, "plant.gain_v: must be > 0, got 0.0"),
        ({"gain_v": 11.0}, "plant.gain_v: must be <= 10, got 11.0"),
        ({"slip": 1.0}, "plant.slip: must be < 1, got 1.0"),
        ({"noise_xy": -0.01}, "plant.noise_xy: must be >= 0, got -0.01"),
        ({"dropout": 1.5}, "plant.dropout: must be <= 1, got 1.5"),
        ({"delay_ticks": True}, "plant.delay_ticks: expected an integer, got True"),
        ({"theta": [1.0, 2.0]}, "plant: plant.theta: expected 6 numbers (θ1…θ6), got 2"),
    ],
)
def test_messages_name_the_field_and_the_bound(table, message):
    with pytest.raises(ValueError) as e:
        plant_params(table)
    assert str(e.value) == message


def test_a_scenario_can_select_the_dynamic_plant():
    from zentrack.config.scenario import load_scenario

    doc = {
        "robots": [
            {
                "name": "r",
                "controllers": [{"name": "f", "law": "fixed"}],
                "plant": {"model": "dynamic", "theta": [0.3, 0.3, 0, 1, 0, 1], "delay_ticks": 1},
            }
        ]
    }
    plant = load_scenario(doc).robots[0].plant
    assert plant == PlantParams(
        model="dynamic", theta=(0.3, 0.3, 0.0, 1.0, 0.0, 1.0), delay_ticks=1
    )
    doc["robots"][0]["plant"] = {"gain_v": -2}
    with pytest.raises(ValueError, match=r"plant\.gain_v"):
        load_scenario(doc)


# ---------------------------------------------------------------------------------------------
# closed loop
# ---------------------------------------------------------------------------------------------


def tracking_error(plant: PlantParams, seed: int = 0) -> np.ndarray:
    robot = RobotSpec(
        controllers=(ControllerSpec("fixed", "fixed", {"kx": 1.0, "ky": 1.0}),),
        plant=plant,
    )
    res = simulate_robot(robot, duration=25.0, seed=seed)
    return np.hypot(res.ref["x"] - res.h["x"], res.ref["y"] - res.h["y"])


@pytest.mark.parametrize("theta_set", sorted(THETA_SETS))
def test_p3dx_dynamic_plant_still_tracks_the_circle(theta_set):
    rho = tracking_error(PlantParams(model="dynamic", theta_set=theta_set))
    kin = tracking_error(PlantParams())
    assert np.all(np.isfinite(rho))
    assert rho[0] == pytest.approx(math.hypot(2.0, 1.0))
    assert rho[-1] < 0.10
    assert np.max(np.abs(rho - kin)) > 1e-3  # the dynamics did change the run


def test_closed_loop_with_noise_and_dropouts_stays_finite_and_close():
    plant = PlantParams(
        model="dynamic", noise_xy=0.005, noise_theta=0.005, dropout=0.05, delay_ticks=1
    )
    rho = tracking_error(plant, seed=1)
    seen = rho[np.isfinite(rho)]
    assert len(seen) < len(rho)  # some poses dropped
    assert np.median(seen[-50:]) < 0.10
    assert np.array_equal(rho, tracking_error(plant, seed=1), equal_nan=True)
