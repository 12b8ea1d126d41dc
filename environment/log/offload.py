"""The hub's run log, written by a process of its own: the log off the tick's path.

Encoding a run log (JSON, MCAP records and indexes, the digest, zstd) cost the hub
about a third of its CPU at 30 robots (~90 records a tick), on the thread that also
sends the observations and closes the tick. :class:`OffloadedRecorder` has the
:class:`~swarm.environment.log.recorder.Recorder` interface the hub uses (``write``,
``write_many``, ``add_metadata``, ``digest``, ``close``) and hands each call, packed
with msgpack, to a writer process (``python -m swarm.environment.log.offload PATH``)
that runs a real Recorder: the same messages and metadata
(tests/integration/test_log_offload.py). The hub pays one ``packb`` and one pipe
write per tick; decisions travel compact (swarm.environment.log.records.expand). The
writer reads the pipe ``BATCH_S`` apart, so a tick's write wakes no process, and it
encodes several ticks at once.

- **Bounded, nothing lost**: the pipe holds at most ``PIPE_BYTES``; a writer that falls
  behind blocks the hub's next write (the run slows down, and its host verdict says so),
  it never drops a record, and no queue grows without bound.
- **Crash-safe**: the writer ignores SIGINT and SIGTERM (a Ctrl-C reaches the whole
  process group) and ends when the hub closes the log or when its end of the pipe
  closes: a hub that is killed leaves a log with everything it had handed over, and a
  footer.
- **Errors** of the writer (a full disk, a record it cannot encode) come back to the hub
  at the next call that waits for an answer (``digest``, ``close``) as the exception the
  in-process recorder would have raised at once; a writer that died is
  :class:`LogWriterError`, with its exit code.

Imports msgpack, the log's records and the standard library; the writer side, the
recorder (mcap, orjson).
"""

from __future__ import annotations

import builtins
import contextlib
import fcntl
import os
import signal
import struct
import subprocess
import sys
import time

import msgpack

from swarm.environment.log.records import expand

PIPE_BYTES = 1 << 20  # what the pipe holds before the hub waits for the writer
BATCH_S = 0.05  # the writer's pause between two reads of the pipe
_F_SETPIPE_SZ = 1031  # Linux fcntl
_LENGTH = struct.Struct("<I")
_ERRORS = (OSError, ValueError, TypeError)  # what the recorder raises, raised again in the hub


class LogWriterError(RuntimeError):
    """The log's writer process is gone, or answered what it should not."""


def _error_class(name: str) -> type[Exception]:
    """The built-in exception ``name`` (FileNotFoundError, ...) if the recorder may raise it."""
    found = getattr(builtins, name, None)
    if isinstance(found, type) and issubclass(found, _ERRORS):
        return found
    return LogWriterError


def _default(value):
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays, as the recorder
    if tolist is None:
        raise TypeError(f"cannot log a {type(value).__name__}: {value!r}")
    return tolist()


def _pack(frame) -> bytes:
    body = msgpack.packb(frame, default=_default, use_bin_type=True)
    return _LENGTH.pack(len(body)) + body


def _read_exactly(stream, size: int) -> bytes | None:
    data = stream.read(size)
    return data if data is not None and len(data) == size else None


def _read_frame(stream):
    head = _read_exactly(stream, _LENGTH.size)
    if head is None:
        return None
    body = _read_exactly(stream, _LENGTH.unpack(head)[0])
    if body is None:
        return None
    return msgpack.unpackb(body, raw=False, strict_map_key=False)


