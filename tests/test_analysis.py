"""Offline analysis: a log of an in-process run, written through the logger's own writer,
gives exactly the metrics of ``zentrack simulate``; figures, report, compare, export."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from zentrack.analysis.compare import compare_rows
from zentrack.analysis.log import align_seq, align_stamp, read_log, to_result
from zentrack.analysis.metrics import EXTRA_METRIC_NAMES, METRIC_NAMES, extra_metrics
from zentrack.analysis.report import analyze_run
from zentrack.analysis.simlog import sim_messages
from zentrack.deploy.scenario import load_scenario, scenario_to_dict
from zentrack.deploy.simulate_cmd import result_metrics, simulate_scenario
from zentrack.messages.logfile import McapLog
from zentrack.messages.wire import LOG_METADATA_RUN, MESSAGE_TYPES, encode, json_schema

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
        for c in res.cmd:
            np.testing.assert_array_equal(back.cmd[c]["kx"], res.cmd[c]["kx"][:n])
        assert back.selected == res.selected[:n]
        # the sim numbers poses by tick, so drop-outs between poses read as pose seq gaps
        idx = np.nonzero(ok)[0]
        assert row["lost"] == (idx[-1] - idx[0] + 1) - len(idx)
        assert row["rejected"] == 0 and row["late"] == 0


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
        for hexc in ("#0072B2", "#D55E00", "#009E73"):
            rgb = np.array([int(hexc[i : i + 2], 16) for i in (1, 3, 5)])
            assert (np.abs(img - rgb).sum(axis=-1) < 10).sum() > 100, (png, hexc)
    report = (out / "report.md").read_text()
    for kind in ("paths", "errors", "velocities", "gains"):
        assert f"(circle_{kind}.png)" in report
    assert "| fixed |" in report and "iae" in report
    assert json.loads((out / "metrics.json").read_text())[0]["robot"] == "fixed"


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
    r = subprocess.run(
        [ZENTRACK, "compare", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "fixed" in r.stdout and "b - a" in r.stdout


def test_export_json_decodes(tmp_path: Path) -> None:
    sim_log(tmp_path / "run.mcap", "deploy/paper_circle.toml")
    out = tmp_path / "run.json.mcap"
    r = subprocess.run(
        [ZENTRACK, "export", str(tmp_path / "run.mcap"), "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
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
    from zentrack.deploy.scenario import load_scenario
    from zentrack.deploy.simulate_cmd import simulate_one

    sc = load_scenario(Path(__file__).resolve().parents[1] / "deploy" / "hotswap.toml")
    res = simulate_one(sc, sc.robots[0])
    full = result_row(res)
    del res.cmd[res.selected[-1]]
    row = result_row(res)
    assert math.isnan(row["kx"]) and math.isnan(row["ky"])
    assert row["iae"] == full["iae"] and math.isfinite(row["iae"])
