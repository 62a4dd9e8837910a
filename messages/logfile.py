"""The MCAP log format of zentrack: its one writer (:class:`McapLog`) and what the logger
process, the analysis and the benchmarks share about it (the light stamp/seq read, the run
metadata).  Layout: docs/logging.md; the reader is ``zentrack.analysis.log.read_log``.

Below both the logger process (``components/logger.py``) and the analysis: neither imports
the other for the file format.
"""

from __future__ import annotations

import json
import math
import platform
import socket
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import IO, Any

import msgpack
from mcap.writer import CompressionType, IndexType, Writer

from zentrack.messages.wire import (
    DEFAULT_PREFIX,
    LOG_MALFORMED_ENCODING,
    LOG_MALFORMED_PREFIX,
    LOG_MESSAGE_ENCODING,
    LOG_METADATA_LOGGER,
    LOG_METADATA_RUN,
    LOG_PROFILE,
    LOG_SCHEMA_ENCODING,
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


def _light_decode(payload: bytes) -> tuple[float, int, dict[str, Any]] | None:
    try:
        data = msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            max_str_len=64 * 1024,
            max_bin_len=64 * 1024,
            max_array_len=1024,
            max_map_len=256,
        )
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
    return stamp, seq, data


def stamp_ns(stamp: float) -> int:
    """A stamp (s) as MCAP ``publish_time`` (ns, clamped to uint64)."""
    if not stamp > 0:
        return 0
    if not stamp < U64_MAX / 1e9:  # a finite stamp can still overflow (1e300 s → inf ns)
        return U64_MAX
    ns = round(stamp * 1e9)
    return min(max(ns, 0), U64_MAX)


@dataclass
class ChannelStats:
    channel_id: int
    parsed: ParsedKey | None
    count: int = 0
    bytes: int = 0
    #: last seq per publisher: the key, or for ``event`` (several publishers) Event.source
    last_seq: dict[str, int] = field(default_factory=dict)
    #: sum of the seq jumps > 1 (messages missing between consecutive recorded ones)
    seq_gaps: int = 0
    #: times seq did not increase (a restarted or second publisher on the key)
    seq_back: int = 0


@dataclass
class McapLog:
    """The zentrack MCAP writer: one channel per key (created on its first sample), payloads
    stored exactly as received, ``log_time`` = receive time, ``publish_time`` = stamp,
    ``sequence`` = seq mod 2³²; zstd chunks, all indexes, chunk and data-section CRCs.

    ``flush_interval`` (s, None = never) closes the current chunk and flushes the file at that
    period, bounding what a SIGKILL can lose (see ``zentrack recover``)."""

    out: str | IO[bytes]
    prefix: str = DEFAULT_PREFIX
    metadata: Mapping[str, str] = field(default_factory=dict)
    chunk_size: int = 1024 * 1024
    flush_interval: float | None = 1.0

    def __post_init__(self) -> None:
        check_prefix(self.prefix)
        if isinstance(self.out, str):
            self._stream: IO[bytes] = open(self.out, "wb")  # noqa: SIM115 - closed in close()
            self._own_stream = True
        else:
            self._stream = self.out
            self._own_stream = False
        self._writer = Writer(
            self._stream,
            chunk_size=self.chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile=LOG_PROFILE, library=f"zentrack {_version()}")
        self._writer.add_metadata(LOG_METADATA_RUN, dict(self.metadata))
        self._writer.flush()
        self._stream.flush()
        self.channels: dict[str, ChannelStats] = {}
        self._parsed: dict[str, ParsedKey | None] = {}
        self._schemas: dict[str, int] = {}
        self.unparsed: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self._malformed_channels: dict[str, int] = {}
        self.messages = 0
        self.bytes = 0
        self._last_flush = time.monotonic()
        self.closed = False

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
        ch = ChannelStats(cid, parsed)
        self.channels[key] = ch
        return ch

    def write(self, log_ns: int, key: str, payload: bytes) -> bool:
        """Record one sample; returns False when it was not put on a data channel (a key that
        does not parse is counted in ``unparsed``; a payload without stamp/seq goes to the
        ``@malformed/<key>`` channel and is counted in ``malformed``)."""
        parsed = self._parse(key)
        if parsed is None:
            _bump(self.unparsed, key)
            return False
        ss = _light_decode(payload)
        if ss is None:
            self._write_malformed(log_ns, key, payload)
            return False
        stamp, seq, data = ss
        ch = self._channel(key, parsed)
        self._writer.add_message(ch.channel_id, log_ns, payload, stamp_ns(stamp), seq % U32)
        n = len(payload)
        ch.count += 1
        ch.bytes += n
        pub = key
        if parsed.topic == TOPIC_EVENT:
            src = data.get("source")
            pub = src if isinstance(src, str) else ""
        last = ch.last_seq.get(pub)
        if last is not None:
            if seq > last + 1:
                ch.seq_gaps += seq - last - 1
            elif seq <= last:
                ch.seq_back += 1
        if last is not None or len(ch.last_seq) < MAX_COUNTED_KEYS:
            ch.last_seq[pub] = seq
        self.messages += 1
        self.bytes += n
        return True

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

    # -- closing ------------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        return {
            "messages": self.messages,
            "bytes": self.bytes,
            "channels": {k: c.count for k, c in self.channels.items()},
            "seq_gaps": {k: c.seq_gaps for k, c in self.channels.items() if c.seq_gaps},
            "seq_back": {k: c.seq_back for k, c in self.channels.items() if c.seq_back},
            "malformed": dict(self.malformed),
            "unparsed": dict(self.unparsed),
        }

    def close(self, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Write the logger's counts as a Metadata record, the summary section and the footer."""
        if self.closed:
            return self.stats()
        self.closed = True
        st = {**self.stats(), **(extra or {})}
        try:
            self._writer.add_metadata(
                LOG_METADATA_LOGGER, {k: json.dumps(v, sort_keys=True) for k, v in st.items()}
            )
            self._writer.finish()
            self._stream.flush()
        finally:
            if self._own_stream:
                self._stream.close()
        return st


def _version() -> str:
    try:
        from zentrack import __version__

        return __version__
    except Exception:  # pragma: no cover
        return "unknown"


def run_metadata(
    prefix: str, name: str, scenario_json: str | None, argv: list[str] | None = None
) -> dict[str, str]:
    """The ``zentrack.run`` Metadata record (all values are strings, as MCAP wants)."""
    try:
        import zenoh

        zenoh_version = getattr(zenoh, "__version__", "") or _dist_version("eclipse-zenoh")
    except Exception:  # pragma: no cover
        zenoh_version = ""
    now = time.time_ns()
    meta = {
        "zentrack_version": _version(),
        "wire_version": str(WIRE_VERSION),
        "zenoh_version": zenoh_version,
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
    try:
        from importlib.metadata import version

        return version(dist)
    except Exception:
        return ""
