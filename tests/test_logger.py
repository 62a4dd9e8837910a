"""The MCAP logger: unit tests of the writer, and real processes over a real Zenoh router.

Integration tests start a Zenoh router in the test process (loopback, scouting off), the
logger as a ``zentrack logger`` subprocess, and publish from client sessions.  Nothing is
synchronised with sleeps: the test waits for the logger's liveliness token before publishing
and for the process to exit after SIGINT.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import msgpack
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from zentrack.components.common import parse_summaries
from zentrack.components.node import sync_loggers
from zentrack.messages.logfile import (
    NEVER_NS,
    McapLog,
    Split,
    parse_piece_name,
    piece_path,
    stamp_ns,
    stamp_seq,
)
from zentrack.messages.wire import (
    EVENT_DONE,
    LOG_MALFORMED_PREFIX,
    LOG_METADATA_LOGGER,
    LOG_METADATA_PIECE,
    LOG_METADATA_RUN,
    Applied,
    ControllerState,
    Event,
    Keys,
    Pose,
    Reference,
    Twist,
    encode,
    event_source,
    run_alive,
)

ZENTRACK = str(Path(sys.executable).with_name("zentrack"))


# ---------------------------------------------------------------------------------------------
# McapLog (no Zenoh)
# ---------------------------------------------------------------------------------------------


def _pose(seq: int, stamp: float | None = None) -> bytes:
    return encode(
        Pose(
            stamp=seq * 0.1 if stamp is None else stamp,
            seq=seq,
            x=1.0,
            y=2.0,
            theta=0.5,
            v=0.1,
            w=0.2,
        )
    )


def test_stamp_seq_light_decode() -> None:
    assert stamp_seq(_pose(7)) == (pytest.approx(0.7), 7)
    assert stamp_seq(b"\xc1") is None  # never-used msgpack byte
    assert stamp_seq(msgpack.packb([1, 2])) is None
    assert stamp_seq(msgpack.packb({"stamp": float("nan"), "seq": 1})) is None
    assert stamp_seq(msgpack.packb({"stamp": 1.0, "seq": True})) is None
    assert stamp_seq(msgpack.packb({"stamp": 1, "seq": 2})) == (1.0, 2)
    assert stamp_ns(-1.0) == 0
    assert stamp_ns(1.5) == 1_500_000_000
    assert stamp_ns(1e30) == 2**64 - 1


def test_mcaplog_layout_and_counts() -> None:
    buf = io.BytesIO()
    log = McapLog(buf, metadata={"scenario": "{}"}, chunk_size=256, flush_interval=None)
    k = Keys("r1")
    for s in (0, 1, 2, 5, 4):  # a gap of 2 and one step back
        assert log.write(1000 + s, k.pose, _pose(s))
    assert not log.write(2000, k.pose, b"\x93\x01\x02\x03")  # an array: malformed
    assert not log.write(2001, "zentrack/r1/bogus", _pose(9))  # unknown topic: unparsed
    assert not log.write(2002, "elsewhere/r1/pose", _pose(9))
    st = log.close({"dropped": 0})
    assert st["channels"] == {k.pose: 5}
    assert st["seq_gaps"] == {k.pose: 2}
    assert st["seq_back"] == {k.pose: 1}
    assert st["malformed"] == {k.pose: 1}
    assert st["unparsed"] == {"zentrack/r1/bogus": 1, "elsewhere/r1/pose": 1}

    buf.seek(0)
    reader = make_reader(buf, validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics.chunk_count >= 2
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == {k.pose, LOG_MALFORMED_PREFIX + k.pose}
    assert topics[k.pose].message_encoding == "msgpack"
    schema = summary.schemas[topics[k.pose].schema_id]
    assert schema.name == "zentrack.Pose" and schema.encoding == "jsonschema"
    assert json.loads(schema.data)["title"] == "zentrack.Pose"
    msgs = [(c.topic, m) for _, c, m in reader.iter_messages(log_time_order=False)]
    data = [m for t, m in msgs if t == k.pose]
    assert [m.sequence for m in data] == [0, 1, 2, 5, 4]
    assert [m.log_time for m in data] == [1000, 1001, 1002, 1005, 1004]
    assert [m.publish_time for m in data] == [stamp_ns(s * 0.1) for s in (0, 1, 2, 5, 4)]
    assert data[3].data == _pose(5)
    meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta[LOG_METADATA_RUN] == {"scenario": "{}"}
    assert json.loads(meta[LOG_METADATA_LOGGER]["seq_gaps"]) == {k.pose: 2}


def test_event_seq_is_tracked_per_source() -> None:
    """Several components publish on one robot's ``event`` key, each with its own seq."""
    log = McapLog(io.BytesIO(), flush_interval=None)
    k = Keys("r1")

    def ev(seq: int, source: str) -> bytes:
        return encode(Event(stamp=0.0, seq=seq, kind="start", detail="", source=source))

    for seq, src in (
        (0, "sim/r1"),
        (0, "controller/a"),
        (1, "sim/r1"),
        (1, "controller/a"),
        (3, "sim/r1"),
    ):
        log.write(0, k.event, ev(seq, src))
    st = log.close()
    assert st["seq_gaps"] == {k.event: 1} and st["seq_back"] == {}


def test_split_rules() -> None:
    """The roll-over rule and the piece names, without a file."""
    off = Split()
    assert not off.on and off.deadline(5) == NEVER_NS and not off.full(10**12)
    sp = Split(max_bytes=1000, max_seconds=2.5)
    assert sp.on and sp.deadline(10**9) == 10**9 + 2_500_000_000
    assert not sp.full(999) and sp.full(1000)
    for bad in ({"max_bytes": 0}, {"max_seconds": 0.0}, {"max_seconds": -1.0}):
        with pytest.raises(ValueError, match="split"):
            Split(**bad)
    assert piece_path("/r/run.mcap", 0) == "/r/run.mcap"
    assert piece_path("/r/run.mcap", 1) == "/r/run.p001.mcap"
    assert piece_path("/r/run.2.mcap", 12) == "/r/run.2.p012.mcap"
    assert piece_path("/r/run.mcap", 1234) == "/r/run.p1234.mcap"
    names = [piece_path("run.mcap", k) for k in range(12)]
    assert sorted(names) == names  # one logger's pieces sort in order
    assert parse_piece_name("run.mcap") == ("run", 0, 0)
    assert parse_piece_name("run.2.p012.mcap") == ("run", 2, 12)
    assert parse_piece_name("run.p003.mcap") == ("run", 0, 3)
    for other in ("run.json.mcap", "run.mcap.tmp", "a.b.mcap", "run.p.mcap"):
        assert parse_piece_name(other) is None, other
    with pytest.raises(ValueError, match="file path"):
        McapLog(io.BytesIO(), split=sp)


