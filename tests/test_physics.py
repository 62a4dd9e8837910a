"""The MuJoCo plant (zentrack.physics) behind control/plant.py's Plant protocol: options
checked like every field, a step is a pure function of its state, the nominal robot tracks like
the analytic plant, and the physics shows — ice, torque limit, wheel odometry against truth."""

from __future__ import annotations

import numpy as np
import pytest

from zentrack.config.backends import backends, stepping
from zentrack.config.scenario import ScenarioError, load_scenario
from zentrack.control.kinematics import BasePose
from zentrack.deploy.experiments.simulate_cmd import result_metrics, simulate_one
from zentrack.physics.mujoco_plant import MujocoPlant
from zentrack.physics.options import parse_options

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
CIRCLE = ROOT / "deploy" / "mujoco_circle.toml"
PAPER = ROOT / "deploy" / "paper_circle.toml"
WHEELS = 'defaults.backend_options.odometry="wheels"'
#: an ice patch (μ = 0.05) over the start of the circle scenario's path
ICE = "defaults.backend_options.friction=[{x=[-3,0],y=[-3,0],mu=0.05}]"


def one(overrides: list[str], robot: str = "fixed", path=CIRCLE):
    sc = load_scenario(path, overrides)
    return simulate_one(sc, sc.robot(robot))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("defaults.backend_options.payload={mass=-1.0}", "robots[0].backend_options.payload.mass: must be >= 0"),
        ("defaults.backend_options.friction=[{x=[2,1],y=[0,1],mu=0.1}]", "robots[0].backend_options.friction[0]"),
        ('defaults.backend_options.model="nope"', "robots[0].backend_options.model: one of ('p3dx', 'turtlebot')"),
        ('defaults.backend_options.odometry="gps"', "robots[0].backend_options.odometry: one of ('truth', 'wheels')"),
        ("defaults.backend_options.slope={degrees=45.0}", "robots[0].backend_options.slope.degrees: must be < 30"),
        ("defaults.backend_options.torque_limit=0.0", "robots[0].backend_options.torque_limit: must be > 0"),
        ("defaults.backend_options.wheel_radius_scale=3.0", "robots[0].backend_options.wheel_radius_scale: must be <= 2"),
        ("defaults.backend_options.gravity=1.0", "robots[0].backend_options.gravity: unknown option"),
        ("defaults.plant.slip=0.1", "robots[0].plant: the \"mujoco\" backend steps its own plant"),
    ],
)
def test_bad_world_fails_at_start_naming_the_field(override, message) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(CIRCLE, [override])
    assert str(e.value).startswith(message), str(e.value)


def test_lockstep_is_a_capability_the_backend_declares() -> None:
    """mujoco steps (lockstep allowed, the sim process); ros2 does not (realtime only)."""
    assert backends()["mujoco"].steppable and backends()["sim"].steppable
    assert not backends()["ros2"].steppable
    assert load_scenario(CIRCLE).timing == "lockstep"
    with pytest.raises(ScenarioError, match="realtime only"):
        load_scenario(PAPER, ['robots.0.backend="ros2"'])


def test_a_step_is_a_pure_function_of_its_state() -> None:
    p = MujocoPlant(parse_options({"odometry": "wheels", "friction": [{"x": [0, 1], "y": [-1, 1], "mu": 0.05}]}))
    s0 = p.init(BasePose(0.0, 0.0, 0.3))
    a = p.step(s0, 0.4, 0.2, 0.1)
    p.step(a, -0.3, 0.5, 0.1)  # the scratch data moves on; the states do not
    b = p.step(s0, 0.4, 0.2, 0.1)
    assert np.array_equal(a.phys, b.phys) and a.odom == b.odom
    assert not a.phys.flags.writeable
    r1, r2 = one([WHEELS, ICE]), one([WHEELS, ICE])
    for f in ("x", "y", "theta", "v", "w"):
        assert np.array_equal(r1.pose[f], r2.pose[f]) and np.array_equal(r1.truth[f], r2.truth[f])