class OffloadedRecorder:
    """A Recorder in another process (see the module's docstring). ``path`` and
    ``metadata`` as Recorder's; opening the file fails here, as Recorder's would."""

    def __init__(self, path: str | os.PathLike, *, metadata: dict | None = None) -> None:
        self.path = os.fspath(path)
        self._closed = False
        command = [sys.executable, "-m", "swarm.environment.log.offload", self.path]
        self._proc = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True
        )
        with contextlib.suppress(OSError):  # a smaller pipe only means earlier waits
            fcntl.fcntl(self._proc.stdin.fileno(), _F_SETPIPE_SZ, PIPE_BYTES)
        try:
            self._ask(["open", dict(metadata or {})])
        except BaseException:
            self._end()
            raise

    def write(
        self,
        topic: str,
        message: dict,
        *,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        schema: str | None = None,
    ) -> None:
        self._send(["write", topic, message, log_time_ns, publish_time_ns, schema])

    def write_many(self, records) -> None:
        """As Recorder.write_many; ``records`` may be reused once this returns."""
        items = list(records)
        try:
            frame = _pack(["many", items])
        except (OverflowError, TypeError):  # integers past 64 bits, or not encodable: here
            from swarm.environment.log.recorder import _encode

            items = [(topic, _encode(body), t) for topic, body, t in expand(items)]
            frame = _pack(["many", items])
        self._send_packed(frame)

    def add_metadata(self, name: str, data: dict) -> None:
        self._send(["metadata", name, dict(data)])

    def digest(self) -> dict:
        return self._ask(["digest"])

    def flush(self) -> None:
        """Have the writer hand its open chunk to the OS now."""
        self._ask(["flush"])

    def close(self) -> None:
        """Write the summary and footer, close the file, end the writer; idempotent."""
        if self._closed:
            return
        try:
            self._ask(["close"])
        finally:
            self._end()

    def __enter__(self) -> OffloadedRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _send(self, frame) -> None:
        self._send_packed(_pack(frame))

    def _send_packed(self, data: bytes) -> None:
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; open a new Recorder")
        try:
            self._proc.stdin.write(data)
            self._proc.stdin.flush()
        except (BrokenPipeError, ValueError) as err:
            raise self._gone() from err

    def _ask(self, frame):
        self._send(frame)
        reply = _read_frame(self._proc.stdout)
        if reply is None:
            raise self._gone()
        status, value = reply
        if status == "ok":
            return value
        kind, text = value
        raise _error_class(kind)(text)

    def _gone(self) -> LogWriterError:
        code = self._proc.poll()
        self._end()
        return LogWriterError(
            f"the log writer of {self.path} exited (code {code}): see its error above; the "
            "log holds what it wrote ('swarm log recover' reads a torn one)"
        )

    def _end(self) -> None:
        self._closed = True
        with contextlib.suppress(OSError, ValueError):
            self._proc.stdin.close()
        try:
            self._proc.wait(30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        with contextlib.suppress(OSError, ValueError):
            self._proc.stdout.close()


# --- the writer process ----------------------------------------------------------------


def serve(path: str, requests: int, replies) -> int:
    """Run a Recorder on ``path`` for the frames read from the pipe ``requests`` (a file
    descriptor); answer on ``replies`` (a binary stream). Ends at ``close`` or at the end of
    ``requests``. Between two reads it sleeps ``BATCH_S``: the hub's writes then wake no one,
    and each read takes several ticks' frames at once."""
    from swarm.environment.log.recorder import Recorder

    frames = _Frames(requests)
    first = frames.next()
    if first is None:
        return 0
    error = None

    def answer(status, value) -> None:
        replies.write(_pack([status, value]))
        replies.flush()

    try:
        recorder = Recorder(path, metadata=first[1])
    except _ERRORS as err:
        answer("error", [type(err).__name__, str(err)])
        return 1
    answer("ok", None)
    try:
        while (frame := frames.next()) is not None:
            op = frame[0]
            if op in ("digest", "flush", "close"):
                if error is not None:
                    answer("error", error)
                    error = None
                    continue
                if op == "close":
                    recorder.close()
                    answer("ok", None)
                    return 0
                answer("ok", recorder.digest() if op == "digest" else recorder.flush())
                continue
            try:
                if op == "many":
                    recorder.write_many(frame[1])
                elif op == "write":
                    _, topic, message, log_time, publish_time, schema = frame
                    recorder.write(
                        topic, message, log_time_ns=log_time, publish_time_ns=publish_time,
                        schema=schema,
                    )  # fmt: skip
                elif op == "metadata":
                    recorder.add_metadata(frame[1], frame[2])
            except _ERRORS as err:
                print(f"log writer: {type(err).__name__}: {err}", file=sys.stderr)
                error = error or [type(err).__name__, str(err)]
    finally:
        recorder.close()  # the footer, whatever happened: a readable log
    return 0


class _Frames:
    """The frames of a pipe, read in large pieces, a pause between two reads."""

    def __init__(self, fd: int) -> None:
        self.fd, self.buffer, self.start, self.read_once = fd, bytearray(), 0, False

    def next(self):
        """The next frame; None at the end of the pipe (a torn last frame is dropped)."""
        while True:
            frame = self._take()
            if frame is not None:
                return frame
            if self.read_once:
                time.sleep(BATCH_S)
            data = os.read(self.fd, PIPE_BYTES)
            if not data:
                return None
            del self.buffer[: self.start]
            self.buffer += data
            self.start, self.read_once = 0, True

    def _take(self):
        head_end = self.start + _LENGTH.size
        if len(self.buffer) < head_end:
            return None
        end = head_end + _LENGTH.unpack_from(self.buffer, self.start)[0]
        if len(self.buffer) < end:
            return None
        self.start = end
        return msgpack.unpackb(self.buffer[head_end:end], raw=False, strict_map_key=False)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(
            "usage: python -m swarm.environment.log.offload PATH (run by the hub)", file=sys.stderr
        )
        return 2
    # the hub's Ctrl-C reaches its whole process group: this one ends with the hub's pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return serve(args[0], sys.stdin.fileno(), sys.stdout.buffer)


if __name__ == "__main__":
    sys.exit(main())
