"""The MCAP log format of zentrack: its one writer (:class:`McapLog`) and what the logger
process, the analysis and the benchmarks share about it (the light stamp/seq read, the run
metadata).  Layout: docs/logging.md; the reader is ``zentrack.analysis.log.read_log``.

Below both the logger process (``components/logger.py``) and the analysis: neither imports
the other for the file format.

Why one file of ~600 lines: it is the log format in one place (the architecture issue asks for
exactly that) — the writer's hot path, the channel/schema bookkeeping, the light stamp/seq
read and the pieces of a split log (:class:`Split`, :func:`piece_path`, the ``zentrack.piece``
record) are one layout and change together.  The MCAP bytes themselves (chunks, indexes,
summary, CRCs) are ``messages/mcapwriter.py``; the reader side is ``analysis/mcapread.py`` (and
``analysis/pieces.py``: which files make one run).
"""

from __future__ import annotations

import importlib
import json
import math
import os
import platform
import re
import socket
import sys
import time
from array import array
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from typing import IO, Any, Union

import msgpack
import msgspec

from zentrack import __version__
from zentrack.messages.mcapwriter import MESSAGE_HEAD, OP_MESSAGE, ChunkedMcap
from zentrack.messages.wire import (
    DEFAULT_PREFIX,
    LOG_MALFORMED_ENCODING,
    LOG_MALFORMED_PREFIX,
    LOG_MESSAGE_ENCODING,
    LOG_METADATA_LOGGER,
    LOG_METADATA_PIECE,
    LOG_METADATA_RUN,
    LOG_PROFILE,
    LOG_SCHEMA_ENCODING,
    MESSAGE_TYPES,
    TOPIC_EVENT,
    TOPIC_TYPES,
    WIRE_VERSION,
    ParsedKey,
    WireError,
    check_prefix,
    json_schema,
    parse_key,
    schema_name,
)

#: distinct keys remembered for counting (unparsed keys, drops); beyond that they pool here
OTHER_KEY = "<other>"
MAX_COUNTED_KEYS = 1024
#: at most this many malformed-sample channels; beyond, malformed samples are only counted
MAX_MALFORMED_CHANNELS = 64
U32 = 2**32
U64_MAX = 2**64 - 1


def _bump(counts: dict[str, int], key: str, n: int = 1) -> None:
    if key not in counts and len(counts) >= MAX_COUNTED_KEYS:
        key = OTHER_KEY
    counts[key] = counts.get(key, 0) + n


def stamp_seq(payload: bytes) -> tuple[float, int] | None:
    """``(stamp, seq)`` of a msgpack payload, or None when it is not a map with a finite
    numeric ``stamp`` and an integer ``seq`` (only what the log needs is decoded; full strict
    validation is the reader's job)."""
    r = _light_decode(payload)
    return None if r is None else (r[0], r[1])


#: what the light read accepts, decided by msgpack-python's unpacker (the reference rule)
_UNPACK_CAPS: dict[str, Any] = {
    "raw": False,
    "strict_map_key": True,
    "max_str_len": 64 * 1024,
    "max_bin_len": 64 * 1024,
    "max_array_len": 1024,
    "max_map_len": 256,
}


def _light_decode_msgpack(payload: bytes) -> tuple[float, int, Any] | None:
    """The reference rule: ``(stamp, seq, source)`` when the payload unpacks (msgpack-python,
    string map keys, v1's size caps) to a map whose ``stamp`` is a finite int or float (not a
    bool) and whose ``seq`` is an int (not a bool); ``source`` is that map's ``source`` (or
    None).  Anything else: None."""
    try:
        data = msgpack.unpackb(payload, **_UNPACK_CAPS)
    except Exception:
        return None
    if not isinstance(data, dict):
        return None
    stamp, seq = data.get("stamp"), data.get("seq")
    if isinstance(stamp, bool) or not isinstance(stamp, int | float):
        return None
    if isinstance(seq, bool) or not isinstance(seq, int):
        return None
    stamp = float(stamp)
    if not math.isfinite(stamp):
        return None
    return stamp, seq, data.get("source")


