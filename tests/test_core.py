"""The pure control core: kinematics, trajectories, laws, limits, supervisor, in-process sim."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from zentrack.control import supervisor as sup
from zentrack.control.config import convert
from zentrack.control.kinematics import BasePose, h_velocity, integrate_arc, point_h, wrap_angle
from zentrack.control.laws import (
    LAWS,
    Controller,
    FlParams,
    MitParams,
    PaperParams,
    PoseIn,
    RefIn,
    eq6,
    make_params,
    paper_init,
    paper_step,
)
from zentrack.control.limits import AccelParams, LimitParams, limit, ramp_to
from zentrack.control.simulate import ControllerSpec, RobotSpec, simulate_robot, translated
from zentrack.control.trajectories import SHAPES, default_trajectory, sample

TIMES = np.linspace(0.0, 90.0, 37)


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_trajectory_derivatives_match_finite_differences(shape):
    tr = replace(default_trajectory(shape), cx=0.3, cy=-0.2, phase=0.4, t0=1.0)
    h = 1e-5
    for t in TIMES:
        s, sp, sm = sample(tr, t), sample(tr, t + h), sample(tr, t - h)
        assert abs((sp.x - sm.x) / (2 * h) - s.vx) < 1e-6
        assert abs((sp.y - sm.y) / (2 * h) - s.vy) < 1e-6
        assert abs((sp.vx - sm.vx) / (2 * h) - s.ax) < 1e-6
        assert abs((sp.vy - sm.vy) / (2 * h) - s.ay) < 1e-6
        # feed-forward: heading along the velocity, w = dθd/dt, v = |ḣd|
        assert abs(wrap_angle(s.theta - math.atan2(s.vy, s.vx))) < 1e-12
        assert abs(wrap_angle(sp.theta - sm.theta) / (2 * h) - s.w) < 1e-6
        assert abs(s.v - math.hypot(s.vx, s.vy)) < 1e-12


def test_trajectory_defaults_follow_the_spec():
    c = sample(default_trajectory("circle"), 0.0)
    assert (c.x, c.y) == (1.0, 0.0)
    lem = default_trajectory("lemniscate")
    assert lem.period == 40.0 and sample(lem, 10.0).x == pytest.approx(1.5)
    lis = default_trajectory("lissajous")
    assert lis.period == 90.0 and sample(lis, 0.0).x == 1.0
    with pytest.raises(ValueError, match="trajectory.shape"):
        default_trajectory("spiral")


def rk4_unicycle(p: BasePose, v: float, w: float, dt: float, n: int) -> BasePose:
    x = np.array(p, dtype=float)

    def f(s):
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])

    h = dt / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return BasePose(*x)


@pytest.mark.parametrize("v, w", [(0.5, 0.3), (1.0, -0.6), (0.2, 0.0), (0.0, 0.5), (-0.4, 1e-12)])
def test_integrator_is_the_closed_form_arc(v, w):
    p0 = BasePose(0.3, -1.2, 0.7)
    dt = 2.0
    p1 = integrate_arc(p0, v, w, dt)
    if abs(w) > 1e-6:
        r = v / w
        cx, cy = p0.x - r * math.sin(p0.theta), p0.y + r * math.cos(p0.theta)
        assert math.hypot(p1.x - cx, p1.y - cy) == pytest.approx(abs(r), abs=1e-9)
        th = p0.theta + w * dt
        assert p1.x == pytest.approx(cx + r * math.sin(th), abs=1e-9)
        assert p1.y == pytest.approx(cy - r * math.cos(th), abs=1e-9)
    ref = rk4_unicycle(p0, v, w, dt, 4000)
    assert max(abs(a - b) for a, b in zip(p1, ref, strict=True)) < 1e-9
    # composition: two half steps equal one step
    half = integrate_arc(integrate_arc(p0, v, w, dt / 2), v, w, dt / 2)
    assert max(abs(a - b) for a, b in zip(p1, half, strict=True)) < 1e-9


@pytest.mark.parametrize("law", ["fixed", "paper", "mit"])
def test_zero_error_gives_hdot_equal_hdot_desired(law):
    rng = np.random.default_rng(1)
    ctrl = Controller.create(law)
    for _ in range(50):
        theta = rng.uniform(-math.pi, math.pi)
        pose = PoseIn(*rng.normal(size=2), theta)
        hx, hy = point_h(BasePose(pose.x, pose.y, theta), 0.1)
        vx, vy = rng.normal(size=2)
        ref = RefIn(0.0, hx, hy, vx, vy, math.atan2(vy, vx), math.hypot(vx, vy), 0.0)
        out = ctrl.step(pose, ref)
        assert out.ex == 0.0 and out.ey == 0.0
        hdx, hdy = h_velocity(theta, out.v, out.w, 0.1)
        assert abs(hdx - vx) < 1e-12 and abs(hdy - vy) < 1e-12


def test_eq6_is_saturated_by_I():
    v, w = eq6(0.0, 1e6, 0.0, 0.0, 0.0, 1.0, 1.0, 25.0, 25.0, 0.1)
    assert v == pytest.approx(25.0) and w == pytest.approx(0.0)


def run(shape: str, law: str, params: dict | None = None, **kw) -> object:
    robot = RobotSpec(
        name="r",
        trajectory=default_trajectory(shape),
        controllers=(ControllerSpec("c", law, params or {}),),
        **kw,
    )
    return simulate_robot(robot)


def final_error(res) -> float:
    return math.hypot(res.ref["x"][-1] - res.h["x"][-1], res.ref["y"][-1] - res.h["y"][-1])


@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize(
    "law, params, bound",
    [("fixed", {"kx": 1.0, "ky": 1.0}, 0.05), ("mit", {}, 0.05), ("fl", {}, 0.10)],
)
def test_controllers_converge_on_paper_trajectories(shape, law, params, bound):
    res = run(shape, law, params)
    assert final_error(res) < bound
    assert np.all(np.abs(res.applied["v"]) <= 1.0) and np.all(np.abs(res.applied["w"]) <= 0.6)


def test_fixed_with_paper_gain_is_slow():
    # k0 = 0.1 is a 10 s time constant: after 25 s the error is still well above 5 cm
    assert final_error(run("circle", "fixed")) > 0.05


def errors(res) -> np.ndarray:
    return np.stack([res.cmd["c"]["ex"], res.cmd["c"]["ey"]])


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_mit_is_translation_invariant(shape):
    robot = RobotSpec(
        name="r", trajectory=default_trajectory(shape), controllers=(ControllerSpec("c", "mit"),)
    )
    a, b = simulate_robot(robot), simulate_robot(translated(robot, 100.0, -50.0))
    assert np.max(np.abs(errors(a) - errors(b))) < 1e-9
    assert np.max(np.abs(a.cmd["c"]["kx"] - b.cmd["c"]["kx"])) < 1e-9


def test_paper_is_not_translation_invariant():
    robot = RobotSpec(
        name="r",
        trajectory=default_trajectory("circle"),
        controllers=(ControllerSpec("c", "paper"),),
    )
    a, b = simulate_robot(robot), simulate_robot(translated(robot, 100.0, -50.0))
    assert np.max(np.abs(errors(a) - errors(b))) > 1e-3
    # the shifted run needs the atanh guard (|l| ≥ 1), the nominal one does not
    assert a.final_states["c"].guard_atanh == 0
    assert b.final_states["c"].guard_atanh > 0


def test_paper_guard_atanh():
    p = PaperParams()
    s = paper_init(p)
    pose = PoseIn(100.0, 100.0, 0.0)  # l = (x − xm − 2xd)/I far below −1 on both axes
    ref = RefIn(0.0, 100.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _, s = paper_step(p, s, pose, ref)
    assert s.guard_atanh == 2 and math.isfinite(s.kx)


def test_paper_guard_k_floor():
    p = PaperParams(kx0=0.0, ky0=0.0)
    s = paper_init(p)
    _, s = paper_step(p, s, PoseIn(0.0, 0.0, 0.0), RefIn(0.0, 1.0, 1.0, 0, 0, 0, 0, 0))
    _, s = paper_step(p, s, PoseIn(0.0, 0.0, 0.0), RefIn(0.1, 1.0, 1.0, 0, 0, 0, 0, 0))
    assert s.guard_k_floor >= 2 and math.isfinite(s.kx) and math.isfinite(s.ky)


def test_paper_guard_nonfinite():
    p = PaperParams(kx0=1e-9, ky0=1e-9)
    s = replace(paper_init(p), xm=-1e300, ym=-1e300)
    _, s2 = paper_step(p, s, PoseIn(1e300, 1e300, 0.0), RefIn(0.0, 0.0, 0.0, 0, 0, 0, 0, 0))
    assert s2.guard_nonfinite == 2
    assert s2.kx == s.kx and s2.ky == s.ky


def test_paper_gains_rise_on_the_circle():
    res = run("circle", "paper")
    assert res.cmd["c"]["kx"][-1] > 1.0  # Fig. 5 of the paper shows the gains rising


def test_mit_gains_stay_projected():
    p = MitParams()
    for shape in sorted(SHAPES):
        res = run(shape, "mit")
        k = np.concatenate([res.cmd["c"]["kx"], res.cmd["c"]["ky"]])
        assert np.all((k >= p.k_min - 1e-15) & (k <= p.k_max + 1e-15))
        assert np.all(np.isfinite(k))
    with pytest.raises(ValueError, match="mit.k_max"):
        MitParams(k_max=25.0)  # above 2/T


def test_fl_is_defined_at_zero_velocity():
    out = Controller.create("fl").step(PoseIn(0.0, 0.0, 0.3), RefIn(0, 1.0, 0.5, 0, 0, 0, 0, 0))
    assert math.isfinite(out.v) and math.isfinite(out.w)
    with pytest.raises(ValueError, match="fl.zeta"):
        make_params("fl", {"zeta": 1.5})
    for values, message in (
        ({"zeta": 1.5}, "fl.zeta: must be < 1, got 1.5"),
        ({"zeta": 0.0}, "fl.zeta: must be > 0, got 0.0"),
        ({"b": -1.0}, "fl.b: must be > 0, got -1.0"),
    ):
        with pytest.raises(ValueError) as e:
            make_params("fl", values)
        assert str(e.value) == message
    assert make_params("fl", {"zeta": 0.5}) == FlParams(zeta=0.5)


def test_registry_and_params():
    assert set(LAWS) == {"fixed", "paper", "mit", "fl", "gainadapt"}
    with pytest.raises(ValueError, match="unknown parameter"):
        make_params("fixed", {"kz": 1})
    # typed by the dataclass' annotations: ints are numbers, bools and strings are not
    assert make_params("fixed", {"kx": 2}).kx == 2.0
    for values, message in (
        (
            {"kz": 1},
            "fixed.kz: unknown parameter (known in FixedParams: ['a', 'ix', 'iy', 'kx', 'ky'])",
        ),
        ({"kx": "high"}, "fixed.kx: expected a number, got 'high'"),
        ({"kx": True}, "fixed.kx: expected a number, got True"),
        ({"kx": math.nan}, "fixed.kx: must be finite, got nan"),
    ):
        with pytest.raises(ValueError) as e:
            make_params("fixed", values)
        assert str(e.value) == message
    with pytest.raises(ValueError, match="^mit.freeze_when_saturated: expected true or false"):
        make_params("mit", {"freeze_when_saturated": 1})
    with pytest.raises(ValueError, match="^mit.k_max: must be below the sampling limit"):
        make_params("mit", {"k_max": 30.0})
    with pytest.raises(ValueError, match="unknown control law"):
        Controller.create("pid")


def test_limits_clip_and_scale():
    assert limit(2.0, 0.1, LimitParams()) == (1.0, 0.1, True, False)
    assert limit(-0.5, -3.0, LimitParams()) == (-0.5, -0.6, False, True)
    v, w, sv, sw = limit(2.0, 0.3, LimitParams(mode="scale"))
    assert (v, w) == pytest.approx((1.0, 0.15)) and sv and sw  # curvature w/v kept
    assert limit(math.nan, 0.0, LimitParams())[:2] == (0.0, 0.0)
    with pytest.raises(ValueError, match="limits.v_max"):
        convert({"v_max": -1}, LimitParams, at="limits")
    with pytest.raises(ValueError) as e:
        convert({"mode": "round"}, LimitParams, at="limits")
    assert str(e.value) == "limits.mode: one of ('clip', 'scale'), got 'round'"


def test_supervisor_selection_deadman_and_refusal():
    p = sup.SafetyParams()
    s = sup.init("a")
    s = sup.on_cmd(s, "a", 0.5, 0.1, 0, since=0.0)
    s = sup.on_cmd(s, "b", 0.2, 0.0, 0, since=0.0)
    s, d = sup.decide(s, p, now=0.05)
    assert (d.v, d.source) == (0.5, "a")
    s, ok, _ = sup.on_select(s, "c", alive={"a", "b"})
    assert not ok and s.selected == "a" and s.refused_selects == 1
    s, ok, _ = sup.on_select(s, "b", alive={"a", "b"})
    s, d = sup.decide(s, p, now=0.06)
    assert d.source == "a"  # a select takes effect at the next tick
    s, ev = sup.begin_tick(s)
    assert s.selected == "b" and ev[0][0] == "switch"
    s, d = sup.decide(s, p, now=0.1)
    assert (d.v, d.source) == (0.2, "b")
    s, d = sup.decide(s, p, now=0.31)
    assert (d.v, d.w, d.source) == (0.0, 0.0, "deadman") and d.events[0][0] == "deadman"
    s = sup.on_cmd(s, "b", math.nan, 0.0, 1, since=0.32)  # non-finite never moves the robot
    s, d = sup.decide(s, p, now=0.33)
    assert (d.v, d.source) == (0.0, "deadman")
    s, d = sup.decide_lockstep(s, p, pose_seq=5)
    assert d.source == "timeout" and s.timeouts == 1


def test_supervisor_ages_a_command_by_its_pose_not_its_arrival():
    """A backlog released by a healed link: commands answering poses of 2 s ago arrive now;
    their age is their pose's, so they never move the robot; an older tick never replaces a
    newer one."""
    p = sup.SafetyParams(cmd_timeout=0.3)
    s = sup.init("a")
    s = sup.on_cmd(s, "a", 0.5, 0.0, 10, since=1.0)  # pose 10 published at t = 1.0
    s, d = sup.decide(s, p, now=1.1)
    assert (d.v, d.source) == (0.5, "a")
    s, d = sup.decide(s, p, now=3.2)  # the link was cut at 1.05
    assert d.source == "deadman"
    s = sup.on_cmd(s, "a", 0.9, 0.0, 12, since=1.2)  # arrives at 3.21: 2 s old
    s, d = sup.decide(s, p, now=3.25)
    assert (d.v, d.source) == (0.0, "deadman") and s.latest["a"].pose_seq == 12
    s = sup.on_cmd(s, "a", 0.7, 0.0, 32, since=3.2)  # the first fresh answer
    s, d = sup.decide(s, p, now=3.3)
    assert (d.v, d.source) == (0.7, "a") and d.events[0][0] == "deadman_clear"
    s = sup.on_cmd(s, "a", 0.1, 0.0, 31, since=3.1)  # late, and older than what is kept
    assert s.latest["a"].pose_seq == 32 and s.old_cmds == 1


def test_a_command_stale_on_arrival_is_counted_not_recorded():
    """Realtime arrival (on_cmd_at): older than cmd_timeout since its pose, or answering a
    pose the robot never published — never recorded, so it cannot replace a fresh command."""
    p = sup.SafetyParams(cmd_timeout=0.3)
    s = sup.init("a")
    s, ok = sup.on_cmd_at(s, p, "a", 0.5, 0.0, 10, since=1.0, now=1.2)
    assert ok and s.latest["a"].pose_seq == 10 and s.stale_cmds == 0
    s, ok = sup.on_cmd_at(s, p, "a", 0.9, 0.0, 11, since=1.1, now=1.41)  # 0.31 s old
    assert not ok and s.latest["a"].pose_seq == 10 and s.stale_cmds == 1
    s, ok = sup.on_cmd_at(s, p, "a", 0.9, 0.0, 99, since=None, now=1.5)  # unknown pose
    assert not ok and s.latest["a"].pose_seq == 10 and s.stale_cmds == 2
    s, ok = sup.on_cmd_at(s, p, "a", 0.2, 0.0, 12, since=2.0, now=2.25)  # within the bound
    assert ok and s.latest["a"].v == 0.2


# ---- acceleration limits (SafetyParams.accel) ------------------------------------------------

T = 0.1
ACCEL = sup.SafetyParams(accel=AccelParams())


def test_accel_params_from_a_table_and_their_errors():
    assert convert({}, sup.SafetyParams).accel is None  # off unless a scenario asks
    on = convert({"accel": {}}, sup.SafetyParams)
    assert on.accel == AccelParams() and on.accel.decel() == (on.accel.dv, on.accel.dw)
    assert math.isclose(on.accel.dw, math.radians(100.0))  # a Pioneer 3-DX's 100 °/s²
    p = convert({"accel": {"dv": 0.5, "dv_decel": 1.0}}, sup.SafetyParams).accel
    assert p is not None and p.decel() == (1.0, p.dw)
    with pytest.raises(ValueError, match=r"^safety\.accel\.dv: must be > 0, got 0"):
        convert({"accel": {"dv": 0}}, sup.SafetyParams, at="safety")
    with pytest.raises(ValueError, match=r"^safety\.accel\.jerk: unknown field"):
        convert({"accel": {"jerk": 1.0}}, sup.SafetyParams, at="safety")


def _lockstep(s, p, cmds):
    """One lockstep decision per (v, w) answer (None: no answer → timeout)."""
    out = []
    for k, c in enumerate(cmds):
        if c is not None:
            s = sup.on_cmd(s, "a", c[0], c[1], k, k * T)
        s, d = sup.decide_lockstep(s, p, k, T)
        out.append(d)
    return s, out


def test_a_step_command_ramps_at_the_acceleration_limit():
    """0 → (1 m/s, 0.6 rad/s) at once: v grows by dv·T a tick, ω by dω·T, until the command
    (the velocity limits' own values) is reached; each limited tick is flagged and counted."""
    a = ACCEL.accel
    n = 60
    s, ds = _lockstep(sup.init("a"), ACCEL, [(5.0, 3.0)] * n)  # beyond the velocity limits
    v = np.array([d.v for d in ds])
    w = np.array([d.w for d in ds])
    k = np.arange(1, n + 1)
    np.testing.assert_allclose(v, np.minimum(k * a.dv * T, ACCEL.limits.v_max), rtol=1e-9)
    np.testing.assert_allclose(w, np.minimum(k * a.dw * T, ACCEL.limits.w_max), rtol=1e-9)
    ramp_v = math.ceil(ACCEL.limits.v_max / (a.dv * T))
    ramp_w = math.ceil(ACCEL.limits.w_max / (a.dw * T))
    assert v[ramp_v - 1] == ACCEL.limits.v_max and v[ramp_v - 2] < ACCEL.limits.v_max
    assert [d.sat_dv for d in ds] == [True] * (ramp_v - 1) + [False] * (n - ramp_v + 1)
    assert [d.sat_dw for d in ds] == [True] * (ramp_w - 1) + [False] * (n - ramp_w + 1)
    assert all(d.sat_v and d.sat_w and d.saturated for d in ds)  # the velocity limits too
    assert (s.sat_dv, s.sat_dw) == (ramp_v - 1, ramp_w - 1)
    assert s.applied == (ds[-1].v, ds[-1].w)


def test_without_accel_limits_the_decisions_are_todays():
    """accel None: every decision is the velocity-limited command or an instant zero, never
    flagged by the acceleration limit (the spec's safety layer)."""
    rng = np.random.default_rng(1)
    cmds = [None if rng.random() < 0.2 else tuple(rng.normal(0, 2, 2)) for _ in range(200)]
    _, ds = _lockstep(sup.init("a"), sup.SafetyParams(), cmds)
    for c, d in zip(cmds, ds, strict=True):
        want = (0.0, 0.0, False, False) if c is None else tuple(limit(*c, LimitParams()))
        assert (d.v, d.w, d.sat_v, d.sat_w) == want
        assert not (d.sat_dv or d.sat_dw)
        assert d.source == ("timeout" if c is None else "a")


def _at_speed(p):
    """Realtime: commands (1 m/s, -0.6 rad/s) answering ticks 0..49 until the base is at them."""
    s = sup.init("a")
    for k in range(50):
        s = sup.on_cmd(s, "a", 1.0, -0.6, k, since=k * T)
        s, d = sup.decide(s, p, now=k * T + 0.02, pose_seq=k, T=T)
    assert (d.v, d.w) == (1.0, -0.6)
    return s, 49 * T


@pytest.mark.parametrize("decel", [None, 0.8])
def test_deadman_ramps_to_zero_within_the_stated_bound(decel):
    """The last command's pose at t0; the deadman's first decision once it is older than
    cmd_timeout; then one decision a tick: each at most one deceleration step from the last,
    all reported as 'deadman', zero at the n-th, n = ⌈|v|/(dv_decel·T)⌉ (or ω's)."""
    p = sup.SafetyParams(accel=AccelParams(dv_decel=decel))
    s, t0 = _at_speed(p)
    dv, dw = p.accel.decel()
    n = max(math.ceil(1.0 / (dv * T)), math.ceil(0.6 / (dw * T)))
    s, d = sup.decide(s, p, now=t0 + p.cmd_timeout, T=T)
    assert d.source == "a"  # not stale yet
    prev, ds = (d.v, d.w), []
    for j in range(n + 5):
        s, d = sup.decide(s, p, now=t0 + p.cmd_timeout + 1e-3 + j * T, T=T)
        assert d.source == "deadman" and d.cmd_seq is None
        assert abs(d.v - prev[0]) <= dv * T * (1 + 1e-9)
        assert abs(d.w - prev[1]) <= dw * T * (1 + 1e-9)
        prev = (d.v, d.w)
        ds.append(d)
    stopped = [j for j, d in enumerate(ds) if (d.v, d.w) == (0.0, 0.0)]
    assert stopped and stopped[0] == n - 1, "at rest at the n-th deadman decision"
    assert stopped == list(range(n - 1, n + 5)), "and stays at rest"
    assert ds[0].events[0][0] == "deadman" and all(not d.events for d in ds[1:])
    assert all(d.sat_dv for d in ds[: math.ceil(1.0 / (dv * T)) - 1])
    assert s.deadman_events == 1


def test_nan_and_huge_commands_with_accel_limits():
    """A non-finite command never moves the robot (the last finite one ages into the
    deadman's ramp); huge valid ones are held to the velocity and acceleration limits."""
    p = ACCEL
    s, t0 = _at_speed(p)
    k0 = round(t0 / T) + 1
    prev = s.applied
    for j in range(60):
        k = k0 + j
        s = sup.on_cmd(s, "a", math.nan if j % 2 else math.inf, 0.0, k, since=k * T)
        s, d = sup.decide(s, p, now=k * T + 0.02, pose_seq=k, T=T)
        assert abs(d.v - prev[0]) <= p.accel.dv * T * (1 + 1e-9)
        prev = (d.v, d.w)
    assert (d.v, d.w, d.source) == (0.0, 0.0, "deadman")
    for j, (v, w) in enumerate([(1e308, -1e308), (-1e300, 5.0), (0.0, -50.0)] * 20):
        k = k0 + 60 + j
        s = sup.on_cmd(s, "a", v, w, k, since=k * T)
        s, d = sup.decide(s, p, now=k * T + 0.02, pose_seq=k, T=T)
        assert abs(d.v - prev[0]) <= p.accel.dv * T * (1 + 1e-9)
        assert abs(d.w - prev[1]) <= p.accel.dw * T * (1 + 1e-9)
        assert abs(d.v) <= p.limits.v_max and abs(d.w) <= p.limits.w_max
        prev = (d.v, d.w)


def test_ramp_through_zero_with_a_separate_deceleration():
    """Reversing: the base stops at the deceleration limit, then speeds up the other way at
    the acceleration limit in the time left of the tick."""
    up, down = 0.3, 0.6
    assert ramp_to(0.01, -1.0, up, down, T) == pytest.approx(-up * (T - 0.01 / down))
    assert ramp_to(-0.01, 1.0, up, down, T) == pytest.approx(up * (T - 0.01 / down))
    assert ramp_to(0.5, -1.0, up, down, T) == pytest.approx(0.5 - down * T)
    assert ramp_to(0.5, 1.0, up, down, T) == pytest.approx(0.5 + up * T)
    assert ramp_to(0.0, -1.0, up, down, T) == pytest.approx(-up * T)
    assert ramp_to(0.5, 0.49, up, down, T) == 0.49  # within a step: the command itself
    with pytest.raises(ValueError, match="safety.accel"):
        sup.decide(sup.init("a"), ACCEL, now=0.0)  # a ramp needs the period


def test_bridge_stop_step_ramps_with_accel_and_is_zero_without():
    s, _ = _at_speed(ACCEL)
    s2, v, w = sup.stop_step(s, ACCEL, T)
    assert (v, w) == pytest.approx((1.0 - ACCEL.accel.dv * T, -0.6 + ACCEL.accel.dw * T))
    assert s2.applied == (v, w)
    s3, v, w = sup.stop_step(s, sup.SafetyParams(), T)
    assert (v, w) == (0.0, 0.0) and s3.applied == (0.0, 0.0)


def test_simulate_with_accel_limits_holds_them_at_the_actuator():
    """In process (what the lockstep processes run): the applied command never changes by
    more than a step; the limit acts (and is flagged) at the start; accel off is the paper's
    run, flagged never."""
    base = RobotSpec(
        name="r1",
        controllers=(ControllerSpec("mit", "mit"),),
        start=replace(RobotSpec().start, offset_x=-0.5, offset_y=0.3),
    )
    on = replace(base, safety=ACCEL)
    off_res = simulate_robot(base, duration=10.0)
    res = simulate_robot(on, duration=10.0)
    assert res.accel == ACCEL.accel and off_res.accel is None
    dv = np.abs(np.diff(np.concatenate([[0.0], res.applied["v"]])))
    dw = np.abs(np.diff(np.concatenate([[0.0], res.applied["w"]])))
    assert dv.max() <= ACCEL.accel.dv * T * (1 + 1e-9)
    assert dw.max() <= ACCEL.accel.dw * T * (1 + 1e-9)
    assert res.applied["sat_dv"].any() and not off_res.applied["sat_dv"].any()
    assert not off_res.applied["sat_dw"].any()
    assert res.supervisor.sat_dv == int(res.applied["sat_dv"].sum())
    assert not np.array_equal(res.applied["v"], off_res.applied["v"])
