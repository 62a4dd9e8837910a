"""``zentrack recover BROKEN.mcap OUT.mcap``: rescue a log cut short (SIGKILL, power loss).

A logger that dies without finishing its file leaves the data section without ``DataEnd``,
summary and footer, usually with a partly written last chunk.  The logger closes a chunk and
flushes the file every ``--flush-interval`` (1 s by default), so everything but the last
interval is in complete chunks.  This command reads the records in order with the mcap
library's stream reader (which needs no summary), validating every chunk's CRC, stops at the
first record that is cut short (a complete chunk that fails its CRC or does not decompress is
skipped and counted), and rewrites every schema, channel, metadata
record and message before that point into a new, fully indexed file (zstd chunks, CRCs, a
``zentrack.recovered`` metadata record saying what was kept).  A file that is not broken is
copied the same way (a no-op rewrite).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from zentrack.analysis.mcapread import require_mcap
from zentrack.options import Parser, examples, fail

RECOVERED_METADATA = "zentrack.recovered"


@dataclass
class ScanResult:
    """What the intact part of a log holds."""

    messages: int = 0
    chunks: int = 0
    complete: bool = False  # footer reached: the file was finished properly
    bad_chunks: int = 0  # complete chunks whose CRC or compression failed (skipped)
    error: str = ""
    records: list[Any] = field(default_factory=list, repr=False)


def scan(path: str | Path, keep: bool = False) -> ScanResult:
    """Read the records of a (possibly truncated) MCAP file up to the last intact chunk."""
    res = ScanResult()
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=False)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except Exception as e:  # truncated record, bad magic, …: the intact part ends here
                res.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
                break
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception as e:  # framing intact, content bad: skip this chunk only
                    res.bad_chunks += 1
                    res.error = f"chunk {res.chunks + res.bad_chunks}: {type(e).__name__}: {e}"
                    continue
                res.chunks += 1
                res.messages += sum(isinstance(r, Message) for r in inner)
                if keep:
                    res.records.extend(inner)
                continue
            if isinstance(rec, Message):
                res.messages += 1
            if isinstance(rec, Footer):
                res.complete = True
            if isinstance(rec, DataEnd):
                # the summary repeats schemas/channels/metadata: nothing more to keep
                if keep:
                    res.records.append(rec)
                continue
            if keep:
                res.records.append(rec)
    return res


def recover(src: str | Path, dst: str | Path) -> dict[str, Any]:
    """Rewrite the intact part of ``src`` into a finished MCAP file ``dst``; raises
    :class:`~zentrack.analysis.mcapread.NotALog` (a ValueError) for a file without the MCAP
    magic."""
    if Path(src).resolve() == Path(dst).resolve():
        raise ValueError("recover: OUT must differ from the input file")
    require_mcap(src)  # a file that never was MCAP: nothing to recover, no OUT written
    res = scan(src, keep=True)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    n = 0
    in_summary = False
    header_profile, header_library = "", ""
    from mcap.records import Header

    with open(dst, "wb") as f:
        w = None
        for rec in res.records:
            if isinstance(rec, Header):
                header_profile, header_library = rec.profile, rec.library
                continue
            if w is None:
                w = _writer(f, header_profile, header_library)
            if isinstance(rec, DataEnd):
                in_summary = True
                continue
            if in_summary:
                continue
            if isinstance(rec, Schema):
                if rec.id not in schema_ids:
                    schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in channel_ids:
                    channel_ids[rec.id] = w.register_channel(
                        rec.topic,
                        rec.message_encoding,
                        schema_ids.get(rec.schema_id, 0),
                        metadata=dict(rec.metadata),
                    )
            elif isinstance(rec, Message):
                cid = channel_ids.get(rec.channel_id)
                if cid is None:
                    continue  # a message before its channel: not a valid file, not ours
                w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                n += 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
        if w is None:
            w = _writer(f, "", "")
        info = {
            "source": str(src),
            "messages": n,
            "chunks": res.chunks,
            "source_complete": res.complete,
            "bad_chunks": res.bad_chunks,
            "stopped_at": res.error,
        }
        w.add_metadata(RECOVERED_METADATA, {k: json.dumps(v) for k, v in info.items()})
        w.finish()
    return info


def _writer(f: Any, profile: str, library: str) -> Writer:
    w = Writer(
        f,
        compression=CompressionType.ZSTD,
        index_types=IndexType.ALL,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    w.start(profile=profile, library=library or "zentrack recover")
    return w


DESCRIPTION = """\
Rescue a log cut short (the logger killed, power lost): the records read in
order up to the first one cut short (a complete chunk that fails its CRC is
skipped and counted), rewritten into a new, fully indexed file.  A complete
file is copied the same way.  Details: docs/logging.md."""


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog="zentrack recover",
        description=DESCRIPTION,
        epilog=examples("zentrack recover runs/killed/run.mcap runs/killed/recovered.mcap"),
    )
    ap.add_argument("broken", help="the MCAP file cut short")
    ap.add_argument("out", help="the recovered MCAP file to write")
    args = ap.parse_args(argv)
    try:
        info = recover(args.broken, args.out)
    except (OSError, ValueError) as e:
        fail("zentrack recover", str(e))
    state = "was complete" if info["source_complete"] else f"cut short ({info['stopped_at']})"
    if info["bad_chunks"]:
        state += f"; skipped {info['bad_chunks']} corrupt chunk(s)"
    print(
        f"recovered {info['messages']} messages from {info['chunks']} complete chunks "
        f"of {args.broken} ({state}) into {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