# The fast path: one msgspec decode into a Struct holding ``stamp``/``seq`` and every other
# field name of the v1 messages, each typed as a scalar or a flat list/map of scalars, unknown
# fields forbidden.  When it succeeds, the payload is a msgpack map with string keys whose
# every value was decoded (strings UTF-8-checked, nested maps with string keys) — so
# msgpack-python would unpack it too, to the same stamp/seq/source, as long as it is too short
# to break a size cap (the same bound as in wire.decode).  Anything the fast path does not
# take (an unknown field, a bin value, a nested container, a wrong type, a long payload, not
# msgpack) is decided by the reference rule: the acceptance is exactly the reference's.
_Scalar = Union[None, bool, int, float, str]  # noqa: UP007 - msgspec needs a runtime Union
_Value = Union[None, bool, int, float, str, dict[str, _Scalar], list[_Scalar]]  # noqa: UP007


def _light_decoder(fields: Iterable[str]) -> Any:
    """The fast path's decode function for maps whose fields are among ``fields``."""
    light = msgspec.defstruct(
        "_Light",
        [("stamp", Union[int, float]), ("seq", int)]  # noqa: UP007
        + [(f, _Value, None) for f in sorted(set(fields) - {"stamp", "seq"})],
        forbid_unknown_fields=True,
    )
    return msgspec.msgpack.Decoder(light).decode


#: any v1 message; per topic (fewer fields, a cheaper decode) in :data:`_TOPIC_DECODE`
_LIGHT_DECODE = _light_decoder(f for c in MESSAGE_TYPES.values() for f in c.__struct_fields__)
_TOPIC_DECODE = {t: _light_decoder(c.__struct_fields__) for t, c in TOPIC_TYPES.items()}
#: shorter payloads cannot break a size cap (a 257-entry map takes >= 517 bytes)
_FAST_MAX_SIZE = 517


def _light_decode(payload: bytes, decode: Any = _LIGHT_DECODE) -> tuple[float, int, Any] | None:
    """``(stamp, seq, source)`` or None, exactly as :func:`_light_decode_msgpack` decides
    (``decode``: a :func:`_light_decoder`; which fields it knows changes only the speed)."""
    if len(payload) < _FAST_MAX_SIZE:
        try:
            m: Any = decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError):
            pass
        else:
            stamp = float(m.stamp)
            if stamp - stamp != 0.0:  # nan or ±inf
                return None
            return stamp, m.seq, getattr(m, "source", None)
    return _light_decode_msgpack(payload)


def stamp_ns(stamp: float) -> int:
    """A stamp (s) as MCAP ``publish_time`` (ns, clamped to uint64)."""
    if not stamp > 0:
        return 0
    if not stamp < U64_MAX / 1e9:  # a finite stamp can still overflow (1e300 s → inf ns)
        return U64_MAX
    ns = round(stamp * 1e9)
    return min(max(ns, 0), U64_MAX)


@dataclass(slots=True)
class ChannelStats:
    channel_id: int
    parsed: ParsedKey | None
    count: int = 0
    bytes: int = 0
    #: last seq of the key's one publisher (not for ``event``)
    last: int | None = None
    #: ``event`` (several publishers): last seq per Event.source
    last_seq: dict[str, int] = field(default_factory=dict)
    #: sum of the seq jumps > 1 (messages missing between consecutive recorded ones)
    seq_gaps: int = 0
    #: times seq did not increase (a restarted or second publisher on the key)
    seq_back: int = 0
    #: an ``event`` channel: seq is counted per Event.source
    event: bool = False
    #: the light decode for the channel's message type
    decode: Any = _LIGHT_DECODE


# ---------------------------------------------------------------------------------------------
# long sessions: one run in several files (the pure rules; McapLog applies them)
# ---------------------------------------------------------------------------------------------

