"""``zentrack certify``: the pure checks on hand-made command series, then the kit's verdicts on
the four built-in laws through real ``zentrack controller`` processes, and on a controller
script (tests/data/certify_controller.py) that misbehaves."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from zentrack.analysis import certify as ck
from zentrack.control.laws import RefIn
from zentrack.control.limits import LimitParams
from zentrack.deploy.tools import certify as cli
from zentrack.messages.wire import Keys, Pose, Reference, Twist, WireError, decode, encode

SCRIPT = Path(__file__).parent / "data" / "certify_controller.py"
PATHS = ("circle", "lemniscate", "lissajous")


def rec(run: str, cmds: list, latency: list[float] | None = None, **kw: Any) -> ck.RunRecord:
    """A hand-made run record of the circle path (``kw``: its counters, ``aborted``)."""
    r = ck.RunRecord("circle", run, f"circle_{run}", len(cmds), cmds=list(cmds))
    for name, value in kw.items():
        assert hasattr(r, name), name
        setattr(r, name, value)
    r.latency = [0.001] * r.answered if latency is None else latency
    return r


SERIES = [(0.1 * k, 0.5 - 0.05 * k) for k in range(10)]


# ---------------------------------------------------------------------------------------------
# pure: comparisons and checks
# ---------------------------------------------------------------------------------------------


def test_compare_identical_one_ulp_and_tolerance_edges() -> None:
    assert ck.compare(SERIES, list(SERIES), 0.0, 0.0).ok
    off = list(SERIES)
    off[3] = (math.nextafter(off[3][0], 1.0), off[3][1])
    c = ck.compare(SERIES, off, 0.0, 0.0)
    assert not c.ok and c.worst_tick == 3 and 0 < c.max_abs < 1e-15
    assert ck.compare(SERIES, off, 1e-6, 1e-9).ok
    # the edge: |Δ| ≤ atol + rtol·max(|a|, |b|)
    a = [(2.0, 0.0)]
    assert ck.compare(a, [(2.0 + 0.9e-6 * 2.0, 0.0)], 1e-6, 0.0).ok
    assert not ck.compare(a, [(2.0 + 1.1e-6 * 2.0, 0.0)], 1e-6, 0.0).ok
    assert ck.compare([(0.0, 0.0)], [(0.0, 0.9e-9)], 1e-6, 1e-9).ok
    assert not ck.compare([(0.0, 0.0)], [(0.0, 1.1e-9)], 1e-6, 1e-9).ok


def test_compare_missing_nan_and_inf() -> None:
    holes = [*SERIES[:4], None, *SERIES[5:]]
    c = ck.compare(SERIES, holes, 1e-6, 1e-9)
    assert not c.ok and c.missing == 1
    assert not ck.compare(SERIES, SERIES[:7], 1e-6, 1e-9).ok, "a shorter run is missing ticks"
    nan = [(0.1, math.nan)]
    assert ck.compare(nan, list(nan), 0.0, 0.0).ok, "the same NaN at the same tick is identical"
    assert not ck.compare(nan, [(0.1, 0.2)], 1.0, 1.0).ok
    assert not ck.compare([(math.inf, 0.0)], [(1e308, 0.0)], 1.0, 1.0).ok
    assert ck.compare([(math.inf, 0.0)], [(math.inf, 0.0)], 0.0, 0.0).ok


def test_determinism_check() -> None:
    base = rec("base", SERIES)
    assert ck.check_determinism("circle", base, rec("repeat", SERIES)).verdict == ck.PASS
    other = list(SERIES)
    other[9] = (other[9][0], other[9][1] + 1e-12)
    c = ck.check_determinism("circle", base, rec("repeat", other))
    assert c.verdict == ck.FAIL and "tick 9" in c.value


def test_latency_check_percentiles_bound_and_unanswered() -> None:
    lat = [0.001 * (i + 1) for i in range(100)]  # 1 … 100 ms
    assert ck.percentile(lat, 50) == pytest.approx(0.0505)
    assert ck.percentile(lat, 99) == pytest.approx(0.09901)
    runs = [rec("base", [(0.0, 0.0)] * 100, latency=lat)]
    c = ck.check_latency("circle", runs, bound=0.1)
    assert c.verdict == ck.PASS and c.data["max"] == pytest.approx(0.1)
    assert ck.check_latency("circle", runs, bound=0.09).verdict == ck.FAIL
    holes = [*[(0.0, 0.0)] * 99, None]
    assert ck.check_latency("circle", [rec("base", holes)], 1.0).verdict == ck.FAIL
    # the robustness run's unanswered ticks are the robustness check's, not latency's
    robust_holes = [runs[0], rec("robust", holes)]
    assert ck.check_latency("circle", robust_holes, 1.0).verdict == ck.PASS


def test_latency_fails_on_a_rare_stall_that_p99_hides() -> None:
    # 0.3 s on 2 of 287 ticks (0.7 %): under the 99th percentile, over the bound
    lat = [0.001] * 285 + [0.3, 0.3]
    runs = [rec("base", [(0.0, 0.0)] * 287, latency=lat)]
    c = ck.check_latency("circle", runs, bound=0.1)
    assert c.data["p99"] < 0.1, "the stall is under p99"
    assert c.verdict == ck.FAIL and c.data["over"] == 2
    assert "p99 1.00 ms (2 ticks > 100.00 ms)" in c.value


def test_latency_row_says_how_many_ticks_went_unanswered() -> None:
    holes = [(0.0, 0.0) if k % 10 else None for k in range(40)]
    runs = [rec("base", holes), rec("translate", holes), rec("robust", holes)]
    c = ck.check_latency("circle", runs, bound=1.0)
    assert c.verdict == ck.FAIL and c.value.endswith("; 8 ticks unanswered"), c.value
    assert c.data["unanswered_by_run"] == {"base": 4, "translate": 4}
    assert "8 ticks unanswered" in ck.render([c]), "in the table, not only in the JSON"


def test_verdict_line_counts_judged_rows_and_names_the_failures() -> None:
    records = {r: rec(r, SERIES) for r in ck.RUN_NAMES}
    good = ck.path_checks("circle", records, 0.1, LimitParams())
    assert ck.verdict_line(good) == "PASS: 7/7 judged checks passed; 1 informative"
    slow = {**records, "base": rec("base", SERIES, latency=[0.001] * 9 + [0.5])}
    moved = {**records, "translate": rec("translate", [(v + 1, w) for v, w in SERIES])}
    checks = [
        *ck.path_checks("circle", slow, 0.1, LimitParams()),
        *ck.path_checks("lemniscate", moved, 0.1, LimitParams()),
        *ck.path_checks("lissajous", moved, 0.1, LimitParams()),
    ]
    assert ck.verdict_line(checks) == (
        "FAIL: 18/21 judged checks passed — failed: latency (circle), "
        "translation (lemniscate, lissajous); 3 informative"
    )
    doc = ck.report(checks, [], exit=1)
    assert doc["summary"]["failed"] == {"latency": ["circle"], "translation": list(PATHS[1:])}


def test_rows_after_a_crash_are_not_judged() -> None:
    crash = ck.Crash(1, 3, 2, [ck.Sent("huge_seq", 3, "zentrack/circle_robust/pose")])
    robust = rec("robust", [*SERIES[:3], *[None] * 7], aborted="the controller exited (1)")
    robust.crash = crash
    records = {r: rec(r, SERIES) for r in ck.RUN_NAMES}
    records["robust"] = robust
    for run in ck.RUN_NAMES[3:]:  # translate … timeshift: the controller was gone
        records[run] = rec(run, [None] * 10, after_crash="the controller exited in robust")
    checks = ck.path_checks("circle", records, 0.1, LimitParams())
    verdicts = {c.check: c.verdict for c in checks}
    assert verdicts == {
        "determinism": ck.PASS,
        "latency": ck.NOT_JUDGED,  # the driven runs answered every tick in time
        "robustness": ck.FAIL,  # the crash's own row
        "limits": ck.NOT_JUDGED,
        **{name: ck.NOT_JUDGED for name, _ in ck.INVARIANCE},
    }
    assert ck.exit_status(checks) == 1
    assert ck.verdict_line(checks) == (
        "FAIL: 1/2 judged checks passed — failed: robustness (circle); "
        "6 not judged after the crash"
    )
    # a failure the driven runs show is still a failure
    records["base"] = rec("base", SERIES, nonfinite=1)
    checks = ck.path_checks("circle", records, 0.1, LimitParams())
    lim = next(c for c in checks if c.check == "limits")
    assert lim.verdict == ck.FAIL
    assert "huge_seq (tick 3, pose)" in ck.crash_report([robust])
    # a crash in the base run: its unanswered ticks fail latency, the comparisons not judged
    records = {r: rec(r, [None] * 10, after_crash="exited in base") for r in ck.RUN_NAMES}
    records["base"] = rec("base", [*SERIES[:4], *[None] * 6], aborted="the controller exited")
    verdicts = {c.check: c.verdict for c in ck.path_checks("circle", records, 0.1, LimitParams())}
    assert verdicts.pop("latency") == ck.FAIL
    assert set(verdicts.values()) == {ck.NOT_JUDGED}


def test_limits_check_nonfinite_fails_saturation_informs() -> None:
    lim = LimitParams(v_max=1.0, w_max=0.6)
    cmds = [(2.0, 0.0), (0.0, 1.0), (0.5, 0.1), (0.5, 0.1)]
    sat = ck.saturation(cmds, lim)
    assert (sat["any"], sat["v"], sat["w"]) == (0.5, 0.25, 0.25)
    base = rec("base", cmds)
    c = ck.check_limits("circle", base, [base], lim)
    assert c.verdict == ck.PASS and "50%" in c.value, "saturation never fails"
    bad = rec("translate", cmds, nonfinite=1)
    assert ck.check_limits("circle", base, [base, bad], lim).verdict == ck.FAIL
    invalid = rec("repeat", cmds, invalid=2)
    assert ck.check_limits("circle", base, [base, invalid], lim).verdict == ck.FAIL


def test_robustness_check() -> None:
    base = rec("base", SERIES)
    assert ck.check_robustness("circle", rec("robust", SERIES, bad_sent=20), base).verdict == "pass"
    for kw in ({"stray": 1}, {"duplicates": 1}, {"nonfinite": 1}, {"aborted": "exited"}):
        r = rec("robust", SERIES, **kw)
        assert ck.check_robustness("circle", r, base).verdict == ck.FAIL, kw
    holes = [*SERIES[:9], None]
    assert ck.check_robustness("circle", rec("robust", holes), base).verdict == ck.FAIL
    poisoned = [*SERIES[:5], (9.0, 9.0), *SERIES[6:]]
    c = ck.check_robustness("circle", rec("robust", poisoned), base)
    assert c.verdict == ck.FAIL and "differ from the clean run" in c.value


def test_path_checks_rotation33_informative_unless_strict() -> None:
    turned = [(v + 0.01, w) for v, w in SERIES]
    records = {r: rec(r, SERIES) for r in ck.RUN_NAMES}
    records["rotate33"] = rec("rotate33", turned)
    checks = ck.path_checks("circle", records, 0.1, LimitParams())
    verdicts = {c.check: c.verdict for c in checks}
    assert verdicts["rotation_33"] == ck.INFO
    assert {v for k, v in verdicts.items() if k != "rotation_33"} == {ck.PASS}
    assert ck.exit_status(checks) == 0
    strict = ck.path_checks("circle", records, 0.1, LimitParams(), strict_rotation=True)
    assert {c.check: c.verdict for c in strict}["rotation_33"] == ck.FAIL
    assert ck.exit_status(strict) == 1
    records["translate"] = rec("translate", turned)
    checks = ck.path_checks("circle", records, 0.1, LimitParams())
    assert [c.check for c in checks if c.verdict == ck.FAIL] == ["translation"]
    assert "translation" in ck.render(checks) and "FAIL" in ck.render(checks)
    doc = json.loads(ck.dumps(ck.report(checks, records.values(), exit=1)))
    assert doc["passed"] is False and len(doc["checks"]) == len(ck.CHECKS)


def test_transform() -> None:
    quarter = ck.Transform(phi=math.pi / 2)
    assert quarter.point(1.0, 0.0) == pytest.approx((0.0, 1.0))
    about = ck.Transform(phi=0.7, center=(2.0, -1.0))
    assert about.point(2.0, -1.0) == pytest.approx((2.0, -1.0)), "the centre stays"
    r = RefIn(t=3.0, x=1.0, y=0.0, vx=0.0, vy=1.0, theta=3.0, v=1.0, w=0.2)
    q = quarter.ref(r)
    assert (q.x, q.y, q.vx, q.vy) == pytest.approx((0.0, 1.0, -1.0, 0.0))
    assert q.theta == pytest.approx(3.0 + math.pi / 2 - 2 * math.pi), "wrapped"
    assert (q.v, q.w, q.t) == (1.0, 0.2, 3.0)
    shifted = ck.Transform(shift=(37.0, -21.0), dt=1000.0).ref(r)
    assert (shifted.x, shifted.y, shifted.t, shifted.theta) == (38.0, -21.0, 1003.0, 3.0)


def test_bad_inputs_are_all_malformed_for_the_strict_decoder() -> None:
    keys, intruder = Keys("circle_robust"), Keys("circle_intruder")
    seen = set()
    for k in range(3 * len(ck.BAD_KINDS)):
        pose = Pose(stamp=0.1 * k, seq=k, x=1.0, y=2.0, theta=0.3, v=0.0, w=0.0)
        ref = Reference(
            stamp=0.1 * k, seq=k, t=0.1 * k, x=1.0, y=2.0, vx=0.1, vy=0.2,
            theta=0.5, v=0.2, w=0.0, shape="circle", pose_seq=k,
        )  # fmt: skip
        bad = ck.bad_inputs(keys, intruder, k, pose, ref)
        assert bad == ck.bad_inputs(keys, intruder, k, pose, ref), "deterministic"
        for kind, key, payload in bad:
            seen.add(kind)
            cls = Pose if key.endswith("/pose") else Reference
            if key.startswith(intruder.base):
                assert kind == "wrong_robot"
                decode(cls, payload)  # valid, but for a robot nobody serves
                continue
            assert key in (keys.pose, keys.reference)
            with pytest.raises(WireError):
                decode(cls, payload)
    assert seen == set(ck.BAD_KINDS)


def test_classify_commands() -> None:
    good = encode(Twist(stamp=0.0, seq=0, v=0.5, w=-0.1, controller="c", pose_seq=7))
    assert cli.classify(good) == (7, 0.5, -0.1, True)
    nan = encode(Twist(stamp=0.0, seq=0, v=0.5, w=math.nan, controller="c", pose_seq=7))
    k, v, w, valid = cli.classify(nan)  # type: ignore[misc]
    assert (k, v, valid) == (7, 0.5, False) and math.isnan(w)
    assert cli.classify(b"\xc1garbage") is None
    import msgpack

    assert cli.classify(msgpack.packb({"pose_seq": "7", "v": 1.0, "w": 0.0})) is None


def test_plan_commands_and_placeholders() -> None:
    robots = ["circle_base", "circle_repeat"]
    ((argv, served),) = cli.plan_commands(["ctl", "--law", "mit"], "tcp/x:1", "zt", robots)
    assert argv == [
        "ctl", "--law", "mit", "--connect", "tcp/x:1", "--robot", "circle_base,circle_repeat",
        "--prefix", "zt", "--timing", "lockstep",
    ]  # fmt: skip
    assert served == robots
    each = cli.plan_commands(["sh", "-c", "bin -e {endpoint} -r {robot}"], "tcp/x:1", "zt", robots)
    assert [a for a, _ in each] == [
        ["sh", "-c", "bin -e tcp/x:1 -r circle_base"],
        ["sh", "-c", "bin -e tcp/x:1 -r circle_repeat"],
    ]
    one = cli.plan_commands(["bin", "{robots}", "{prefix}", "{other}"], "e", "zt", robots)
    assert one == [(["bin", "circle_base,circle_repeat", "zt", "{other}"], robots)]
    for bad in (["--paths", "circle"], ["--paths", "square", "--", "x"], ["--", "{robot}{robots}"]):
        with pytest.raises(SystemExit) as e:
            cli.parse(bad)
        assert e.value.code == 2
    with pytest.raises(SystemExit) as e:  # the help without a command: exit 0, not a usage error
        cli.parse(["--help"])
    assert e.value.code == 0


# ---------------------------------------------------------------------------------------------
# integration: real processes over Zenoh on loopback
# ---------------------------------------------------------------------------------------------


def certify(procs, tmp_path: Path, rt, *args: str, cmd: list[str]) -> tuple[int, dict, str]:
    out = tmp_path / "report.json"
    # latency is measured and reported, but a CI machine's pauses must not decide a test:
    # the bound is the tick timeout here (a tick without an answer still fails it)
    # 4 s of robot time (41 ticks; the CLI's default is 10 s): the printed law leaves the
    # translated run's commands at tick 2 already, and every bad-input kind is sent ≥ 9 times
    argv = rt.zentrack_argv(
        "certify", "--out", str(out), "--latency-bound", "2", "--duration", "4", *args, "--"
    )
    child = procs.start([*argv, *cmd])
    rc = child.wait(timeout=120)
    doc = json.loads(out.read_text()) if out.exists() else {}
    return rc, doc, child.text


def verdicts(doc: dict) -> dict[tuple[str, str], str]:
    return {(c["path"], c["check"]): c["verdict"] for c in doc["checks"]}


@pytest.mark.integration
@pytest.mark.parametrize("law", ["fixed", "mit", "fl", "paper"])
def test_builtin_laws(procs, tmp_path: Path, rt, law: str) -> None:
    rc, doc, text = certify(procs, tmp_path, rt, cmd=rt.zentrack_argv("controller", "--law", law))
    v = verdicts(doc)
    assert set(v) == {(p, c) for p in PATHS for c in ck.CHECKS}, text
    failed = {k for k, x in v.items() if x == ck.FAIL}
    if law == "paper":  # the printed rule adapts on absolute positions
        assert failed == {(p, "translation") for p in PATHS}, text
        assert rc == 1
    else:
        assert failed == set(), text
        assert rc == 0
    assert {x for (p, c), x in v.items() if c == "rotation_33"} == {ck.INFO}
    assert [p["robots"] for p in doc["processes"]] == [21], "{robots}: one process serves all"
    assert all(r["answered"] == r["ticks"] == 41 for r in doc["runs"]), text
    assert ("PASS" if rc == 0 else "FAIL") + ": " in text


@pytest.mark.integration
@pytest.mark.parametrize(("mode", "fails"), [("nonfinite", "limits"), ("crash", "robustness")])
def test_misbehaving_controller(procs, tmp_path: Path, rt, mode: str, fails: str) -> None:
    cmd = [sys.executable, str(SCRIPT), "--connect", "{endpoint}", "--robot", "{robot}"]
    rc, doc, text = certify(
        procs, tmp_path, rt, "--paths", "circle", cmd=[*cmd, "--misbehave", mode]
    )
    v = verdicts(doc)
    assert rc == 1, text
    assert v["circle", fails] == ck.FAIL, text
    # the rest of what it does conforms: deterministic, invariant (linear: even under 33°)
    for check in ("determinism", "translation", "rotation_90", "time_shift"):
        assert v["circle", check] == ck.PASS, (check, text)
    rot33 = next(c for c in doc["checks"] if c["check"] == "rotation_33")
    assert rot33["verdict"] == ck.INFO and rot33["data"]["ok"], text
    assert len(doc["processes"]) == len(ck.RUNS), "{robot}: one process per run"


def script(mode: str, robot: str = "{robot}") -> list[str]:
    return [sys.executable, str(SCRIPT), "--connect", "{endpoint}", "--robot", robot,
            "--misbehave", mode]  # fmt: skip


def row(text: str, path: str, check: str) -> str:
    """The table row of one path × check."""
    return next(ln for ln in text.splitlines() if ln.split()[:2] == [path, check])


@pytest.mark.integration
def test_a_rare_stall_fails_latency(procs, tmp_path: Path, rt) -> None:
    # 0.3 s on 2 of 287 ticks: p99 stays that of the others, the stalls are over the bound
    rc, doc, text = certify(
        procs, tmp_path, rt, "--paths", "circle", "--latency-bound", "0.25", cmd=script("stall")
    )
    lat = next(c for c in doc["checks"] if c["check"] == "latency")
    assert rc == 1 and lat["verdict"] == ck.FAIL, text
    assert lat["data"]["over"] >= 2, text
    assert f"({lat['data']['over']} ticks > 250.00 ms)" in row(text, "circle", "latency"), text
    assert "— failed: latency (circle)" in text.splitlines()[-1], text


@pytest.mark.integration
def test_unanswered_ticks_are_named_in_the_latency_row(procs, tmp_path: Path, rt) -> None:
    # no answer to tick 7 of each run (a short tick timeout: 7 of them, 6 in clean runs)
    rc, doc, text = certify(
        procs, tmp_path, rt, "--paths", "circle", "--tick-timeout", "0.3", cmd=script("deaf")
    )
    lat = next(c for c in doc["checks"] if c["check"] == "latency")
    n = lat["data"]["unanswered"]
    assert rc == 1 and lat["verdict"] == ck.FAIL and n >= 6, text
    assert row(text, "circle", "latency").endswith(f"; {n} ticks unanswered"), text


@pytest.mark.integration
def test_a_crash_in_one_process_names_its_input_and_skips_the_rest(
    procs, tmp_path: Path, rt
) -> None:
    # one process for every run ({robots}), no --log: it dies on the first Pose whose seq is
    # beyond int64 — sent at tick 3 of circle's robust run, its third
    cmd = script("overflow", robot="{robots}")
    rc, doc, text = certify(procs, tmp_path, rt, "--paths", "circle,lemniscate", cmd=cmd)
    assert rc == 1, text
    v = verdicts(doc)
    assert v["circle", "determinism"] == ck.PASS, text
    assert v["circle", "robustness"] == ck.FAIL, text
    judged = {("circle", "determinism"), ("circle", "robustness")}
    assert {x for k, x in v.items() if k not in judged} == {"not judged"}, text
    assert "after the crash" in row(text, "lemniscate", "translation"), text
    crash_line = next(ln for ln in text.splitlines() if ln.startswith("crash in circle/robust"))
    assert "at tick 3" in crash_line and "huge_seq (tick 3, pose)" in crash_line, text
    assert "| struct.error" in text, "the traceback's last line, without --log"
    (robust,) = [r for r in doc["runs"] if r["crash"]]
    assert robust["crash"]["tick"] == 3 and robust["crash"]["last_answered"] == 2
    assert any("struct.error" in ln for ln in robust["crash"]["stderr"])
    assert text.splitlines()[-1] == (
        "FAIL: 1/2 judged checks passed — failed: robustness (circle); "
        "14 not judged after the crash"
    ), text


@pytest.mark.integration
def test_a_command_that_never_becomes_alive_is_a_harness_error(procs, tmp_path: Path, rt) -> None:
    rc, doc, text = certify(
        procs, tmp_path, rt, "--paths", "circle", cmd=[sys.executable, "-c", "print('bye')"]
    )
    assert rc == 2 and doc == {}, text
    assert "exited with 0 before its liveliness token" in text and "bye" in text
