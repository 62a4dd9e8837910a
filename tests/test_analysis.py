"""Offline analysis: a log of an in-process run, written through the logger's own writer,
gives exactly the metrics of ``zentrack simulate``; figures, report, compare, export."""

from __future__ import annotations

import io
import json
import math
import random
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import msgpack
import msgspec
import numpy as np
import pytest
from mcap.reader import make_reader

from zentrack.analysis.align import align_seq, align_stamp, to_result
from zentrack.analysis.compare import compare_rows
from zentrack.analysis.export import export_json
from zentrack.analysis.log import Channel, read_log
from zentrack.analysis.mcapread import decode_many, present_counts
from zentrack.analysis.metrics import EXTRA_METRIC_NAMES, METRIC_NAMES, extra_metrics
from zentrack.analysis.pieces import NotOneRun, Piece, folder_files, missing_pieces, order_pieces
from zentrack.analysis.report import analyze_run, jsonable, render_report
from zentrack.analysis.simlog import sim_messages
from zentrack.config.scenario import load_scenario, scenario_to_dict
from zentrack.deploy.experiments.simulate_cmd import result_metrics, simulate_scenario
from zentrack.messages.logfile import McapLog, Split
from zentrack.messages.wire import (
    LOG_METADATA_RUN,
    MESSAGE_TYPES,
    Applied,
    ControllerState,
    Event,
    Keys,
    Message,
    Pose,
    Reference,
    Select,
    Twist,
    WireError,
    decode,
    decode_key,
    encode,
    json_schema,
)

REPO = Path(__file__).resolve().parent.parent
ZENTRACK = str(Path(sys.executable).with_name("zentrack"))
TOL = 1e-9


def sim_log(path: Path, scenario: str | dict, overrides: tuple[str, ...] = ()) -> list:
    """Run a scenario in process and write its log as the logger would (McapLog, with the
    launcher's metadata layout); returns the SimResults."""
    sc = load_scenario(scenario if isinstance(scenario, dict) else REPO / scenario, overrides)
    results = simulate_scenario(sc)
    meta = {"scenario": json.dumps({"scenario": scenario_to_dict(sc)})}
    log = McapLog(str(path), prefix=sc.prefix, metadata=meta, chunk_size=64 * 1024)
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    for res in results:
        for ns, key, msg in sim_messages(res, sc.prefix, laws):
            assert log.write(ns, key, encode(msg))
    log.close()
    return results


def assert_rows_equal(expected: list[dict], got: list[dict]) -> None:
    assert [r["robot"] for r in got] == [r["robot"] for r in expected]
    for e, g in zip(expected, got, strict=True):
        assert g["controller"] == e["controller"] and g["trajectory"] == e["trajectory"]
        for k in METRIC_NAMES:
            assert abs(g[k] - e[k]) <= TOL * max(1.0, abs(e[k])), (e["robot"], k, e[k], g[k])


@pytest.mark.parametrize(
    "scenario, overrides",
    [
        ("deploy/paper_circle.toml", ()),
        ("deploy/mit_lemniscate.toml", ()),
        ("deploy/paper_lissajous.toml", ()),
        ("deploy/hotswap.toml", ("timing=lockstep",)),
        # pose drop-outs and a dynamic plant: ticks without messages, noisy poses
        ("deploy/paper_circle.toml", ("defaults.plant.dropout=0.1", "seed=3")),
        ("deploy/mit_circle.toml", ("defaults.plant.model=dynamic",)),
        # acceleration limits (a Pioneer's), with drop-outs: their flags read back from the log
        ("deploy/hotswap.toml", ("timing=lockstep", "defaults.safety.accel={}")),
        ("deploy/paper_circle.toml", ("defaults.safety.accel={}", "defaults.plant.dropout=0.1")),
    ],
)
def test_log_metrics_equal_simulate(tmp_path: Path, scenario: str, overrides: tuple) -> None:
    results = sim_log(tmp_path / "run.mcap", scenario, overrides)
    rows = analyze_run(tmp_path / "run.mcap", None)
    assert_rows_equal([result_metrics(r) for r in results], rows)
    # the extra metrics too: arrays rebuilt from the log equal the in-process ones
    log = read_log(tmp_path / "run.mcap")
    for res, row in zip(results, rows, strict=True):
        ext = extra_metrics(res)
        for k in EXTRA_METRIC_NAMES:
            if k == "late":
                continue
            a, b = ext[k], row[k]
            assert (np.isnan(a) and np.isnan(b)) or abs(a - b) <= TOL * max(1.0, abs(a)), k
        back = to_result(log, res.robot)
        n = len(back.t)  # the log's ticks end with the last pose (no trailing drop-outs)
        assert n <= len(res.t) and np.isfinite(res.pose["x"][n:]).sum() == 0
        np.testing.assert_array_equal(back.t, res.t[:n])
        ok = np.isfinite(res.pose["x"][:n])
        np.testing.assert_array_equal(np.isfinite(back.pose["x"]), ok)
        np.testing.assert_array_equal(back.ref["x"][ok], res.ref["x"][:n][ok])
        np.testing.assert_array_equal(back.applied["v"], res.applied["v"][:n])
        for flag in ("sat_v", "sat_w", "sat_dv", "sat_dw"):
            np.testing.assert_array_equal(back.applied[flag], res.applied[flag][:n])
        assert back.accel == res.accel
        for c in res.cmd:
            np.testing.assert_array_equal(back.cmd[c]["kx"], res.cmd[c]["kx"][:n])
        assert back.selected == res.selected[:n]
        # the sim numbers poses by tick, so drop-outs between poses read as pose seq gaps
        idx = np.nonzero(ok)[0]
        assert row["seq_gaps"] == (idx[-1] - idx[0] + 1) - len(idx)
        assert row["rejected"] == 0 and row["late"] == 0
        assert math.isnan(row["logger_dropped"])  # written without the logger: no record