#: a log time no message reaches: no duration bound
NEVER_NS = 2**64


@dataclass(frozen=True)
class Split:
    """When the logger closes its file and goes on in the next piece (``--split-size``,
    ``--split-duration``; both None: one file).  A piece is closed at a chunk boundary: before
    the first message logged ``max_seconds`` or more after the piece's first one, or before
    the first message after a chunk that brought the file to ``max_bytes`` (so a piece exceeds
    ``max_bytes`` by less than one compressed chunk and its summary)."""

    max_bytes: int | None = None
    max_seconds: float | None = None

    def __post_init__(self) -> None:
        if self.max_bytes is not None and self.max_bytes <= 0:
            raise ValueError(f"split size must be > 0 bytes, got {self.max_bytes}")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise ValueError(f"split duration must be > 0 s, got {self.max_seconds}")

    @property
    def on(self) -> bool:
        return self.max_bytes is not None or self.max_seconds is not None

    def deadline(self, first_ns: int) -> int:
        """The log time (ns) from which a message goes to the next piece, for a piece whose
        first message was logged at ``first_ns``."""
        if self.max_seconds is None:
            return NEVER_NS
        return first_ns + round(self.max_seconds * 1e9)

    def full(self, size: int) -> bool:
        """True when a piece of ``size`` bytes (written so far) is to be closed."""
        return self.max_bytes is not None and size >= self.max_bytes


#: ``<base>[.<restart>][.p<piece>].mcap``: ``run.mcap``, ``run.p001.mcap`` (a split), ``run.2.mcap``
#: (the launcher's restarted logger), ``run.2.p001.mcap``
PIECE_NAME = re.compile(r"^(?P<base>[^.]+)(?:\.(?P<restart>\d+))?(?:\.p(?P<piece>\d+))?\.mcap$")


def piece_path(first: str, piece: int) -> str:
    """The file of piece ``piece`` of a log started as ``first``: piece 0 is ``first`` itself
    (a run that never splits is the one file it always was), piece k ``<first>.p<k>.mcap``
    (``run.p001.mcap``; three digits or more, so one logger's pieces sort in order)."""
    if piece == 0:
        return first
    root, ext = os.path.splitext(first)
    return f"{root}.p{piece:03d}{ext or '.mcap'}"


def parse_piece_name(name: str) -> tuple[str, int, int] | None:
    """``(base, restart, piece)`` of a log file's name (0 where the name has no such part), or
    None for a name the logger and the launcher never make."""
    m = PIECE_NAME.match(name)
    if m is None:
        return None
    return m["base"], int(m["restart"] or 0), int(m["piece"] or 0)


def run_id(run: Mapping[str, str]) -> str:
    """The run a log belongs to, from its ``zentrack.run`` record: every logger of one launch
    (a restarted one too) is given the same ``scenario`` (the launcher's metadata.json, with
    its run folder and start time), so that identifies the run; a logger without one is a run
    of its own (host, prefix, logger name, start time)."""
    text = run.get("scenario")
    if text:
        digest: str = _sha256(text.encode()).hexdigest()
        return "scenario:" + digest[:16]
    parts = (run.get(k, "") for k in ("host", "prefix", "logger", "start_time_ns"))
    return "logger:" + "/".join(parts)


def _sha256(data: bytes) -> Any:
    """SHA-256 of ``data`` (``hashlib.sha256``'s digest), from CPython's built-in module where
    there is one: ``hashlib`` loads OpenSSL's libcrypto, +3.6 MB of resident memory in the
    logger (docs/performance.md 7), for one digest per file."""
    for name in ("_sha256", "_sha2", "hashlib"):  # CPython 3.11, 3.12+, any other Python
        try:
            return importlib.import_module(name).sha256(data)
        except (ImportError, AttributeError):  # pragma: no cover - not this Python's
            continue
    raise ImportError("no sha256")  # pragma: no cover


