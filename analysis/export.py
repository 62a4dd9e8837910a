"""``zentrack export RUN.mcap|RUN_DIR [MORE.mcap …] --json OUT.mcap``: the log with JSON messages
(Foxglove, any tool that reads MCAP + JSON Schema without a msgpack decoder).

The files of one run (a run folder, the pieces of a split) go into one OUT file, in the order
they were written (analysis/pieces.py), one channel per key.

Every data channel is rewritten with ``message_encoding = "json"`` and the same JSON Schema
(``jsonschema``); each message is the msgpack map as received, as a JSON object (every field,
including unknown extra ones; binary values as base64 strings).  Messages that do not pass the
wire contract's strict decoding and the ``@malformed/…`` channels are left out and counted.
log/publish time and sequence are kept; metadata records are copied, plus ``zentrack.export``.
"""

from __future__ import annotations

import base64
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgpack
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from zentrack.analysis.log import NotALog, data_key, foreign_channel, no_messages
from zentrack.analysis.pieces import Piece, run_files
from zentrack.messages.wire import (
    LOG_MALFORMED_PREFIX,
    LOG_METADATA_RUN,
    LOG_PROFILE,
    TOPIC_TYPES,
    WireError,
    decode,
)
from zentrack.options import (
    Parser,
    add_json_out_alias,
    add_out,
    examples,
    existing,
    fail,
    out_or_alias,
)

EXPORT_METADATA = "zentrack.export"


def _default(x: Any) -> Any:
    if isinstance(x, bytes | bytearray | memoryview):
        return base64.b64encode(bytes(x)).decode()
    raise TypeError(type(x).__name__)


def export_json(src: str | Path | Sequence[str | Path], dst: str | Path) -> dict[str, Any]:
    """Rewrite ``src`` (msgpack channels: a file, a run folder or the files of one run) as
    ``dst`` (JSON channels); returns the counts.  Metadata records: every one of a single
    file; of several, the first file's run record and a ``zentrack.export`` listing them.
    Raises :class:`~zentrack.analysis.mcapread.NotALog` for input that is not MCAP or holds
    no zentrack message; ``dst`` is written through a temporary file (a failed export leaves
    no OUT and an existing one as it was)."""
    sources = [src] if isinstance(src, str | Path) else list(src)
    pieces = run_files(sources)
    for p in pieces:
        if Path(p.path).resolve() == Path(dst).resolve():
            raise ValueError("export: OUT must differ from the input file")
        if not p.complete:
            raise ValueError(f"{p.path} is cut short: zentrack recover it first")
    tmp = Path(dst).with_name(Path(dst).name + ".tmp")  # OUT appears whole, or not at all
    try:
        info = _export(pieces, tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, dst)
    return info


def _export(pieces: Sequence[Piece], dst: str | Path) -> dict[str, Any]:
    foreign: dict[str, bool] = {}
    malformed = 0
    with open(dst, "wb") as out:
        w = Writer(
            out,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        w.start(profile=LOG_PROFILE, library="zentrack export")
        schema_ids: dict[tuple[str, str, bytes], int] = {}
        topic_ids: dict[str, int] = {}
        written = skipped = 0
        for i, piece in enumerate(pieces):
            with open(piece.path, "rb") as f:
                reader = make_reader(f)
                metas = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
                f.seek(0)
                reader = make_reader(f)
                if len(pieces) == 1:
                    for name, md in metas:
                        w.add_metadata(name, md)
                elif i == 0:
                    for name, md in metas:
                        if name == LOG_METADATA_RUN:
                            w.add_metadata(name, md)
                channel_ids: dict[int, int | None] = {}
                channel_cls: dict[int, Any] = {}
                for schema, ch, msg in reader.iter_messages(log_time_order=False):
                    cid = channel_ids.get(ch.id, -1)
                    if cid == -1:
                        cid, cls = _channel(w, schema, ch, piece.prefix, schema_ids, topic_ids)
                        channel_ids[ch.id] = cid
                        channel_cls[ch.id] = cls
                    if cid is None:
                        if ch.topic.startswith(LOG_MALFORMED_PREFIX):
                            malformed += 1
                        else:
                            foreign[ch.topic] = foreign_channel(
                                ch.topic, ch.message_encoding, piece.prefix
                            )
                        skipped += 1
                        continue
                    try:
                        decode(channel_cls[ch.id], msg.data)  # strict: the contract holds
                        doc = msgpack.unpackb(msg.data, raw=False)
                        data = json.dumps(doc, allow_nan=False, default=_default).encode()
                    except (WireError, ValueError, TypeError):
                        skipped += 1
                        continue
                    w.add_message(cid, msg.log_time, data, msg.publish_time, msg.sequence)
                    written += 1
        if not topic_ids and not malformed:
            raise no_messages([p.path for p in pieces], foreign)
        names = [str(p.path) for p in pieces]
        info: dict[str, Any] = {
            "source": names[0] if len(names) == 1 else names,
            "messages": written,
            "skipped": skipped,
        }
        w.add_metadata(EXPORT_METADATA, {k: json.dumps(v) for k, v in info.items()})
        w.finish()
    return info


def _channel(
    w: Writer,
    schema: Any,
    ch: Any,
    prefix: str,
    schema_ids: dict[tuple[str, str, bytes], int],
    topic_ids: dict[str, int],
) -> tuple[int | None, Any]:
    """The output channel of an input channel (one per topic) and its message type; None for
    the channels that are not zentrack data channels (``analysis.log.data_key``)."""
    pk = data_key(ch.topic, ch.message_encoding, prefix)
    if pk is None or schema is None:
        return None, None
    cls = TOPIC_TYPES[pk.topic]
    skey = (schema.name, schema.encoding, bytes(schema.data))
    if skey not in schema_ids:
        schema_ids[skey] = w.register_schema(schema.name, schema.encoding, schema.data)
    if ch.topic not in topic_ids:
        topic_ids[ch.topic] = w.register_channel(
            ch.topic, "json", schema_ids[skey], metadata=dict(ch.metadata)
        )
    return topic_ids[ch.topic], cls


PROG = "zentrack export"
DESCRIPTION = """\
Rewrite a log with JSON-encoded messages (for Foxglove, or any tool that reads
MCAP + JSON Schema without a msgpack decoder): one channel per key, every
message as received; messages that fail the wire contract's strict decoding
are left out and counted.  The files of one run go into one --out file.
Details: docs/logging.md."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog=PROG,
        description=DESCRIPTION,
        epilog=examples(
            "zentrack export runs/hotswap-20260101-120000 --out hotswap.json.mcap",
            "zentrack export run.mcap run.1.mcap --out /tmp/run-json.mcap",
        ),
    )
    ap.add_argument(
        "log",
        nargs="+",
        help="a zentrack MCAP log (msgpack channels), a run folder, or the files of one run",
    )
    add_out(ap, "OUT.mcap", "the MCAP file to write, its channels JSON-encoded")
    add_json_out_alias(ap)  # the old --json OUT.mcap
    args = ap.parse_args(argv)
    out = out_or_alias(args, ap.prog)
    if out is None:
        ap.error("the following arguments are required: --out")
    for p in args.log:
        existing(PROG, p)
    try:
        info = export_json(args.log, out)
    except NotALog as e:
        fail(PROG, str(e))
    except Exception as e:
        print(f"zentrack export: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(
        f"exported {info['messages']} messages to {out} (JSON)"
        + (f", skipped {info['skipped']} malformed" if info["skipped"] else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
