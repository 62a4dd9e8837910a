"""``gainadapt``: eq. (6) divided by actuator gains identified online (docs/control.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zentrack.control.config import ConfigError
from zentrack.control.laws import (
    GainAdaptParams,
    PoseIn,
    RefIn,
    gainadapt_init,
    gainadapt_step,
    get_law,
    laws,
    make_params,
)
from zentrack.control.plant import PlantParams
from zentrack.control.simulate import (
    ControllerSpec,
    RobotSpec,
    law_params,
    simulate_robot,
    translated,
)
from zentrack.control.trajectories import default_trajectory
from zentrack.deploy.experiments.simulate_cmd import result_metrics

K = {"kx": 2.0, "ky": 2.0}


def robot(shape: str, plant: PlantParams, **params: float) -> RobotSpec:
    return RobotSpec(
        name="r",
        trajectory=default_trajectory(shape),
        plant=plant,
        controllers=(ControllerSpec("c", "gainadapt", {**K, **params}),),
    )


def replay(spec: RobotSpec, res) -> list:
    """The law's states, replayed from the run's recorded poses and references."""
    p = law_params(spec, spec.controllers[0], 0.1)
    s = gainadapt_init(p)
    states = []
    for k in range(len(res.t)):
        pose = PoseIn(*(res.pose[f][k] for f in ("x", "y", "theta", "v", "w")))
        ref = RefIn(*(res.ref[f][k] for f in ("t", "x", "y", "vx", "vy", "theta", "v", "w")))
        _, s = gainadapt_step(p, s, pose, ref)
        states.append(s)
    return states


def test_registered_and_typed():
    assert laws()["gainadapt"] is get_law("gainadapt")
    assert make_params("gainadapt", {"mu": 0.5}).mu == 0.5
    with pytest.raises(ConfigError, match="gainadapt.mu"):
        make_params("gainadapt", {"mu": 2.0})  # the Lyapunov decrease needs μ < 2
    with pytest.raises(ConfigError, match="gainadapt.g_min"):
        make_params("gainadapt", {"g_min": 0.0})
    with pytest.raises(ConfigError, match="g_min/g_max"):
        make_params("gainadapt", {"g_min": 2.0, "g_max": 1.0})
    with pytest.raises(ConfigError, match="gv0"):
        make_params("gainadapt", {"gv0": 5.0})


@pytest.mark.parametrize("gain_v, gain_w, delay", [(1.5, 1.5, 0), (0.7, 1.3, 0), (0.8, 0.8, 2)])
def test_estimate_converges_on_a_constant_gain_plant(gain_v, gain_w, delay):
    """Kinematic plant, no noise: the measured motion is y = g·φ exactly (exact arc, same
    filter on both sides), so each update multiplies the estimation error by
    1 − μφ²/(δ + φ²) (docs/control.md): the final error is the product of these factors over
    the run, which the test computes from the replayed filtered regressor."""
    plant = PlantParams(gain_v=gain_v, gain_w=gain_w, delay_ticks=delay)
    spec = robot("circle", plant, delay_ticks=delay)
    res = simulate_robot(spec)
    p = law_params(spec, spec.controllers[0], 0.1)
    states = replay(spec, res)
    assert states[-1].gv == res.final_states["c"].gv  # the replay is the run
    bound_v, bound_w = abs(p.gv0 - gain_v), abs(p.gw0 - gain_w)
    for s in states:
        if s.filt is not None and s.updates:
            pv, pw = s.filt[2], s.filt[3]
            bound_v *= 1.0 - p.mu * pv * pv / (p.delta_v + pv * pv)
            bound_w *= 1.0 - p.mu * pw * pw / (p.delta_w + pw * pw)
    fin = res.final_states["c"]
    assert abs(fin.gv - gain_v) <= bound_v * (1 + 1e-6) + 1e-9
    assert abs(fin.gw - gain_w) <= bound_w * (1 + 1e-6) + 1e-9
    # and that derived tolerance is tight: the run identifies both gains to 1e-3
    assert bound_v < 1e-3 and bound_w < 1e-3
    assert fin.projected == 0 and fin.skipped == 0


@pytest.mark.parametrize("gain", [1.0, 1.5])
def test_drop_outs_do_not_bias_the_estimate(gain):
    """A tick without a pose does not call the law, so the next call's previous pose is two
    ticks old: that pair is not one tick's motion and must not be regressed on (it read
    ĝ ≈ 1.1 at g = 1 with dropout 0.1).  Kinematic plant, no noise: the estimate is as exact
    as without drop-outs (1e-3, the tolerance of the constant-gain test above)."""
    spec = robot("circle", PlantParams(gain_v=gain, gain_w=gain, dropout=0.1))
    res = simulate_robot(spec)
    fin = res.final_states["c"]
    gv, gw = res.extra["c"]["gv"], res.extra["c"]["gw"]
    n = len(gv) // 2  # the second half: converged (the run without drop-outs: to 1e-3)
    # (NaN on the drop-out ticks: the law was not called)
    assert np.nanmax(np.abs(gv[n:] - gain)) < 1e-3 and np.nanmax(np.abs(gw[n:] - gain)) < 1e-3
    assert fin.skipped > 0  # there were drop-outs, and the law skipped those gaps


def test_nominal_plant_equals_the_fixed_law():
    spec = robot("lemniscate", PlantParams())
    fixed = RobotSpec(
        name="r",
        trajectory=spec.trajectory,
        controllers=(ControllerSpec("c", "fixed", K),),
    )
    a, b = simulate_robot(spec), simulate_robot(fixed)
    assert np.max(np.abs(a.extra["c"]["gv"] - 1.0)) < 1e-9
    assert np.max(np.abs(a.extra["c"]["gw"] - 1.0)) < 1e-9
    for f in ("v", "w"):
        assert np.max(np.abs(a.cmd["c"][f] - b.cmd["c"][f])) < 1e-9
    ma, mb = result_metrics(a), result_metrics(b)
    assert ma["iae"] == pytest.approx(mb["iae"], abs=1e-9)


def test_projection_is_respected():
    # true gains 6 and 0.1 lie outside [g_min, g_max] = [0.25, 4]: the estimates stop at the ends
    res = simulate_robot(robot("circle", PlantParams(gain_v=6.0, gain_w=0.1)))
    p = GainAdaptParams()
    gv, gw = res.extra["c"]["gv"], res.extra["c"]["gw"]
    assert np.all((gv >= p.g_min) & (gv <= p.g_max)) and np.all((gw >= p.g_min) & (gw <= p.g_max))
    assert gv[-1] == p.g_max and gw[-1] == p.g_min
    assert res.final_states["c"].projected > 0


def test_finite_under_nan_and_huge_inputs():
    p = GainAdaptParams()
    s = gainadapt_init(p)
    ref = RefIn(0.0, 1.0, 0.0, 0.0, 0.25, math.pi / 2, 0.25, 0.25)
    bad = [
        PoseIn(0.0, 0.0, 0.0),
        PoseIn(math.nan, 0.0, 0.0),
        PoseIn(0.01, 0.0, 0.0),
        PoseIn(1e300, -1e300, 1e300),
        PoseIn(-1e300, 1e300, -1e300),
        PoseIn(math.inf, 0.0, math.nan),
        PoseIn(0.02, 0.0, 0.01),
        PoseIn(0.03, 0.0, 0.02),
    ]
    refs = [ref, ref._replace(vx=math.nan), ref._replace(x=1e300, vy=1e300), ref]
    for i, pose in enumerate(bad * 3):
        _, s = gainadapt_step(p, s, pose, refs[i % len(refs)]._replace(t=i * p.T))
        assert math.isfinite(s.gv) and math.isfinite(s.gw)
        assert p.g_min <= s.gv <= p.g_max and p.g_min <= s.gw <= p.g_max
        assert all(math.isfinite(z) for z in s.past[-1])  # the regressor: limited, finite
        if s.filt is not None:
            assert all(math.isfinite(z) for z in s.filt)
    assert s.skipped > 0


def test_translation_invariant():
    spec = robot("lissajous", PlantParams(model="dynamic", gain_v=1.3, gain_w=0.75))
    a, b = simulate_robot(spec), simulate_robot(translated(spec, 100.0, -50.0))
    ma, mb = result_metrics(a), result_metrics(b)
    for key, va in ma.items():
        if isinstance(va, float):
            assert va == pytest.approx(mb[key], rel=1e-9, abs=1e-9), key
    for f in ("gv", "gw"):
        assert np.max(np.abs(a.extra["c"][f] - b.extra["c"][f])) < 1e-9
    # the run did adapt (the test is not on a law that stays put)
    assert abs(a.final_states["c"].gv - 1.0) > 0.1