@dataclass
class McapLog:
    """The zentrack MCAP writer: one channel per key (created on its first sample), payloads
    stored exactly as received, ``log_time`` = receive time, ``publish_time`` = stamp,
    ``sequence`` = seq mod 2³²; zstd chunks, all indexes, chunk and data-section CRCs.

    ``flush_interval`` (s, None = never) closes the current chunk and flushes the file at that
    period, bounding what a SIGKILL can lose (see ``zentrack recover``).

    ``split`` (a file path ``out`` only): a long session goes on in pieces (:class:`Split`,
    :func:`piece_path`), each a complete MCAP file with every schema and channel (the same
    ids), the ``zentrack.run`` record, a ``zentrack.piece`` record (run, piece index) and, at
    its end, the ``zentrack.logger`` counts so far; the counts (and seq tracking) run on
    across pieces."""

    out: str | IO[bytes]
    prefix: str = DEFAULT_PREFIX
    metadata: Mapping[str, str] = field(default_factory=dict)
    chunk_size: int = 256 * 1024
    flush_interval: float | None = 1.0
    split: Split = field(default_factory=Split)

    def __post_init__(self) -> None:
        check_prefix(self.prefix)
        if self.split.on and not isinstance(self.out, str):
            raise ValueError("a split log needs a file path (it opens a file per piece)")
        #: the files written so far (the open one last)
        self.paths: list[str] = []
        self.piece = 0
        self._run_id = run_id(self.metadata)
        self.channels: dict[str, ChannelStats] = {}
        self._open(None)
        self._parsed: dict[str, ParsedKey | None] = {}
        self._schemas: dict[str, int] = {}
        self.unparsed: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self._malformed_channels: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self.closed = False

    # -- pieces -------------------------------------------------------------------------------

    def _open(self, previous: ChunkedMcap | None) -> None:
        """Start piece ``self.piece``: its file, header, run and piece records, and (after the
        first piece) every schema and channel of the previous one, with the same ids."""
        if isinstance(self.out, str):
            path = piece_path(self.out, self.piece)
            self._stream: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in _finish_piece()
            self._own_stream = True
            self.paths.append(path)
        else:
            self._stream = self.out
            self._own_stream = False
        w = self._writer = ChunkedMcap(
            self._stream, self.chunk_size, LOG_PROFILE, f"zentrack {_version()}"
        )
        w.add_metadata(LOG_METADATA_RUN, dict(self.metadata))
        prev = os.path.basename(self.paths[-2]) if len(self.paths) > 1 else ""
        w.add_metadata(
            LOG_METADATA_PIECE, {"run": self._run_id, "piece": str(self.piece), "previous": prev}
        )
        if previous is not None:
            for sc in previous.schemas:
                w.register_schema(sc.name, sc.encoding, sc.data)
            for ch in previous.channels:
                w.register_channel(ch.topic, ch.message_encoding, ch.schema_id, ch.metadata)
        self._stream.flush()
        #: data messages before this piece
        self._before = self.messages
        #: a data message logged at or after this time (ns) goes to :meth:`_at_roll` first:
        #: 0 for the first one of a duration-bounded log, and once the piece is full
        self._roll_ns = 0 if self.split.max_seconds is not None else NEVER_NS

    def _at_roll(self, log_ns: int) -> None:
        """A data message logged at ``log_ns`` >= ``_roll_ns``: unless it is the piece's first
        (its duration starts), the piece is over (duration reached, or the file full) and the
        message starts the next one."""
        if self.messages > self._before:
            self._next_piece()
        self._roll_ns = self.split.deadline(log_ns)

    def _check_size(self) -> None:
        """At a chunk boundary: a full piece ends before the next data message."""
        if self.split.max_bytes is not None and self.split.full(self._stream.tell()):
            self._roll_ns = 0

    def _next_piece(self) -> None:
        w = self._writer
        self._finish_piece(self.stats())
        self.piece += 1
        self._open(w)

    def _finish_piece(self, counts: Mapping[str, Any]) -> None:
        """The open chunk, the counts so far as the ``zentrack.logger`` record, the summary."""
        try:
            self._writer.add_metadata(
                LOG_METADATA_LOGGER, {k: json.dumps(v, sort_keys=True) for k, v in counts.items()}
            )
            self._writer.finish()
            self._stream.flush()
        finally:
            if self._own_stream:
                self._stream.close()

    # -- writing ------------------------------------------------------------------------------

    def _schema_id(self, kind: type) -> int:
        name = schema_name(kind)
        sid = self._schemas.get(name)
        if sid is None:
            data = json.dumps(json_schema(kind), sort_keys=True).encode()
            sid = self._writer.register_schema(name, LOG_SCHEMA_ENCODING, data)
            self._schemas[name] = sid
        return sid

    def _parse(self, key: str) -> ParsedKey | None:
        """``parse_key`` with a cache (None: not a v1 data key)."""
        try:
            return self._parsed[key]
        except KeyError:
            pass
        try:
            parsed: ParsedKey | None = parse_key(key, self.prefix)
        except WireError:
            parsed = None
        if len(self._parsed) < 4 * MAX_COUNTED_KEYS:
            self._parsed[key] = parsed
        return parsed

    def _channel(self, key: str, parsed: ParsedKey) -> ChannelStats:
        ch = self.channels.get(key)
        if ch is not None:
            return ch
        kind = TOPIC_TYPES[parsed.topic]
        meta = {
            "robot": parsed.robot,
            "topic": parsed.topic,
            "type": kind.KIND,
            "wire_version": str(WIRE_VERSION),
        }
        if parsed.controller is not None:
            meta["controller"] = parsed.controller
        cid = self._writer.register_channel(
            key, LOG_MESSAGE_ENCODING, self._schema_id(kind), metadata=meta
        )
        ch = ChannelStats(
            cid, parsed, event=parsed.topic == TOPIC_EVENT, decode=_TOPIC_DECODE[parsed.topic]
        )
        self.channels[key] = ch
        return ch

    def write(self, log_ns: int, key: str, payload: bytes) -> bool:
        """Record one sample; returns False when it was not put on a data channel (a key that
        does not parse is counted in ``unparsed``; a payload without stamp/seq goes to the
        ``@malformed/<key>`` channel and is counted in ``malformed``).

        The logger's hot path: one dict lookup for the key's channel, one msgspec decode of
        stamp/seq (:func:`_light_decode`), and the MCAP message record appended to the open
        chunk inline (:meth:`ChunkedMcap.add_message` is the same, as a method)."""
        ch = self.channels.get(key)
        if ch is None:
            return self._write_first(log_ns, key, payload)
        ss = _light_decode(payload, ch.decode)
        if ss is None:
            self._write_malformed(log_ns, key, payload)
            return False
        if log_ns >= self._roll_ns:
            self._at_roll(log_ns)
        stamp, seq, src = ss
        n = len(payload)
        w = self._writer
        cid = ch.channel_id
        buf = w.buf
        idx = w.index.get(cid)
        if idx is None:
            idx = w.index[cid] = array("Q")
        idx.append(log_ns)
        idx.append(len(buf))
        buf += MESSAGE_HEAD(
            OP_MESSAGE,
            22 + n,
            cid,
            seq % U32,
            log_ns,
            round(stamp * 1e9) if 0.0 < stamp < 1e10 else stamp_ns(stamp),
        )
        buf += payload
        ch.count += 1
        ch.bytes += n
        if ch.event:
            self._event_seq(ch, src if isinstance(src, str) else "", seq)
        else:
            last = ch.last
            if last is not None:
                if seq > last + 1:
                    ch.seq_gaps += seq - last - 1
                elif seq <= last:
                    ch.seq_back += 1
            ch.last = seq
        if len(buf) > w.chunk_size:
            w.finish_chunk()
            self._check_size()
        return True

    def _write_first(self, log_ns: int, key: str, payload: bytes) -> bool:
        """:meth:`write` for a key without a channel yet: parse it (or count it unparsed),
        create the channel on its first well-formed sample."""
        parsed = self._parse(key)
        if parsed is None:
            _bump(self.unparsed, key)
            return False
        if _light_decode(payload) is None:
            self._write_malformed(log_ns, key, payload)
            return False
        self._channel(key, parsed)
        return self.write(log_ns, key, payload)

    @staticmethod
    def _event_seq(ch: ChannelStats, pub: str, seq: int) -> None:
        """Seq accounting on an ``event`` channel: per publisher (Event.source)."""
        last = ch.last_seq.get(pub)
        if last is not None:
            if seq > last + 1:
                ch.seq_gaps += seq - last - 1
            elif seq <= last:
                ch.seq_back += 1
        if last is not None or len(ch.last_seq) < MAX_COUNTED_KEYS:
            ch.last_seq[pub] = seq

    def _write_malformed(self, log_ns: int, key: str, payload: bytes) -> None:
        _bump(self.malformed, key)
        cid = self._malformed_channels.get(key)
        if cid is None:
            if len(self._malformed_channels) >= MAX_MALFORMED_CHANNELS:
                return
            cid = self._writer.register_channel(
                LOG_MALFORMED_PREFIX + key, LOG_MALFORMED_ENCODING, 0, metadata={"key": key}
            )
            self._malformed_channels[key] = cid
        self._writer.add_message(cid, log_ns, payload, log_ns, 0)

    def maybe_flush(self, now: float | None = None) -> None:
        """Close the chunk and flush the file if ``flush_interval`` has passed."""
        if self.flush_interval is None:
            return
        now = time.monotonic() if now is None else now
        if now - self._last_flush >= self.flush_interval:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        self._writer.flush()
        self._stream.flush()
        self._check_size()

    @property
    def messages(self) -> int:
        """Messages recorded on data channels."""
        return sum(c.count for c in self.channels.values())

    # -- closing ------------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        return {
            "messages": self.messages,
            "bytes": sum(c.bytes for c in self.channels.values()),
            "channels": {k: c.count for k, c in self.channels.items()},
            "seq_gaps": {k: c.seq_gaps for k, c in self.channels.items() if c.seq_gaps},
            "seq_back": {k: c.seq_back for k, c in self.channels.items() if c.seq_back},
            "malformed": dict(self.malformed),
            "unparsed": dict(self.unparsed),
            "pieces": self.piece + 1,
        }

    def close(self, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Write the logger's counts as a Metadata record, the summary section and the footer."""
        if self.closed:
            return self.stats()
        self.closed = True
        st = {**self.stats(), **(extra or {})}
        self._finish_piece(st)
        return st


def _version() -> str:
    try:
        return __version__
    except Exception:  # pragma: no cover
        return "unknown"


def run_metadata(
    prefix: str, name: str, scenario_json: str | None, argv: list[str] | None = None
) -> dict[str, str]:
    """The ``zentrack.run`` Metadata record (all values are strings, as MCAP wants)."""
    now = time.time_ns()
    meta = {
        "zentrack_version": _version(),
        "wire_version": str(WIRE_VERSION),
        "zenoh_version": _dist_version("eclipse-zenoh"),
        "mcap_version": _dist_version("mcap"),
        "python_version": platform.python_version(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "start_time": datetime.fromtimestamp(now / 1e9, UTC).isoformat(),
        "start_time_ns": str(now),
        "prefix": prefix,
        "logger": name,
        "argv": json.dumps(list(sys.argv if argv is None else argv)),
    }
    if scenario_json is not None:
        meta["scenario"] = scenario_json
    return meta


def _dist_version(dist: str) -> str:
    """The installed version of a distribution ("" when it is not installed).

    ``importlib.metadata`` (with the ``email`` package it loads) adds ~2 MB to the logger's
    resident memory, measured: docs/performance.md 7."""
    try:
        return version(dist)
    except PackageNotFoundError:
        return ""