def _split_log(path: Path, split: Split, n: int = 3000) -> tuple[McapLog, list[tuple[str, int]]]:
    """n ticks of two keys (a tick every 10 ms of log time) through a split McapLog."""
    k = Keys("r1")
    log = McapLog(
        str(path),
        metadata={"scenario": "{}", "start_time_ns": "7"},
        chunk_size=4096,
        flush_interval=None,
        split=split,
    )
    sent: list[tuple[str, int]] = []
    for i in range(n):
        t = 10**9 + i * 10**7
        assert log.write(t, k.pose, _pose(i))
        sent.append((k.pose, i))
        if i % 3 == 0:
            ev = Event(stamp=i * 0.1, seq=i // 3, kind="tick", detail="", source="sim/r1")
            assert log.write(t + 1, k.event, encode(ev))
            sent.append((k.event, i // 3))
        if i == 1500:
            assert not log.write(t + 2, k.pose, b"\xc1")  # malformed: kept apart
    return log, sent


@pytest.mark.parametrize(
    "split", [Split(max_bytes=20_000), Split(max_seconds=3.0), Split(30_000, 5.0)]
)
def test_split_pieces_are_complete_mcaps_holding_every_message_once(
    tmp_path: Path, split: Split
) -> None:
    """Every piece is a finished MCAP (header, schemas, channels, metadata, summary, indexes,
    CRCs) on its own; together they hold every message once, in order, seq running on."""
    log, sent = _split_log(tmp_path / "run.mcap", split)
    st = log.close({"dropped": 0})
    paths = [Path(p) for p in log.paths]
    assert len(paths) >= 3 and st["pieces"] == len(paths)
    assert paths == [tmp_path / piece_path("run.mcap", i) for i in range(len(paths))]
    assert sorted(tmp_path.iterdir()) == paths  # nothing else written
    got: list[tuple[str, int]] = []
    runs = set()
    for i, path in enumerate(paths):
        summary, msgs, meta = _read(path)
        assert summary is not None and summary.statistics.chunk_count >= 1
        assert summary.chunk_indexes and summary.metadata_indexes
        topics = {c.topic: (cid, c) for cid, c in summary.channels.items()}
        assert topics["zentrack/r1/pose"][0] == 1  # the same channel ids in every piece
        for c in summary.channels.values():
            if c.schema_id:
                assert summary.schemas[c.schema_id].name.startswith("zentrack.")
        piece = meta[LOG_METADATA_PIECE]
        assert piece["piece"] == str(i)
        assert piece["previous"] == (paths[i - 1].name if i else "")
        runs.add(piece["run"])
        assert meta[LOG_METADATA_RUN] == {"scenario": "{}", "start_time_ns": "7"}
        counts = {k: json.loads(v) for k, v in meta[LOG_METADATA_LOGGER].items()}
        assert counts["pieces"] == i + 1  # the counts so far
        data = [(c.topic, m) for c, m in msgs if not c.topic.startswith("@")]
        got += [(t, msgpack.unpackb(m.data)["seq"]) for t, m in data]
        times = [m.log_time for _, m in data]
        if split.max_seconds is not None:
            assert max(times) - min(times) < split.max_seconds * 1e9
        if split.max_bytes is not None and i < len(paths) - 1:
            assert path.stat().st_size >= split.max_bytes  # never closed early by size...
            assert path.stat().st_size < split.max_bytes + 2 * 4096 + 4096  # ...a chunk late
    assert len(runs) == 1
    assert got == sent  # none dropped, none twice, in order: the seqs run on across pieces
    assert st["seq_gaps"] == {} and st["seq_back"] == {}
    assert st["channels"] == dict(Counter(t for t, _ in sent))
    assert st["malformed"] == {"zentrack/r1/pose": 1}


def test_split_log_never_leaves_an_empty_piece(tmp_path: Path) -> None:
    """A piece full (or past its duration) at the end: the next one is opened only for the
    next message, so the last file is never empty."""
    log = McapLog(
        str(tmp_path / "run.mcap"),
        chunk_size=256,
        flush_interval=None,
        split=Split(max_bytes=1, max_seconds=1.0),
    )
    for i in range(3):
        log.write(i * 10**9, Keys("r1").pose, _pose(i))
    log.flush()
    log.close()
    assert len(log.paths) == 3
    for p in log.paths:
        assert len(_read(Path(p))[1]) == 1


def _light_cases() -> list[bytes]:
    """Payloads around every edge of the light stamp/seq rule (and of the fast path)."""
    base = {"stamp": 1.5, "seq": 3}

    def with_(**kw: object) -> bytes:
        return msgpack.packb({**base, **kw})

    def head(n: int) -> bytes:  # a map header announcing n entries, then base's entries
        return bytes([0x80 | n]) + msgpack.packb(base)[1:]

    bad_utf8_value = bytearray(with_(detail="ab"))
    bad_utf8_value[-1] = 0xFF
    bad_utf8_key = bytearray(with_(xy=1))
    bad_utf8_key[bad_utf8_key.index(b"xy")] = 0xFF
    cases = [
        msgpack.packb(base),
        msgpack.packb({"stamp": 2, "seq": 0}),
        msgpack.packb({"stamp": float("nan"), "seq": 1}),
        msgpack.packb({"stamp": float("inf"), "seq": 1}),
        msgpack.packb({"stamp": float("-inf"), "seq": 1}),
        msgpack.packb({"stamp": 1e300, "seq": 1}),
        msgpack.packb({"stamp": -1.0, "seq": -(2**63)}),
        msgpack.packb({"stamp": 1.0, "seq": 2**64 - 1}),
        msgpack.packb({"stamp": 2**64 - 1, "seq": 1}),
        msgpack.packb({"stamp": True, "seq": 1}),
        msgpack.packb({"stamp": 1.0, "seq": True}),
        msgpack.packb({"stamp": 1.0, "seq": 1.0}),
        msgpack.packb({"stamp": "1.0", "seq": 1}),
        msgpack.packb({"stamp": None, "seq": 1}),
        msgpack.packb({"stamp": 1.0}),
        msgpack.packb({"seq": 1}),
        msgpack.packb({}),
        msgpack.packb([1.0, 1]),
        msgpack.packb(1),
        msgpack.packb("stamp"),
        msgpack.packb(None),
        b"",
        b"\xc1",  # never-used msgpack byte
        b"\x82\xa5stamp\xca\x3f\x80\x00\x00\xa3seq\x01",  # float32 stamp
        msgpack.packb(base) + b"\x00",  # trailing bytes
        msgpack.packb(base)[:-1],  # truncated
        head(3) + msgpack.packb("seq") + msgpack.packb(9),  # duplicate key: the last wins
        head(3) + b"\x03\x04",  # an int key
        head(3) + msgpack.packb(b"k") + b"\x04",  # a bin key (msgpack allows it)
        bytes(bad_utf8_value),
        bytes(bad_utf8_key),
        with_(source="sim/r1"),
        with_(source=7),
        with_(source=None),
        with_(x=b"bin"),
        with_(x=msgpack.ExtType(5, b"ab")),
        with_(x=msgpack.Timestamp(1, 2)),
        with_(x=[1, "a", None]),
        with_(x=[[1]]),
        with_(extra={"a": 1.0}),
        with_(extra={"a": {"b": 1}}),
        msgpack.packb({**base, "extra": {1: 2}}),
        with_(unknown_field=1),
        with_(x=list(range(1025))),  # over the array cap
        with_(x=list(range(1024))),
        with_(**{f"k{i}": i for i in range(255)}),  # 257 entries: over the map cap
        with_(**{f"k{i}": i for i in range(254)}),
        with_(detail="x" * (64 * 1024 + 1)),  # over the string cap
        with_(detail="x" * 600),
    ]
    for msg in (
        Pose(stamp=0.5, seq=7, x=1.0, y=2.0, theta=0.3, v=0.1, w=0.2),
        Reference(stamp=1.0, seq=2, t=1.0, x=0, y=0, vx=0, vy=0, theta=0, v=0, w=0, shape="circle"),
        Twist(stamp=1.0, seq=2, v=0.1, w=0.2, controller="a", pose_seq=4),
        ControllerState(stamp=1.0, seq=2, controller="a", ex=0, ey=0, kx=1, ky=1, extra={"z": 1.0}),
        Applied(stamp=1.0, seq=2, v=0.1, w=0.2, controller="a", saturated=False, cmd_seq=3),
        Event(stamp=1.0, seq=2, kind=EVENT_DONE, detail="", source="sim/r1"),
    ):
        cases.append(encode(msg))
    return cases


def test_light_decode_is_the_reference_rule() -> None:
    """The fast path (msgspec, per-topic or any-message fields) decides exactly what the
    msgpack rule decides, on the edges and on random corruptions of valid messages."""
    import random

    from zentrack.messages.logfile import (
        _LIGHT_DECODE,
        _TOPIC_DECODE,
        _light_decode,
        _light_decode_msgpack,
    )

    decoders = [_LIGHT_DECODE, *_TOPIC_DECODE.values()]
    cases = _light_cases()
    rnd = random.Random(11)
    valid = cases[-6:]
    for _ in range(3000):
        b = bytearray(rnd.choice(valid))
        for _ in range(rnd.randint(1, 3)):
            op = rnd.random()
            i = rnd.randrange(len(b))
            if op < 0.6:
                b[i] = rnd.randrange(256)
            elif op < 0.8:
                del b[i:]
            else:
                b[i:i] = bytes([rnd.randrange(256)])
            if not b:
                break
        cases.append(bytes(b))
    accepted = 0
    for p in cases:
        want = _light_decode_msgpack(p)
        accepted += want is not None
        for d in decoders:
            assert _light_decode(p, d) == want, p
    assert 20 < accepted < len(cases) - 1000  # both outcomes are exercised


def test_light_decode_edges() -> None:
    from zentrack.messages.logfile import _light_decode

    nan_stamp = msgpack.packb({"stamp": float("nan"), "seq": 1})
    assert _light_decode(nan_stamp) is None
    assert _light_decode(msgpack.packb({"stamp": float("inf"), "seq": 1})) is None
    assert _light_decode(msgpack.packb({"stamp": 1.0, "seq": False})) is None
    assert _light_decode(msgpack.packb({"stamp": False, "seq": 1})) is None
    assert _light_decode(msgpack.packb({"seq": 1})) is None
    assert _light_decode(msgpack.packb([1.0, 1])) is None
    assert _light_decode(msgpack.packb({"stamp": 2, "seq": 5, "source": "a/b"})) == (2.0, 5, "a/b")
    # a bin map key: not the fast path's, but msgpack's rule takes it
    assert _light_decode(b"\x83" + msgpack.packb({"stamp": 1.0, "seq": 1})[1:] + b"\xc4\x01k\x04")


def test_chunk_writer_is_byte_identical_to_the_mcap_writer() -> None:
    """The logger's own chunk writer and the mcap library's Writer (all indexes, CRCs) turn
    the same calls into the same bytes."""
    import random

    from mcap.writer import CompressionType, IndexType, Writer

    from zentrack.messages.mcapwriter import ChunkedMcap

    def feed(w, flush) -> None:
        rnd = random.Random(5)
        sid = w.register_schema("s", "jsonschema", b"{}")
        chans = [w.register_channel(f"t{i}", "msgpack", sid, {"a": str(i)}) for i in range(3)]
        w.add_metadata("m", {"k": "v"})
        for j in range(3000):
            w.add_message(
                rnd.choice(chans),
                10**9 + rnd.randrange(10**6),  # log times out of order
                rnd.randbytes(rnd.randrange(1, 200)),
                rnd.randrange(10**9),
                rnd.randrange(2**32),
            )
            if j % 1100 == 0:
                flush()
        late = w.register_channel("late", "x", 0, {})
        w.add_message(late, 5, b"late", 5, 0)
        w.register_channel("unused", "x", 0, {})
        w.add_metadata("end", {"x": "y"})
        w.finish()

    theirs, ours = io.BytesIO(), io.BytesIO()
    lib = Writer(
        theirs,
        chunk_size=32 * 1024,
        compression=CompressionType.ZSTD,
        index_types=IndexType.ALL,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    lib.start(profile="p", library="l")
    feed(lib, lib.flush)
    mine = ChunkedMcap(ours, 32 * 1024, "p", "l")
    feed(mine, mine.flush)
    assert ours.getvalue() == theirs.getvalue()


class _FakeSample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.payload = self

        def to_bytes() -> bytes:
            return payload

        self.to_bytes = to_bytes


class _FailingLog:
    """A log whose disk fails after 3 messages."""

    prefix = "zentrack"
    flush_interval = None

    def __init__(self) -> None:
        self.written = 0

    def write(self, *item) -> bool:
        if self.written == 3:
            raise OSError(28, "No space left on device")
        self.written += 1
        return True

    def maybe_flush(self) -> None:
        pass


def test_writer_failure_is_counted_not_silent(caplog) -> None:
    import logging

    from zentrack.components.logger import Recorder

    log = _FailingLog()
    rec = Recorder(log, queue_size=1000, write_delay=0.0, logger=logging.getLogger("t"))
    for i in range(50):
        rec.on_sample(_FakeSample(Keys("r1").pose, _pose(i)))
    rec.stop()
    assert rec.error is not None
    assert rec.received == 50 == log.written + rec.drops.total
    assert "MCAP writer failed" in caplog.text


class _GatedLog:
    """A log whose first write blocks until the test opens the gate."""

    prefix = "zentrack"
    flush_interval = None

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.gate = threading.Event()
        self.items: list[tuple[int, str, bytes]] = []

    def write(self, *item) -> bool:
        if not self.items:
            self.entered.set()
            assert self.gate.wait(60)
        self.items.append(item)
        return True

    def maybe_flush(self) -> None:
        pass


def test_recorder_full_buffer_drops_and_counts_per_key() -> None:
    """A writer stuck on the disk: the buffer holds queue_size samples, every further one is
    dropped and counted under its key; at stop everything buffered is written, in order, and
    nothing after stop is taken (a sample after it is counted as dropped)."""
    import logging

    from zentrack.components.logger import Recorder

    log = _GatedLog()
    rec = Recorder(log, queue_size=5, write_delay=0.0, logger=logging.getLogger("t"))
    a, b = Keys("r1").pose, Keys("r2").pose
    rec.on_sample(_FakeSample(a, _pose(0)))
    assert log.entered.wait(60)  # the writer holds sample 0 (its batch), stuck in write()
    for i in range(1, 6):
        rec.on_sample(_FakeSample(a, _pose(i)))
    for i in range(3):
        rec.on_sample(_FakeSample(b, _pose(i)))
    rec.on_sample(_FakeSample(a, _pose(6)))
    assert rec.drops.counts == {b: 3, a: 1}
    log.gate.set()
    rec.stop()
    rec.on_sample(_FakeSample(a, _pose(7)))  # after stop: not taken, counted as dropped
    assert rec.drops.counts == {b: 3, a: 2}
    assert [i[1] for i in log.items] == [a] * 6
    assert [stamp_seq(i[2])[1] for i in log.items] == list(range(6))
    assert rec.received == 11 == len(log.items) + rec.drops.total
    assert rec.high_water == 5


def test_recorder_event_samples_reach_the_watch_after_queueing() -> None:
    import logging

    from zentrack.components.logger import Recorder

    log = _GatedLog()
    log.gate.set()
    rec = Recorder(log, queue_size=100, write_delay=0.0, logger=logging.getLogger("t"))
    seen: list[tuple[str, int]] = []
    rec.on_event = lambda robot, payload: seen.append((robot, len(log.items) + len(rec.buf)))
    ev = encode(Event(stamp=1.0, seq=0, kind=EVENT_DONE, detail="", source="sim/r1"))
    rec.on_sample(_FakeSample(Keys("r1").event, ev))
    rec.on_sample(_FakeSample(Keys("r1").pose, _pose(0)))
    rec.stop()
    assert seen[0][0] == "r1" and seen[0][1] >= 1 and len(seen) == 1
    assert len(log.items) == 2


def test_drain_thread_takes_a_zenoh_fifo_and_counts_drops_per_key() -> None:
    """The logger's receive path on a real Zenoh session: a FIFO channel drained by the
    recorder's drain thread.  With the writer stuck, queue_size samples are taken and every
    further one is dropped and counted under its key; undeclaring the subscriber ends the
    drain once the FIFO is empty, and stop() writes what is queued, in order."""
    import logging

    import zenoh

    from zentrack.components.logger import FIFO_CAPACITY, Recorder

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{_free_port()}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    log = _GatedLog()
    rec = Recorder(log, queue_size=5, write_delay=0.0, logger=logging.getLogger("t"))
    a, b = Keys("r1").pose, Keys("r2").pose
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber("zentrack/**", zenoh.handlers.FifoChannel(FIFO_CAPACITY))
        rec.drain_from(sub.handler)
        pa, pb = s.declare_publisher(a), s.declare_publisher(b)
        pa.put(_pose(0))
        assert log.entered.wait(60)  # the writer holds sample 0, stuck in write()
        for i in range(1, 6):
            pa.put(_pose(i))
        for i in range(3):
            pb.put(_pose(i))
        pa.put(_pose(6))  # local delivery: every sample is in the FIFO when put() returns
        sub.undeclare()
        rec.stop_drain()
        assert rec.drops.counts == {b: 3, a: 1}
        log.gate.set()
        rec.stop()
    assert [i[1] for i in log.items] == [a] * 6
    assert [stamp_seq(i[2])[1] for i in log.items] == list(range(6))
    assert rec.received == 10 == len(log.items) + rec.drops.total


def test_logger_process_does_not_load_openssl_for_its_run_id() -> None:
    """hashlib loads OpenSSL's libcrypto (+3.6 MB resident): the run id's SHA-256 comes from
    the built-in module, the same digest."""
    import hashlib

    code = (
        "import io, sys, zentrack.components.logger\n"
        "from zentrack.messages.logfile import McapLog, run_id, run_metadata\n"
        "McapLog(io.BytesIO(), metadata=run_metadata('zentrack', 'logger', '{}', []))\n"
        "print(sorted({'hashlib', '_hashlib'} & set(sys.modules)), run_id({'scenario': 'x'}))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.split() == ["[]", "scenario:" + hashlib.sha256(b"x").hexdigest()[:16]]


# ---------------------------------------------------------------------------------------------
# real processes
# ---------------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _conf(mode: str, **eps: list[str]) -> object:
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    for k, v in eps.items():
        c.insert_json5(f"{k}/endpoints", json.dumps(v))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


@pytest.fixture
def router():
    import zenoh

    ep = f"tcp/127.0.0.1:{_free_port()}"
    r = zenoh.open(_conf("router", listen=[ep]))
    try:
        yield ep
    finally:
        r.close()


@pytest.fixture
def client(router):
    import zenoh

    s = zenoh.open(_conf("client", connect=[router]))
    try:
        yield s
    finally:
        s.close()


def wait_matching(session, key: str, timeout: float = 20.0) -> None:
    """Wait until this session knows a subscriber for ``key`` (the logger's ``<prefix>/**``).
    A fresh client session drops puts for which it has not yet learnt any subscriber."""
    ev = threading.Event()
    pub = session.declare_publisher(key)
    listener = pub.declare_matching_listener(lambda st: ev.set() if st.matching else None)
    try:
        st = pub.matching_status  # a MatchingStatus (the stub says bool)
        if not getattr(st, "matching", st):
            assert ev.wait(timeout), f"no subscriber for {key} after {timeout} s"
    finally:
        listener.undeclare()
        pub.undeclare()


@contextlib.contextmanager
def component(
    endpoint: str,
    robot: str = "r1",
    kind: str = "sim",
    done: bool = True,
    on_done=None,
    sndbuf: int | None = None,
):
    """A client session that behaves like a zentrack component: it holds its liveliness token
    while it publishes and, unless ``done=False`` (a crash), puts its ``done`` Event as the
    last message before undeclaring the token — what the logger's drain relies on."""
    import zenoh

    conf = _conf("client", connect=[endpoint])
    if sndbuf is not None:  # a small socket buffer: a held link backs up into Zenoh's queue
        conf.insert_json5("transport/link/tcp", json.dumps({"so_sndbuf": sndbuf}))
    s = zenoh.open(conf)
    token = s.liveliness().declare_token(Keys(robot).alive(kind, robot))
    try:
        wait_matching(s, Keys(robot).event)
        yield s
        if done:
            ev = Event(
                stamp=0.0, seq=0, kind=EVENT_DONE, detail="", source=event_source(kind, robot)
            )
            s.put(Keys(robot).event, encode(ev), congestion_control=zenoh.CongestionControl.BLOCK)
            if on_done is not None:
                on_done()
            sync_loggers(s, "zentrack")  # what every component does before its token goes
    finally:
        token.undeclare()
        s.close()


class LoggerProc:
    """A ``zentrack logger`` subprocess; ``wait_ready`` waits for its liveliness token."""

    def __init__(self, session, endpoint: str, out: Path, *extra: str, name: str = "logger"):
        self.out = out
        self.session = session
        self.proc = subprocess.Popen(
            [ZENTRACK, "logger", "--out", str(out), "-e", endpoint, "--name", name, *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.ready = threading.Event()
        self.signalled = False
        self.token = run_alive("zentrack", "logger", name)

        def on(sample) -> None:
            import zenoh

            if sample.kind == zenoh.SampleKind.PUT:
                self.ready.set()

        self._sub = session.liveliness().declare_subscriber(self.token, on, history=True)

    def send(self, sig: int = signal.SIGINT) -> None:
        self.signalled = True
        self.proc.send_signal(sig)

    def wait_ready(self, timeout: float = 20.0) -> None:
        if not self.ready.wait(timeout):
            self.proc.kill()
            _, err = self.proc.communicate()
            raise AssertionError(f"logger never became ready:\n{err}")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 60.0) -> tuple[dict, str]:
        if not self.signalled or sig == signal.SIGKILL:
            self.send(sig)
        out, err = self.proc.communicate(timeout=timeout)
        self._sub.undeclare()
        if sig == signal.SIGKILL:
            return {}, err
        assert self.proc.returncode == 0, err
        (summary,) = [s for s in parse_summaries(out) if s["component"] == "logger"]
        return summary, err


def _publish_run(session, robot: str, n: int) -> dict[str, int]:
    """Publish n ticks of a robot's traffic (every data key, as the runtime does); returns
    the count per key."""
    import zenoh

    k = Keys(robot)
    block = zenoh.CongestionControl.BLOCK
    pubs = {
        key: session.declare_publisher(key, congestion_control=block)
        for key in (k.pose, k.reference, k.cmd("c1"), k.state("c1"), k.applied)
    }
    for i in range(n):
        t = i * 0.1
        msgs = {
            k.pose: Pose(stamp=t, seq=i, x=0.1 * i, y=0.0, theta=0.0, v=0.1, w=0.0),
            k.reference: Reference(
                stamp=t,
                seq=i,
                t=t,
                x=1.0,
                y=0.0,
                vx=0.0,
                vy=0.25,
                theta=1.57,
                v=0.25,
                w=0.25,
                shape="circle",
                pose_seq=i,
            ),
            k.cmd("c1"): Twist(stamp=t, seq=i, v=0.2, w=0.1, controller="c1", pose_seq=i),
            k.state("c1"): ControllerState(
                stamp=t,
                seq=i,
                controller="c1",
                ex=0.5,
                ey=0.1,
                kx=0.1,
                ky=0.1,
                law="fixed",
                pose_seq=i,
            ),
            k.applied: Applied(
                stamp=t,
                seq=i,
                v=0.2,
                w=0.1,
                controller="c1",
                saturated=False,
                pose_seq=i,
                selected="c1",
            ),
        }
        for key, m in msgs.items():
            pubs[key].put(encode(m))
    for p in pubs.values():
        p.undeclare()
    return dict.fromkeys(pubs, n)


def _read(path: Path):
    """Every message of a log (validating chunk CRCs and the data-section CRC)."""
    for _ in StreamReader(str(path), validate_crcs=True).records:
        pass
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        msgs = [(c, m) for _, c, m in reader.iter_messages(log_time_order=False)]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, msgs, meta


@pytest.mark.integration
def test_round_trip(tmp_path: Path, router: str, client) -> None:
    scenario = {"name": "unit", "T": 0.1, "robots": [{"name": "r1"}]}
    (tmp_path / "sc.json").write_text(json.dumps(scenario))
    lg = LoggerProc(
        client,
        router,
        tmp_path / "run.mcap",
        "--metadata-json",
        str(tmp_path / "sc.json"),
        "--flush-interval",
        "0.05",
    )
    lg.wait_ready()
    with component(router) as comp:
        sent = _publish_run(comp, "r1", 300)
        sent.update(_publish_run(comp, "r2", 50))
        comp.put("zentrack/r1/reference", b"\xc1")  # malformed: counted, kept apart
        comp.put("zentrack/r1/nonsense", _pose(0))  # unparsed key: counted, not recorded
        lg.send()  # the logger stops only once our token is gone
    sent[Keys("r1").event] = 1  # the component's done marker
    summary, err = lg.stop()

    assert summary["channels"] == sent, (summary, err)
    assert summary["seq_gaps"] == {} and summary["dropped"] == 0
    assert summary["malformed"] == {"zentrack/r1/reference": 1}
    assert summary["unparsed"] == {"zentrack/r1/nonsense": 1}
    assert summary["messages"] == sum(sent.values())
    assert summary["drain"]["no_done"] == []

    s, msgs, meta = _read(lg.out)
    counts = Counter(c.topic for c, _ in msgs)
    assert {t: n for t, n in counts.items() if not t.startswith("@")} == sent
    assert counts[LOG_MALFORMED_PREFIX + "zentrack/r1/reference"] == 1
    kinds = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values() if c.schema_id}
    assert kinds["zentrack/r1/pose"] == "zentrack.Pose"
    assert kinds["zentrack/r2/state/c1"] == "zentrack.ControllerState"
    assert {sc.encoding for sc in s.schemas.values()} == {"jsonschema"}
    # payloads as published, sequence = seq, publish_time = stamp, log_time = wall clock
    by_topic: dict[str, list] = {}
    for c, m in msgs:
        by_topic.setdefault(c.topic, []).append(m)
    poses = by_topic["zentrack/r1/pose"]
    assert [m.sequence for m in poses] == list(range(300))
    assert [msgpack.unpackb(m.data)["seq"] for m in poses] == list(range(300))
    assert poses[10].publish_time == stamp_ns(10 * 0.1)
    assert abs(poses[0].log_time / 1e9 - time.time()) < 120
    assert json.loads(meta[LOG_METADATA_RUN]["scenario"]) == scenario
    for key in ("zentrack_version", "zenoh_version", "python_version", "host", "start_time"):
        assert meta[LOG_METADATA_RUN][key], key
    assert json.loads(meta[LOG_METADATA_LOGGER]["dropped"]) == 0


@pytest.mark.integration
def test_drain_waits_for_components(tmp_path: Path, router: str, client) -> None:
    """SIGINT the logger while a component is still up: everything the component publishes
    before its liveliness token goes is still recorded."""

    lg = LoggerProc(client, router, tmp_path / "run.mcap", "--drain-timeout", "30")
    lg.wait_ready()
    with component(router) as comp:
        sent = _publish_run(comp, "r1", 20)
        lg.send()
        sent.update(_publish_run(comp, "r2", 40))  # published after the logger was told to stop
    summary, _ = lg.stop()
    assert summary["channels"] == {**sent, Keys("r1").event: 1}
    assert summary["drain"]["remaining"] == [] and summary["drain"]["no_done"] == []


@pytest.mark.integration
def test_drain_grace_without_done(tmp_path: Path, router: str, client) -> None:
    """A component that never says done (a crash): its data in flight when its token went
    still arrive within the grace period; the log notes it."""
    lg = LoggerProc(client, router, tmp_path / "run.mcap", "--drain-grace", "2")
    lg.wait_ready()
    with component(router, done=False) as comp:
        sent = _publish_run(comp, "r1", 300)
        lg.send()
    summary, err = lg.stop()
    assert summary["channels"] == sent, (summary, err)
    assert summary["drain"]["no_done"] == [Keys("r1").alive("sim", "r1")], (summary, err)


@pytest.mark.integration
def test_drain_timeout(tmp_path: Path, router: str, client) -> None:
    token = client.liveliness().declare_token(Keys("r1").alive("controller", "stuck"))
    lg = LoggerProc(client, router, tmp_path / "run.mcap", "--drain-timeout", "0.3")
    lg.wait_ready()
    t = time.monotonic()
    summary, err = lg.stop()
    assert time.monotonic() - t < 20
    assert summary["drain"]["remaining"] == [Keys("r1").alive("controller", "stuck")]
    assert "drain timed out" in err
    token.undeclare()


@pytest.mark.integration
def test_overflow_is_counted_exactly(tmp_path: Path, router: str, client) -> None:
    """A tiny queue and a slowed writer: published = recorded + dropped, per key, and every
    drop shows up as a seq gap in the file."""
    lg = LoggerProc(
        client, router, tmp_path / "run.mcap", "--queue-size", "8", "--write-delay", "0.002"
    )
    lg.wait_ready()
    with component(router) as comp:
        sent = _publish_run(comp, "r1", 400)
        lg.send()
    summary, err = lg.stop()
    assert summary["dropped"] > 0, summary
    assert "logger queue full" in err  # logged, never silent
    for key, n in sent.items():
        dropped = summary["dropped_per_key"].get(key, 0)
        assert summary["channels"].get(key, 0) + dropped == n, key
    _, msgs, meta = _read(lg.out)
    assert len(msgs) == summary["messages"] == sum(sent.values()) + 1 - summary["dropped"]
    for key, n in sent.items():
        seqs = sorted(m.sequence for c, m in msgs if c.topic == key)
        assert len(seqs) == summary["channels"].get(key, 0)
        if seqs:  # drops inside a channel are seq gaps; at its head or tail they are not
            inside = summary["seq_gaps"].get(key, 0)
            assert inside + seqs[0] + (n - 1 - seqs[-1]) == n - len(seqs), key
    assert json.loads(meta[LOG_METADATA_LOGGER]["dropped"]) == summary["dropped"]


@pytest.mark.integration
def test_no_sample_is_lost_when_the_token_overtakes_the_data(
    tmp_path: Path, router: str, client
) -> None:
    """Whole accounting when a component's token deletion overtakes its data.  The deletion
    travels at Zenoh's control priority, the data at data priority: while the component's
    link is held (a relay that stops reading, small socket buffers), its run waits in its
    session's transmit queue, and the deletion queued after it is sent first.  With
    ``--drain-grace 0`` the logger ends its drain the moment it sees the token gone.  Before
    components synced with the loggers ahead of their token's deletion, the samples still
    queued were then neither recorded nor counted (what a slow machine did in CI past the
    default 0.5 s grace: 208 of 400 poses); now the token goes only once every logger has
    taken the component's samples, so its ``done`` comes first and nothing is lost."""
    lg = LoggerProc(
        client,
        router,
        tmp_path / "run.mcap",
        "--queue-size", "8", "--write-delay", "0.002", "--drain-grace", "0",
    )  # fmt: skip
    lg.wait_ready()
    relay = HoldingRelay(router)
    ready, go, published = threading.Event(), threading.Event(), threading.Event()
    sent: dict[str, int] = {}

    def run() -> None:
        with component(relay.endpoint, on_done=published.set, sndbuf=4096) as comp:
            ready.set()
            go.wait(30)
            relay.hold()
            sent.update(_publish_run(comp, "r1", 100))

    th = threading.Thread(target=run)
    th.start()
    try:
        assert ready.wait(30)
        lg.send()  # draining: it waits for the component's token (or its done) from now on
        go.set()
        published.wait(10.0)  # bounded: the puts block once the transmit queue is full
    finally:
        go.set()
        relay.release()
    th.join(30)
    summary, _ = lg.stop()
    relay.close()
    assert sent and published.is_set()
    for key, n in sent.items():
        got = summary["channels"].get(key, 0) + summary["dropped_per_key"].get(key, 0)
        assert got == n, (key, got, n, summary["drain"])
    _, msgs, _ = _read(lg.out)
    assert len(msgs) == sum(sent.values()) + 1 - summary["dropped"], summary["drain"]
    assert summary["drain"]["no_done"] == []  # the done marker came before the deletion


class HoldingRelay:
    """A TCP relay 127.0.0.1:port → a router that can stop reading from its client (``hold``)
    until ``release``: the client's writes back up into its own transmit queue (its socket
    buffers are small), where Zenoh's priorities reorder them."""

    def __init__(self, target: str) -> None:
        host, port = target.removeprefix("tcp/").rsplit(":", 1)
        self.target = (host, int(port))
        self.srv = socket.socket()
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # accepted ones inherit
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.endpoint = f"tcp/127.0.0.1:{self.srv.getsockname()[1]}"
        self.flowing = threading.Event()
        self.flowing.set()
        self.closed = threading.Event()
        self.socks: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        with contextlib.suppress(OSError):
            while not self.closed.is_set():
                inner, _ = self.srv.accept()
                outer = socket.create_connection(self.target)
                self.socks += [inner, outer]
                for a, b, gate in ((inner, outer, self.flowing), (outer, inner, None)):
                    threading.Thread(target=self._pump, args=(a, b, gate), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, gate) -> None:
        with contextlib.suppress(OSError):
            while not self.closed.is_set():
                if gate is not None:
                    gate.wait()
                data = src.recv(4096)
                if not data:
                    break
                dst.sendall(data)
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)

    def hold(self) -> None:
        self.flowing.clear()

    def release(self) -> None:
        self.flowing.set()

    def close(self) -> None:
        self.closed.set()
        self.flowing.set()
        for sk in (self.srv, *self.socks):
            with contextlib.suppress(OSError):
                sk.close()


@pytest.mark.integration
def test_sigkill_then_recover(tmp_path: Path, router: str, client) -> None:
    """SIGKILL mid-run: the file has no summary/footer; ``zentrack recover`` rewrites every
    message of its complete chunks into a valid file."""
    out = tmp_path / "broken.mcap"
    lg = LoggerProc(client, router, out, "--flush-interval", "0.01", "--chunk-size", "4096")
    lg.wait_ready()
    with component(router, done=False) as comp:
        sent = _publish_run(comp, "r1", 500)
    # wait until the logger has flushed chunks covering the whole run
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # poll the file, not a sleep-to-synchronise
        n = _count_complete(out)
        if n == sum(sent.values()):
            break
        time.sleep(0.05)
    lg.stop(signal.SIGKILL)
    with open(out, "rb") as f, pytest.raises(Exception):  # noqa: B017 - the file is cut short
        list(make_reader(f, validate_crcs=True).iter_messages())
    complete = _count_complete(out)
    assert complete > 0
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run(
        [ZENTRACK, "recover", str(out), str(fixed)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    s, msgs, meta = _read(fixed)
    assert len(msgs) == complete == sum(sent.values())
    assert s.statistics.message_count == complete
    assert LOG_METADATA_RUN in meta
    counts = Counter(c.topic for c, _ in msgs)
    assert dict(counts) == sent


@pytest.mark.integration
def test_sigkill_mid_stream_then_recover(tmp_path: Path, router: str, client) -> None:
    """SIGKILL while samples are still flowing: the recovered file holds exactly the messages
    of the complete chunks — for each key a gap-free prefix of what was published."""
    import zenoh

    out = tmp_path / "broken.mcap"
    lg = LoggerProc(client, router, out, "--flush-interval", "0.02", "--chunk-size", "2048")
    lg.wait_ready()
    stop = threading.Event()
    comp = zenoh.open(_conf("client", connect=[router]))
    wait_matching(comp, Keys("r1").pose)
    pub = comp.declare_publisher(Keys("r1").pose, congestion_control=zenoh.CongestionControl.BLOCK)

    def run() -> None:
        i = 0
        while not stop.is_set():
            pub.put(_pose(i))
            i += 1
            if i % 50 == 0:
                stop.wait(0.005)  # pace the publisher (~10k/s), not a synchronisation

    th = threading.Thread(target=run)
    th.start()
    try:
        deadline = time.monotonic() + 30
        while _count_complete(out) < 1000 and time.monotonic() < deadline:
            time.sleep(0.02)  # polling the file for chunks, bounded
        lg.stop(signal.SIGKILL)
    finally:
        stop.set()
        th.join()
        comp.close()
    complete = _count_complete(out)
    assert complete >= 1000
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run(
        [ZENTRACK, "recover", str(out), str(fixed)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    _, msgs, _ = _read(fixed)
    assert len(msgs) == complete
    assert [m.sequence for _, m in msgs] == list(range(complete))


def _count_complete(path: Path) -> int:
    from zentrack.analysis.recover import scan

    return scan(path).messages


def publish_at_rate(session, rate: float, seconds: float, robots: int = 4) -> dict[str, int]:
    """Publish Pose messages round-robin on ``robots`` keys at ``rate`` messages/s (paced on
    the monotonic clock, in bursts of 1 ms); returns the count per key."""
    import zenoh

    keys = [Keys(f"r{i}").pose for i in range(robots)]
    pubs = [
        session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK) for k in keys
    ]
    total = int(rate * seconds)
    t0 = time.monotonic()
    for i in range(total):
        if i % 20 == 0:
            delay = t0 + i / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing the publisher, not synchronising with the logger
        j = i % robots
        seq = i // robots
        pubs[j].put(_pose(seq, stamp=seq * 0.001))
    elapsed = time.monotonic() - t0
    for p in pubs:
        p.undeclare()
    counts = {k: len(range(j, total, robots)) for j, k in enumerate(keys)}
    publish_at_rate.elapsed = elapsed  # type: ignore[attr-defined]
    return counts


@pytest.mark.integration
@pytest.mark.skipif(os.environ.get("ZENTRACK_BENCH") != "1", reason="slow: set ZENTRACK_BENCH=1")
def test_rate_20k_per_s(tmp_path: Path, router: str, client) -> None:
    """20,000 messages/s for 5 s on loopback: nothing dropped, or every drop counted."""
    lg = LoggerProc(client, router, tmp_path / "run.mcap")
    lg.wait_ready()
    with component(router) as comp:
        sent = publish_at_rate(comp, rate=20_000, seconds=5.0)
        lg.send()
    summary, _ = lg.stop()
    print(
        f"published {sum(sent.values())} in {publish_at_rate.elapsed:.2f} s; "
        f"recorded {summary['messages']}, dropped {summary['dropped']}, "
        f"queue high water {summary['queue_high_water']}"
    )
    for key, n in sent.items():
        assert summary["channels"].get(key, 0) + summary["dropped_per_key"].get(key, 0) == n
    assert summary["seq_gaps"] == {} or summary["dropped"] > 0


def test_split_flags_from_the_scenario_and_bad_ones_fail_at_start(tmp_path: Path) -> None:
    """``[logging]`` becomes the logger's flags (none by default); a bad bound fails at start,
    naming the field or the flag."""
    from zentrack.components.kinds import config_or_args
    from zentrack.components.logger import LoggerConfig, build_parser, config_of_args, split_of
    from zentrack.config.scenario import ScenarioError, load_scenario
    from zentrack.deploy.launch.children import Children

    repo = Path(__file__).resolve().parent.parent
    circle = repo / "deploy" / "paper_circle.toml"

    def logger_config(*over: str) -> LoggerConfig:
        sc = load_scenario(circle, over)
        argv = Children(sc, tmp_path, "tcp/127.0.0.1:7447").build()[0].argv
        cfg, args = config_or_args(build_parser(), argv[1:], LoggerConfig)
        assert cfg is not None and args is None, argv  # the launcher gives one JSON argument
        return cfg

    plain = logger_config()
    assert plain.split_size is None and plain.split_duration is None
    cfg = logger_config("logging.split_size_mb=0.5", "logging.split_duration_s=600")
    assert split_of(cfg) == Split(max_bytes=500_000, max_seconds=600.0)
    assert split_of(plain) == Split()
    flags = ["--out", "x.mcap", "--split-size", "0.5", "--split-duration", "600"]
    assert split_of(config_of_args(build_parser().parse_args(flags))) == split_of(cfg)
    with pytest.raises(ScenarioError, match=r"logging\.split_size_mb"):
        load_scenario(circle, ["logging.split_size_mb=0"])
    for flag, value in (("--split-size", "0"), ("--split-duration", "nan")):
        r = subprocess.run(
            [ZENTRACK, "logger", "--out", str(tmp_path / "x.mcap"), flag, value],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2 and f"argument {flag}" in r.stderr, r.stderr
        assert not (tmp_path / "x.mcap").exists()