def test_hotswap_switches_counted(tmp_path: Path) -> None:
    sim_log(tmp_path / "run.mcap", "deploy/hotswap.toml", ("timing=lockstep",))
    (row,) = analyze_run(tmp_path / "run.mcap", None)
    assert row["controller"] == "fixed>mit>fl"
    assert row["switches"] == 2


def test_cli_json_matches_simulate_json(tmp_path: Path) -> None:
    sim_log(tmp_path / "run.mcap", "deploy/paper_circle.toml")
    a = subprocess.run(
        [ZENTRACK, "simulate", str(REPO / "deploy/paper_circle.toml"), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    b = subprocess.run(
        [ZENTRACK, "analyze", str(tmp_path / "run.mcap"), "--json", "--no-figures"],
        capture_output=True,
        text=True,
        check=True,
    )
    sim_rows, log_rows = json.loads(a.stdout), json.loads(b.stdout)
    assert set(sim_rows[0]) <= set(log_rows[0])  # same names (analyze has more columns)
    assert_rows_equal(sim_rows, log_rows)


def _colours(png: Path) -> int:
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    rgb = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    return len(np.unique(rgb, axis=0))


def test_figures_and_report(tmp_path: Path) -> None:
    sim_log(tmp_path / "run.mcap", "deploy/paper_circle.toml")
    out = tmp_path / "analysis"
    rows = analyze_run(tmp_path / "run.mcap", out)
    assert len(rows) == 3
    import matplotlib.image as mpimg

    for kind in ("paths", "errors", "velocities", "gains"):
        png = out / f"circle_{kind}.png"
        assert png.stat().st_size > 20_000, png
        h, w = mpimg.imread(png).shape[:2]
        assert h >= 500 and w >= 500
        # curves were drawn: the three controllers' colours (and more, anti-aliased)
        assert _colours(png) > 50, png
        img = (mpimg.imread(png)[..., :3] * 255).astype(int)
        for hexc in ("#0072B2", "#D55E00", "#CC79A7"):  # fixed, paper, fl (style.LAW_COLORS)
            rgb = np.array([int(hexc[i : i + 2], 16) for i in (1, 3, 5)])
            assert (np.abs(img - rgb).sum(axis=-1) < 10).sum() > 100, (png, hexc)
    report = (out / "report.md").read_text()
    for kind in ("paths", "errors", "velocities", "gains"):
        assert f"(circle_{kind}.png)" in report
    assert "| fixed |" in report and "iae" in report
    assert json.loads((out / "metrics.json").read_text())[0]["robot"] == "fixed"


def test_acceleration_limits_in_metrics_and_figures(tmp_path: Path) -> None:
    """With ``safety.accel``: the extra columns count the ticks the limits acted (0 without),
    the velocities figure marks them, an acceleration figure shows Δv/T within the band."""
    sim_log(tmp_path / "off.mcap", "deploy/paper_circle.toml")
    results = sim_log(
        tmp_path / "on.mcap", "deploy/paper_circle.toml", ("defaults.safety.accel={}",)
    )
    off = analyze_run(tmp_path / "off.mcap", tmp_path / "off")
    on = analyze_run(tmp_path / "on.mcap", tmp_path / "on")
    assert all(r["sat_dv"] == r["sat_dw"] == 0 for r in off)
    for res, row in zip(results, on, strict=True):
        assert row["sat_dv"] == int(res.applied["sat_dv"].sum()) == res.supervisor.sat_dv
        assert row["sat_dw"] == int(res.applied["sat_dw"].sum()) == res.supervisor.sat_dw
        assert row["saturated"] >= max(row["sat_dv"], row["sat_dw"])
    assert sum(r["sat_dv"] + r["sat_dw"] for r in on) > 0
    assert not (tmp_path / "off" / "circle_accel.png").exists()
    png = tmp_path / "on" / "circle_accel.png"
    assert png.stat().st_size > 20_000 and _colours(png) > 50
    assert "(circle_accel.png)" in (tmp_path / "on" / "report.md").read_text()
    from zentrack.analysis.figures import (
        accel_series,
        mark_accel,
        plot_accel,
        plot_pair,
        write_figures,
    )

    log = read_log(tmp_path / "on.mcap")
    back = [to_result(log, r.robot) for r in results]
    fig = plot_accel(back, [r.robot for r in back], "t")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "acceleration limits" in labels
    # the velocities figure: one dot per limited tick, on the axis of the channel limited
    series = [("v", lambda r: r.applied["v"]), ("w", lambda r: r.applied["w"])]
    vel = plot_pair(back, [r.robot for r in back], series, ("v", "w"), "t")
    before = [len(ax.lines) for ax in vel.axes]
    mark_accel(vel, back)
    dots = [
        sum(len(ln.get_xdata()) for ln in ax.lines[b:] if ln.get_marker() == ".")
        for ax, b in zip(vel.axes, before, strict=True)
    ]
    assert dots == [sum(r["sat_dv"] for r in on), sum(r["sat_dw"] for r in on)]
    acc = results[0].accel
    for r in back:
        assert np.nanmax(np.abs(accel_series(r, "v"))) <= acc.dv * (1 + 1e-6)
        assert np.nanmax(np.abs(accel_series(r, "w"))) <= acc.dw * (1 + 1e-6)
    paths = write_figures(back, tmp_path / "again")
    assert (tmp_path / "again" / "circle_accel.png") in paths


def test_logger_drops_are_reported_apart_from_seq_gaps(tmp_path: Path) -> None:
    """Robot ``fixed``: 3 poses the logger received and dropped (its queue full: not written,
    counted in its record, as components/logger.py passes them to McapLog.close); robot
    ``paper``: 2 references lost on the way (not written, not counted).  Both are seq gaps;
    only the first are the logger's drops."""
    sc = load_scenario(REPO / "deploy/paper_circle.toml")
    meta = {"scenario": json.dumps({"scenario": scenario_to_dict(sc)})}
    path = tmp_path / "drops.mcap"
    log = McapLog(str(path), prefix=sc.prefix, metadata=meta)
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    fixed, paper = Keys("fixed", sc.prefix), Keys("paper", sc.prefix)
    gone = {(fixed.pose, 5), (fixed.pose, 6), (fixed.pose, 9)}
    gone |= {(paper.reference, 7), (paper.reference, 8)}
    for res in simulate_scenario(sc):
        for ns, key, msg in sim_messages(res, sc.prefix, laws):
            if (key, msg.seq) not in gone:
                assert log.write(ns, key, encode(msg))
    log.close({"dropped": 3, "dropped_per_key": {fixed.pose: 3}})
    rows = {r["robot"]: r for r in analyze_run(path, None)}
    assert (rows["fixed"]["seq_gaps"], rows["fixed"]["logger_dropped"]) == (3, 3)
    assert (rows["paper"]["seq_gaps"], rows["paper"]["logger_dropped"]) == (2, 0)
    assert all("lost" not in r for r in rows.values())
    report = render_report(read_log(path), list(rows.values()), [], tmp_path)
    assert "| channel | messages | seq gaps | logger dropped | rejected |" in report
    assert any(
        line.startswith(f"| `{fixed.pose}` |") and line.endswith("| 3 | 3 | 0 |")
        for line in report.splitlines()
    )
    assert any(
        line.startswith(f"| `{paper.reference}` |") and line.endswith("| 2 | 0 | 0 |")
        for line in report.splitlines()
    )
    table = compare_rows([path, path])
    got = {(r["robot"], r["metric"]): r["drops"] for r in table}
    assert got["fixed", "seq_gaps"] == 3 and got["fixed", "logger_dropped"] == 3


def test_compare(tmp_path: Path) -> None:
    sim_log(tmp_path / "a.mcap", "deploy/paper_circle.toml")
    sim_log(
        tmp_path / "b.mcap",
        "deploy/paper_circle.toml",
        ("robots.fixed.controllers.0.params.kx=1.0",),
    )
    table = compare_rows([tmp_path / "a.mcap", tmp_path / "b.mcap"])
    fixed = next(r for r in table if r["robot"] == "fixed" and r["metric"] == "iae")
    assert fixed["b"] < fixed["a"] and fixed["b - a"] == pytest.approx(fixed["b"] - fixed["a"])
    paper = next(r for r in table if r["robot"] == "paper" and r["metric"] == "iae")
    assert paper["b - a"] == 0.0
    out = tmp_path / "cmp"
    r = subprocess.run(
        [ZENTRACK, "compare", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "fixed" in r.stdout and "b - a" in r.stdout
    # the figures: ρ(t) and the paths of both runs, a legend entry per run and controller
    for kind in ("rho", "paths"):
        png, svg = out / f"compare_{kind}.png", out / f"compare_{kind}.svg"
        assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 10000
        root = ET.parse(svg).getroot()
        text = ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("text")]
        assert {"robot fixed", "robot paper", "robot fl"} <= set(text), text
        labels = {"a: fixed k = 0.1", "b: fixed kx = 1, ky = 0.1", "a: MIT rule, printed"}
        assert labels | {"b: MIT rule, printed", "a: FL ζ = 0.7, b = 10"} <= set(text), text
        if kind == "paths":  # the reference on every robot's axis, drawn after its paths
            assert text.count("reference") == 3
            ids = [str(e.get("id")) for e in root.iter() if e.get("id")]
            starts = [i for i, x in enumerate(ids) if x.startswith("axes_")]
            for a, b in zip(starts, [*starts[1:], len(ids)], strict=True):
                drawn = [x for x in ids[a:b] if x.startswith(("line2d_", "reference", "legend_"))]
                drawn = drawn[: next(i for i, x in enumerate(drawn) if x.startswith("legend_"))]
                assert drawn[-1] == "reference" and drawn.count("reference") == 1, drawn
    assert f"figures: {out / 'compare_rho.png'}" in r.stdout


@pytest.mark.parametrize("flag", ["--out", "--json"])  # --json OUT: the old spelling, deprecated
def test_export_json_decodes(tmp_path: Path, flag: str) -> None:
    sim_log(tmp_path / "run.mcap", "deploy/paper_circle.toml")
    out = tmp_path / "run.json.mcap"
    r = subprocess.run(
        [ZENTRACK, "export", str(tmp_path / "run.mcap"), flag, str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    deprecated = "zentrack export: --json PATH is deprecated: give --out PATH\n"
    assert r.stderr == (deprecated if flag == "--json" else ""), r.stderr
    src = read_log(tmp_path / "run.mcap")
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        for sc in summary.schemas.values():
            assert sc.encoding == "jsonschema"
            kind = sc.name.split(".", 1)[1]
            assert json.loads(sc.data) == json_schema(MESSAGE_TYPES[kind])
        n = 0
        for schema, _channel, msg in reader.iter_messages(log_time_order=False):
            doc = json.loads(msg.data)
            _validate(doc, json.loads(schema.data))
            n += 1
        assert n == sum(len(c) for c in src.channels.values())
        meta = {m.name for m in reader.iter_metadata()}
        assert LOG_METADATA_RUN in meta
    # the decoder-factory path of the mcap library, as a reader would plug JSON in
    from mcap.decoder import DecoderFactory

    class JsonDecoder(DecoderFactory):
        def decoder_for(self, message_encoding, schema):
            return json.loads if message_encoding == "json" else None

    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoder()])
        first = next(iter(reader.iter_decoded_messages(topics=["zentrack/fixed/pose"])))
        assert first.decoded_message["seq"] == 0 and "theta" in first.decoded_message


def _validate(doc: dict, schema: dict) -> None:
    """The JSON Schema subset zentrack uses: required fields and primitive types."""
    types = {
        "number": (int, float),
        "integer": (int,),
        "string": (str,),
        "boolean": (bool,),
        "object": (dict,),
    }
    for k in schema["required"]:
        assert k in doc, k
    for k, v in doc.items():
        p = schema["properties"].get(k)
        if p is None:
            continue
        assert isinstance(v, types[p["type"]]), (k, v)
        if p["type"] in ("number", "integer"):
            assert not isinstance(v, bool)


def test_align_helpers() -> None:
    ticks = np.array([0, 1, 2, 3, 5])
    keys = np.array([3, 0, 1, 1, 7])  # tick 1 answered twice: the later one wins
    np.testing.assert_array_equal(align_seq(ticks, keys), [1, 3, -1, 0, -1])
    np.testing.assert_array_equal(align_seq(ticks, np.array([], dtype=int)), [-1] * 5)
    t = np.array([0.0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(align_stamp(t, np.array([0.05, 0.1, 0.25])), [-1, 1, 1, 2])


def test_logs_are_byte_deterministic() -> None:
    """Same in-process run, same writer → the same bytes (but for the wall-clock metadata)."""

    def once() -> bytes:
        sc = load_scenario(REPO / "deploy/paper_circle.toml", ["duration=2"])
        buf = io.BytesIO()
        log = McapLog(buf, metadata={"k": "v"})
        for res in simulate_scenario(sc):
            for ns, key, msg in sim_messages(res):
                log.write(ns, key, encode(msg))
        log.close({"x": 1})
        return buf.getvalue()

    assert once() == once()


def test_log_that_starts_late(tmp_path: Path) -> None:
    """A logger started after the robot: no start Event, first pose at tick 10 — the grid
    starts there (no invented ticks before it)."""
    sc = load_scenario(REPO / "deploy/paper_circle.toml", ["duration=3"])
    res = simulate_scenario(sc)[0]
    log = McapLog(str(tmp_path / "late.mcap"), metadata={})
    for ns, key, msg in sim_messages(res):
        if msg.stamp >= 1.0 - 1e-9 and not key.endswith("/event"):
            log.write(ns, key, encode(msg))
    log.close()
    back = to_result(read_log(tmp_path / "late.mcap"), res.robot)
    assert back.t[0] == pytest.approx(1.0) and len(back.t) == len(res.t) - 10
    assert np.isfinite(back.pose["x"]).all()


def test_metrics_of_a_run_whose_selected_controller_never_answered() -> None:
    """A controller selected but never heard from (starved of references across hosts): the
    tracking metrics still come out, its gains are NaN."""
    import math

    from zentrack.analysis.metrics import result_row
    from zentrack.config.scenario import load_scenario
    from zentrack.deploy.experiments.simulate_cmd import simulate_one

    sc = load_scenario(Path(__file__).resolve().parents[1] / "deploy" / "hotswap.toml")
    res = simulate_one(sc, sc.robots[0])
    full = result_row(res)
    del res.cmd[res.selected[-1]]
    row = result_row(res)
    assert math.isnan(row["kx"]) and math.isnan(row["ky"])
    assert row["iae"] == full["iae"] and math.isfinite(row["iae"])


# ---------------------------------------------------------------------------------------------
# columnar reading: batch decode, chunk layouts, decimated figures
# ---------------------------------------------------------------------------------------------

GOOD = [
    Pose(stamp=0.1, seq=1, x=1.0, y=-2.0, theta=0.3, v=0.5, w=-0.1),
    Reference(
        stamp=0.1,
        seq=1,
        t=0.1,
        x=1.0,
        y=2.0,
        vx=0.1,
        vy=0.2,
        theta=0.3,
        v=0.4,
        w=0.5,
        shape="circle",
        pose_seq=1,
    ),
    Reference(
        stamp=0.1,
        seq=2,
        t=0.1,
        x=1.0,
        y=2.0,
        vx=0.1,
        vy=0.2,
        theta=0.3,
        v=0.4,
        w=0.5,
        shape="circle",
    ),
    Twist(stamp=0.1, seq=7, v=0.3, w=0.2, controller="mit", pose_seq=1),
    ControllerState(
        stamp=0.1, seq=7, controller="fixed", ex=0.1, ey=-0.2, kx=1.0, ky=2.0, law="fixed"
    ),
    ControllerState(
        stamp=0.1,
        seq=8,
        controller="mit",
        ex=0.1,
        ey=-0.2,
        kx=1.0,
        ky=2.0,
        pose_seq=3,
        extra={"emx": 0.5},
    ),
    Applied(stamp=0.1, seq=1, v=0.0, w=0.0, controller="deadman", saturated=False),
    Applied(
        stamp=0.2,
        seq=2,
        v=0.1,
        w=0.0,
        controller="fl",
        saturated=True,
        pose_seq=2,
        selected="fl",
        sat_v=True,
        sat_w=False,
        cmd_seq=2,
    ),
    Select(stamp=1.0, seq=0, controller="fl"),
    Event(stamp=3.0, seq=0, kind="switch", detail="fixed -> fl", source="sim/r1"),
]


def _variants(msg: Message, rng: random.Random) -> list[bytes]:
    """A message's payload and payloads that are (or may be) refused, or decode another way:
    cut short, a byte too many, a byte changed, NaN, an unknown field, an explicit nil, a
    field twice, a string over the cap, too many entries, not a map, nothing."""
    good = encode(msg)
    d = msg.to_dict()
    key = sorted(k for k in d if isinstance(d[k], float))[0]
    out = [good, good[:-1], good[: len(good) // 2], good + b"\xc0", b"", msgpack.packb(7)]
    for _ in range(6):
        b = bytearray(good)
        b[rng.randrange(len(b))] = rng.randrange(256)
        out.append(bytes(b))
    out.append(msgpack.packb({**d, key: math.nan}))
    out.append(msgpack.packb({**d, "unknown": [1, 2]}))
    out.append(msgpack.packb({**d, "pose_seq": None}))
    out.append(msgpack.packb(d) + b"")
    out.append(b"\x80" + b"")  # an empty map: fields missing
    out.append(msgpack.packb({**d, "note": "x" * 300}))  # unknown, long: the caps check
    out.append(msgpack.packb({**d, **{f"k{i}": i for i in range(300)}}))  # > 256 entries
    dup = bytearray(good)
    dup[0] += 1  # one entry more announced: the first field again
    first = msgpack.packb(next(iter(d))) + msgpack.packb(d[next(iter(d))])
    out.append(bytes(dup) + first)
    out.append(msgpack.packb([d]))
    return out


def _one_by_one(cls: type, payloads: list[bytes]) -> tuple[list, list[int]]:
    msgs, kept = [], []
    for i, p in enumerate(payloads):
        try:
            msgs.append(decode(cls, p))
        except WireError:
            continue
        kept.append(i)
    return msgs, kept


@pytest.mark.parametrize("copies", [1, 40])
def test_decode_many_keeps_and_refuses_exactly_what_decode_does(copies: int) -> None:
    """The batch decode = wire.decode payload by payload: the same messages kept (equal, in
    order), the same payloads refused — alone, mixed into long batches (which are split to
    find them), and for batches with nothing wrong."""
    rng = random.Random(11)
    for cls in MESSAGE_TYPES.values():
        samples = [m for m in GOOD if type(m) is cls]
        payloads = [p for m in samples for p in _variants(m, rng)] * copies
        rng.shuffle(payloads)
        want, kept_want = _one_by_one(cls, payloads)
        assert 0 < len(want) < len(payloads)
        got, kept = decode_many(cls, payloads)
        assert got == want and kept is not None and kept.tolist() == kept_want, cls
        clean = [encode(m) for m in samples] * copies
        got, kept = decode_many(cls, clean)
        assert got == [decode(cls, p) for p in clean] and kept is None
    assert decode_many(Pose, []) == ([], None)


def test_present_counts_are_wire_present() -> None:
    from zentrack.messages.wire import _present

    for cls in MESSAGE_TYPES.values():
        msgs = [m for m in GOOD if type(m) is cls]
        msgs += [
            decode(cls, msgpack.packb({**m.to_dict(), "extra": None}))
            for m in msgs
            if cls is ControllerState
        ]
        assert present_counts(cls, msgs).tolist() == [_present(m) for m in msgs]


def _raw_log(path: Path, layout: str) -> list[tuple[str, bytes]]:
    """A log written by mcap's Writer with payloads as given (some refused): ``layout`` picks
    chunking, compression and indexes; a channel is registered in the middle of the data.
    Returns (key, payload) in file order."""
    from mcap.writer import CompressionType, IndexType, Writer

    opts: dict[str, Any] = {
        "indexed": {"chunk_size": 2048},
        "lz4": {"chunk_size": 4096, "compression": CompressionType.LZ4},
        "plain": {"chunk_size": 100_000, "compression": CompressionType.NONE},
        "no-message-index": {"chunk_size": 2048, "index_types": IndexType.CHUNK},
        "no-index": {"chunk_size": 2048, "index_types": IndexType.NONE},
        "no-chunks": {"use_chunking": False},
    }[layout]
    rng = random.Random(5)
    k = Keys("r1")
    keys = {k.pose: Pose, k.applied: Applied, k.state("mit"): ControllerState}
    with open(path, "wb") as f:
        w = Writer(f, **opts)
        w.start("zentrack", "test")
        w.add_metadata(LOG_METADATA_RUN, {"prefix": "zentrack"})
        ids = {key: w.register_channel(key, "msgpack", 0) for key in keys}
        written: list[tuple[str, bytes]] = []
        for i in range(1200):
            if i == 600:  # new channels half way: channel records inside a later chunk
                ids["__malformed__/x"] = w.register_channel("__malformed__/x", "msgpack", 0)
                ids["other/r1/pose"] = w.register_channel("other/r1/pose", "msgpack", 0)
                ids[k.event] = w.register_channel(k.event, "msgpack", 0)
            key = rng.choice(list(ids))
            cls = keys.get(key, Event if key == k.event else Pose)
            sample = next(m for m in GOOD if type(m) is cls)
            sample = msgspec.structs.replace(sample, seq=i, stamp=i * 0.1)
            payload = encode(sample) if rng.random() < 0.8 else rng.choice(_variants(sample, rng))
            w.add_message(ids[key], 1000 + i, payload, 1000 + i)
            written.append((key, payload))
        w.finish()
    return written


@pytest.mark.parametrize(
    "layout", ["indexed", "lz4", "plain", "no-message-index", "no-index", "no-chunks"]
)
def test_read_log_equals_decoding_message_by_message(tmp_path: Path, layout: str) -> None:
    """Whatever the file's layout, read_log keeps (in file order, with their log times) and
    counts per channel exactly what the mcap reader + wire.decode one message at a time
    give; samples on the logger's malformed channels and foreign keys are counted apart."""
    path = tmp_path / f"{layout}.mcap"
    _raw_log(path, layout)
    want: dict[str, tuple[list, list[int], int]] = {}
    malformed: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if ch.topic.startswith("__malformed__") or not ch.topic.startswith("zentrack/"):
                malformed[ch.topic] = malformed.get(ch.topic, 0) + 1
                continue
            msgs, times, bad = want.setdefault(ch.topic, ([], [], 0))
            try:
                msgs.append(decode_key(ch.topic, m.data)[1])
                times.append(m.log_time)
            except WireError:
                want[ch.topic] = (msgs, times, bad + 1)
    log = read_log(path)
    assert log.malformed == malformed and sum(malformed.values()) > 0
    assert sorted(log.channels) == sorted(want)
    for key, (msgs, times, bad) in want.items():
        c = log.channels[key]
        assert c.msgs == msgs and c.log_time == times and c.rejected == bad, key
    assert sum(c.rejected for c in log.channels.values()) > 0


def test_legacy_log_through_read_log() -> None:
    """The log recorded before the msgspec change (tests/data) reads back through read_log:
    every message the old decoder read (the .json beside it), none refused."""
    data = REPO / "tests/data"
    want = json.loads((data / "wire-v1-legacy.json").read_text())["messages"]
    log = read_log(data / "wire-v1-legacy.mcap")
    got = [[key, type(m).__name__, m.to_dict()] for key, c in log.channels.items() for m in c.msgs]
    assert not log.rejected() and len(got) == len(want) == 291
    key = json.dumps
    assert sorted(map(key, got)) == sorted(map(key, want))


def test_channel_columns_follow_the_messages() -> None:
    c = Channel("zentrack/r1/applied", "r1", "applied", None)
    c.msgs += [m for m in GOOD if isinstance(m, Applied)]
    np.testing.assert_array_equal(c.col("pose_seq"), [np.nan, 2.0])
    assert c.col("sat_v", bool, False).tolist() == [False, True]
    assert c.col("selected", object, None).tolist() == [None, "fl"]
    assert not c.has("pose_seq") and c.has("v")
    c.msgs.append(GOOD[-3])  # more messages: columns are rebuilt
    assert c.col("seq", np.int64).tolist() == [1, 2, 2] and not c.col("v").flags.writeable


def test_decimate_keeps_the_drawn_extremes() -> None:
    from zentrack.analysis.figures import decimate

    t = np.arange(100_003) * 0.1
    y = np.sin(t) + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    y[5000:5003] = np.nan
    td, yd = decimate(t, y, 1000)
    assert len(td) <= 5 * 1000 + 1 and np.all(np.diff(td) > 0)
    assert td[0] == t[0] and td[-1] == t[-1]
    np.testing.assert_array_equal(yd[np.isfinite(yd)], y[np.isin(t, td) & np.isfinite(y)])
    assert np.isnan(yd).any()  # the gap stays a gap
    m = -(-len(y) // 1000)
    for b in range(0, len(y), m):  # every bucket's min and max are drawn
        seg = y[b : b + m]
        inside = yd[(td >= t[b]) & (td <= t[min(b + m, len(t)) - 1])]
        assert np.nanmax(seg) == np.nanmax(inside) and np.nanmin(seg) == np.nanmin(inside)
    short = np.arange(10.0)
    assert decimate(short, short)[1] is not None and len(decimate(short, short)[0]) == 10


# ---------------------------------------------------------------------------------------------
# one run in several files: the pieces of a split, a restarted logger's files
# ---------------------------------------------------------------------------------------------


def _piece(
    name: str,
    run: str = "R",
    logger: tuple[str, int] = ("logger", 1),
    piece: int = 0,
    complete: bool = True,
) -> Piece:
    return Piece(Path("/runs/x") / name, run, logger, piece, complete)


def test_order_pieces_by_logger_start_then_piece() -> None:
    """The order comes from the records, not the names (run.1.mcap sorts before run.mcap);
    a cut piece and its recovered copy count once (the complete one); other runs refuse."""
    given = [
        _piece("run.1.p001.mcap", logger=("logger", 50), piece=1),
        _piece("run.p001.mcap", piece=1),
        _piece("run.1.mcap", logger=("logger", 50)),
        _piece("run.mcap"),
        _piece("run.p002.mcap", piece=2, complete=False),
        _piece("fixed.mcap", piece=2),  # zentrack recover run.p002.mcap fixed.mcap
    ]
    names = [p.path.name for p in order_pieces(given)]
    assert names == ["run.mcap", "run.p001.mcap", "fixed.mcap", "run.1.mcap", "run.1.p001.mcap"]
    assert [p.path.name for p in order_pieces(reversed(given))] == names
    with pytest.raises(NotOneRun, match="not one run"):
        order_pieces([_piece("a.mcap"), _piece("b.mcap", run="other")])
    with pytest.raises(NotOneRun, match="same piece"):
        order_pieces([_piece("a.mcap"), _piece("b.mcap")])
    assert missing_pieces(order_pieces([_piece("run.mcap"), _piece("run.p002.mcap", piece=2)]))
    assert missing_pieces(order_pieces(given)) == []


def test_folder_files_picks_the_run_by_name() -> None:
    names = [
        "run.mcap",
        "run.p001.mcap",
        "run.1.mcap",
        "run.json.mcap",
        "fixed.mcap",
        "metadata.json",
        "launch.log",
    ]
    assert folder_files(names) == ["run.1.mcap", "run.mcap", "run.p001.mcap"]
    assert folder_files(["a.mcap", "a.p001.mcap", "x.json"]) == ["a.mcap", "a.p001.mcap"]
    with pytest.raises(NotOneRun, match="several"):
        folder_files(["a.mcap", "b.mcap"])
    with pytest.raises(NotOneRun, match="no zentrack log"):
        folder_files(["launch.log"])


def _split_sim_log(
    path: Path, scenario: str, split: Split, overrides: tuple = (), start_ns: str = "1"
) -> list:
    """:func:`sim_log` through a split writer (the launcher's metadata, a logger start)."""
    sc = load_scenario(REPO / scenario, overrides)
    results = simulate_scenario(sc)
    meta = {"scenario": json.dumps({"scenario": scenario_to_dict(sc)}), "start_time_ns": start_ns}
    log = McapLog(str(path), prefix=sc.prefix, metadata=meta, chunk_size=8 * 1024, split=split)
    laws = {c.name: c.law for r in sc.robots for c in r.controllers}
    for res in results:
        for ns, key, msg in sim_messages(res, sc.prefix, laws):
            assert log.write(ns, key, encode(msg))
    log.close()
    return log.paths


def test_split_log_analyses_as_the_one_file(tmp_path: Path) -> None:
    """The same lockstep run logged into one file and into pieces of a tiny bound: analyze
    of the run folder (and of the files, in any order) gives the same rows (1e-12: in fact
    equal), compare and export read the folder too."""
    scen, over = "deploy/hotswap.toml", ("timing=lockstep",)
    sim_log(tmp_path / "one.mcap", scen, over)
    run = tmp_path / "run"
    run.mkdir()
    paths = _split_sim_log(run / "run.mcap", scen, Split(max_bytes=15_000, max_seconds=4.0), over)
    assert len(paths) >= 3
    for p in paths:  # every piece on its own a valid MCAP
        with open(p, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            assert reader.get_summary() is not None
            assert sum(1 for _ in reader.iter_messages()) > 0
    one = analyze_run(tmp_path / "one.mcap", None)
    for src in (run, list(reversed(paths))):
        rows = analyze_run(src, None)
        assert [r["robot"] for r in rows] == [r["robot"] for r in one]
        for a, b in zip(one, rows, strict=True):
            assert a.keys() == b.keys()
            for k, v in a.items():
                if isinstance(v, float) and not math.isnan(v):
                    assert abs(b[k] - v) <= 1e-12 * max(1.0, abs(v)), k
                elif isinstance(v, float):
                    assert math.isnan(b[k]), k
                else:
                    assert b[k] == v, k
    la, lb = read_log(tmp_path / "one.mcap"), read_log(run)
    assert {k: len(c) for k, c in la.channels.items()} == {
        k: len(c) for k, c in lb.channels.items()
    }
    assert lb.logger == {**la.logger, "pieces": len(paths)} and lb.notes == []
    assert lb.paths == [Path(p) for p in paths]
    only = read_log(paths[0])
    assert "give the folder" in only.notes[0]
    r = subprocess.run(
        [ZENTRACK, "analyze", str(run), "--json", "--no-figures"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == jsonable(one)
    table = compare_rows([tmp_path / "one.mcap", run])
    assert all(r["run - one"] in (0, 0.0, None) for r in table if "run - one" in r)
    out = tmp_path / "run.json.mcap"
    info = export_json(run, out)
    assert info["messages"] == sum(len(c) for c in la.channels.values())
    with open(out, "rb") as f:
        s = make_reader(f, validate_crcs=True).get_summary()
    assert s is not None and len(s.channels) == len(la.channels)


def test_restarted_logger_and_cut_piece_read_as_one_run(tmp_path: Path) -> None:
    """A logger killed mid-run (its last piece cut short) and its restart (run.1.mcap, a later
    start): one run, read in order, the cut piece up to its last complete chunk, with notes."""
    scen = "deploy/paper_circle.toml"
    first = _split_sim_log(tmp_path / "run.mcap", scen, Split(max_bytes=40_000), start_ns="10")
    cut = Path(first[-1])
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # a SIGKILL: no summary, a chunk half written
    # the restarted logger: a later start, the same run (the launcher's metadata)
    second = _split_sim_log(tmp_path / "run.1.mcap", scen, Split(max_bytes=40_000), start_ns="99")
    log = read_log(tmp_path)
    assert log.paths == [Path(p) for p in first + second]
    assert any("cut short" in n for n in log.notes)
    assert log.logger["loggers"] == 2  # counts of both logger processes, summed
    r = subprocess.run(
        [ZENTRACK, "analyze", str(tmp_path), "--no-figures"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "cut short" in r.stderr, r.stderr
    other = tmp_path / "other"
    other.mkdir()
    sim_log(other / "run.mcap", "deploy/mit_circle.toml")  # another run
    r = subprocess.run(
        [ZENTRACK, "analyze", str(tmp_path / "run.1.mcap"), str(other / "run.mcap")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "not one run" in r.stderr


def test_compare_table_one_renderer_and_one_empty_value() -> None:
    """``compare``'s table is analysis/table.py's: robot and metric left, numbers right, an
    empty line between robots, and a count the log lacks (NaN) shown as – like None."""
    from zentrack.analysis.compare import format_compare

    rows = [
        {"robot": "r1", "metric": "iae", "a": 1.5, "b": 1.25, "b - a": -0.25},
        {"robot": "r1", "metric": "logger_dropped", "a": math.nan, "b": 2, "b - a": None},
        {"robot": "r2", "metric": "iae", "a": 10.0, "b": None, "b - a": None},
    ]
    lines = format_compare(rows).splitlines()
    assert lines[0].split() == ["robot", "metric", "a", "b", "b", "-", "a"]
    assert lines[2].split() == ["r1", "iae", "1.5", "1.25", "-0.25"]
    assert lines[3].split() == ["r1", "logger_dropped", "–", "2", "–"]
    assert lines[4] == "" and lines[5].split() == ["r2", "iae", "10", "–", "–"]
    assert len({len(line) for line in lines if line}) == 1  # one width for every group
