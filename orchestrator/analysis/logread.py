"""Reading run logs back, torn ones included, and rewriting torn logs as valid files.

A run that is killed leaves an MCAP file with no summary or footer. Its complete
chunks are still readable front to back: `iter_messages` and `read_metadata` read
such a file as far as it goes (with one `TornLogWarning`), and `recover` rewrites it
as a valid indexed file. Imports no Zenoh and does no model logic.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import warnings
from collections.abc import Iterable, Iterator
from typing import IO, NamedTuple

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

_MAGIC = b"\x89MCAP0\r\n"
# Magic, header, footer, magic: the least an intact file can hold.
_MIN_INTACT_SIZE = 8 + 9 + 8 + 29 + 8
# What a file cut short raises, found by cutting a log at every byte: a record's
# length or fields read past the end (struct.error, EndOfFile), or a string cut
# inside a UTF-8 sequence.
_TORN = (EndOfFile, struct.error, UnicodeDecodeError)


class LogError(Exception):
    """A path that is not a readable MCAP run log; the message names it and what to do."""


class TornLogWarning(UserWarning):
    """A run log without its summary or footer (its run was killed); read as far as it goes."""


class LogMessage(NamedTuple):
    """One logged message, its JSON payload decoded."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: dict  # the raw JSON bytes instead, when read with decode=False


def _open(path: str | os.PathLike) -> tuple[IO[bytes], bool]:
    """Open a run log; return the file and whether it ends as an intact MCAP file does."""
    try:
        f = open(path, "rb")  # noqa: SIM115 (the caller closes it)
    except FileNotFoundError:
        raise LogError(f"{os.fspath(path)}: no such run log; check the path") from None
    except OSError as e:
        raise LogError(f"{os.fspath(path)}: cannot read the run log: {e.strerror}") from None
    size = os.fstat(f.fileno()).st_size
    if f.read(8) != _MAGIC:
        f.close()
        hint = (
            "it is empty (its run stopped before writing anything); rerun it"
            if size == 0
            else "it does not start with the MCAP magic bytes; pass a .mcap run log"
        )
        raise LogError(f"{os.fspath(path)} is not an MCAP run log: {hint}")
    intact = False
    if size >= _MIN_INTACT_SIZE:
        f.seek(-8, os.SEEK_END)
        intact = f.read(8) == _MAGIC
    f.seek(0)
    return f, intact


def iter_messages(
    path: str | os.PathLike, topics: Iterable[str] | str | None = None, *, decode: bool = True
) -> Iterator[LogMessage]:
    """Yield the log's messages in file (= write) order, only `topics` if given.

    With ``decode=False`` each message's ``data`` is its raw JSON bytes, for a
    reader that decodes only what it needs (the analysis skips most payloads).
    A torn file yields every complete message, then warns once (`TornLogWarning`).
    Raises LogError at once, before the first message, for a path that is no log.
    """
    if isinstance(topics, str):
        topics = (topics,)
    wanted = None if topics is None else frozenset(topics)
    f, intact = _open(path)
    return _iter_messages(f, intact, os.fspath(path), wanted, json.loads if decode else bytes)


def _iter_messages(
    f: IO[bytes], intact: bool, path: str, wanted: frozenset[str] | None, loads
) -> Iterator[LogMessage]:
    with f:
        if intact:
            try:
                reader = make_reader(f)
                reader.get_summary()
            except (McapError, *_TORN):
                intact = False  # ends in magic bytes but is no valid footer: read it as torn
                f.seek(0)
        if intact:
            for _, channel, message in reader.iter_messages(wanted, log_time_order=False):
                yield LogMessage(
                    channel.topic, message.log_time, message.publish_time, loads(message.data)
                )
            return
        count = 0
        found = NonSeekingReader(f).iter_messages(wanted, log_time_order=False)
        while True:
            try:  # only the reading, not the decoding, may meet the tear
                _, channel, message = next(found)
            except (StopIteration, *_TORN):
                break
            count += 1
            yield LogMessage(
                channel.topic, message.log_time, message.publish_time, loads(message.data)
            )
    what = "messages" if wanted is None else "messages on the requested topics"
    warnings.warn(
        TornLogWarning(
            f"{path} is torn (no summary or footer: its run was killed); recovered {count} "
            f"complete {what}; `swarm log recover {path} FIXED.mcap` rewrites it as a valid "
            "indexed file"
        ),
        stacklevel=2,
    )


def _records(f: IO[bytes], *, emit_chunks: bool = False) -> Iterator:
    """Every record of the file in order, stopping quietly where a torn file ends."""
    try:
        yield from StreamReader(f, emit_chunks=emit_chunks).records
    except _TORN:
        return


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """All metadata records by name (the recorder writes one, `run`); torn files too."""
    f, intact = _open(path)
    with f:
        if intact:
            try:
                return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
            except (McapError, *_TORN):
                f.seek(0)
        # Chunks are passed over undecompressed: metadata lives outside them.
        return {
            r.name: dict(r.metadata)
            for r in _records(f, emit_chunks=True)
            if isinstance(r, Metadata)
        }


def recover(src: str | os.PathLike, dst: str | os.PathLike, *, overwrite: bool = False) -> int:
    """Rewrite `src` (torn or intact) as a valid indexed MCAP file at `dst`.

    Keeps the header, schemas, channels, metadata, attachments and messages, in file
    order; returns the number of messages. Writes `dst` whole or not at all.
    """
    f, _ = _open(src)
    with f:
        if os.path.exists(dst):
            if os.path.samefile(src, dst):
                raise ValueError(
                    f"recover would write over its source {os.fspath(src)}; give another dst"
                )
            if not overwrite:
                raise FileExistsError(
                    f"{os.fspath(dst)} exists; choose another path, or pass overwrite=True "
                    "to replace it"
                )
        partial = f"{os.fspath(dst)}.partial"
        try:
            with open(partial, "wb") as out:
                count = _copy(f, out)
        except BaseException:
            with contextlib.suppress(OSError):
                os.remove(partial)
            raise
    os.replace(partial, dst)
    return count


def _copy(f: IO[bytes], out: IO[bytes]) -> int:
    writer = Writer(out, compression=CompressionType.ZSTD)
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    count = 0
    started = False
    for record in _records(f):
        if isinstance(record, Message):
            writer.add_message(
                channel_ids[record.channel_id],
                record.log_time,
                record.data,
                record.publish_time,
                record.sequence,
            )
            count += 1
        elif isinstance(record, Header):
            writer.start(profile=record.profile, library=record.library)
            started = True
        elif isinstance(record, Channel):
            # A summary section repeats schemas and channels: keep the first of each id.
            if record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids[record.schema_id],
                    dict(record.metadata),
                )
        elif isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
    if not started:
        writer.start()
    writer.finish()
    return count