def test_nominal_model_tracks_like_the_analytic_plant() -> None:
    """The stated tolerance (docs/physics.md): IAE within 3 % (fixed gain) and 12 % (FL) of
    control/plant.py's nominal on the same circle."""
    for robot, tol in (("fixed", 0.03), ("fl", 0.12)):
        iae_mj = result_metrics(one([], robot))["iae"]
        iae_an = result_metrics(one([], robot, PAPER))["iae"]
        assert abs(iae_mj - iae_an) <= tol * iae_an, (robot, iae_mj, iae_an)


def test_on_ice_odometry_and_truth_diverge() -> None:
    def drift(res):
        return float(np.nanmax(np.hypot(res.pose["x"] - res.truth["x"], res.pose["y"] - res.truth["y"])))

    dry, ice = drift(one([WHEELS])), drift(one([WHEELS, ICE]))
    print(f"odometry - truth, max: {dry:.3f} m dry, {ice:.3f} m with the ice patch")
    assert dry < 0.2 and ice > 1.0
    # with truth as the pose (the default) there is no separate truth to record
    assert one([]).truth is None


def test_torque_limit_saturates_the_wheels_and_is_counted() -> None:
    nominal = one([])
    res = one(["defaults.backend_options.torque_limit=0.1"])
    assert nominal.plant["torque_limited_ticks"] == 0
    assert res.plant["torque_limited_ticks"] > 10, res.plant

    def lag(r):  # the command of tick k against the velocity measured at tick k + 1
        return float(np.mean(np.abs(r.applied["v"][:-1] - r.pose["v"][1:])))

    print(f"|v decided - v reached|: {lag(nominal):.4f} m/s nominal, {lag(res):.4f} limited")
    assert lag(res) > 2 * lag(nominal)
    p = stepping(load_scenario(CIRCLE, ["defaults.backend_options.torque_limit=0.2"]).robot("fixed")).plant
    s = p.init(BasePose(0.0, 0.0, 0.0))
    s = p.step(s, 1.0, 0.0, 0.1)
    assert ("torque_limit", "left wheel at its torque limit (0.2 N·m)") in p.step_events(s)


def test_world_options_change_the_physics() -> None:
    """Slope, payload and a wheel-radius mismatch each move the robot differently."""
    base = one([])
    for ov in (
        "defaults.backend_options.slope={degrees=10.0,heading=90.0}",
        "defaults.backend_options.payload={mass=15.0,offset=[-0.1,0.0,0.2]}",
        "defaults.backend_options.wheel_radius_scale=1.05",
        'defaults.backend_options.model="turtlebot"',
    ):
        res = one([ov])
        assert not np.allclose(res.pose["x"], base.pose["x"]), ov
        assert np.all(np.isfinite(res.pose["x"])), ov


def test_a_robot_that_tips_over_is_counted_and_said() -> None:
    """The printed law's bang-bang commands (v and ω from limit to limit between ticks) tip
    the modelled Pioneer over its axle on the circle; the plant counts the ticks it spends
    tipped and says when it went — a run on its back must not pass for tracking.  The other
    laws never tip it."""
    tipped = one([], robot="paper")
    assert tipped.plant["tipped_ticks"] > 100, tipped.plant
    for law in ("fixed", "fl"):
        assert one([], robot=law).plant["tipped_ticks"] == 0, law
    p = stepping(load_scenario(CIRCLE).robot("fixed")).plant
    s = p.init(BasePose(0.0, 0.0, 0.0))
    for _ in range(3):  # full speed ahead, then full speed astern: it pitches over its axle
        s = p.step(s, 1.2, 0.0, 0.1)
    events: list[tuple[str, str]] = []
    for _ in range(5):
        s = p.step(s, -1.2, 0.0, 0.1)
        events += p.step_events(s)
    assert s.tipped and ("tipped", "the chassis tipped over (tilt > 45°)") in events
