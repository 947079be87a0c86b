"""Recorder: an observer that writes every record of a run to an MCAP log as it happens.

One channel per topic, JSON messages (:mod:`coarseframe.serialize`) with a JSON Schema, so
Foxglove opens the log as it is. The log is written incrementally and made durable (chunk
closed, file flushed and fsync'ed) after every record on a :data:`FLUSH_TOPICS` topic, and at
least every ``flush_interval`` seconds otherwise: a process killed at any moment leaves a
log that holds every branch point, fold, stop, error and configuration record announced
before the kill.

The recorder never steers the algorithm: a record it cannot encode is logged and skipped. A
write failure (disk full, file size limit) stops the recording, leaving the log readable up
to its last flush; by default that is logged and the run goes on, and with
``stop_run_on_failure=True`` (what the CLI uses) the recorder ends the run by raising
:class:`~coarseframe.log.format.LogWriteFailed`, since simulating on for a log that cannot
hold the results loses them silently. While open, the log file holds an exclusive lock
(``flock``), so two recorders never write one file.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import math
import os
import signal
import stat
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import attrs
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from coarseframe import serialize
from coarseframe.errors import check_range
from coarseframe.log.format import (
    FORMAT_RECORD,
    FORMAT_VERSION,
    MESSAGE_ENCODING,
    PROFILE,
    SCHEMA_ENCODING,
    LogError,
    LogWriteFailed,
    schema_name,
)
from coarseframe.observe import check_topic

log = logging.getLogger(__name__)

FLUSH_TOPICS = frozenset({"config", "branch_point", "special_point", "stop", "error",
                          "sweep"})
"""Topics whose records are on disk before :meth:`Recorder.notify` returns."""


def _version() -> str:
    try:
        return metadata.version("coarseframe")
    except metadata.PackageNotFoundError:
        return "unknown"


def topic_schema(topic: str, classes: Iterable[type]) -> dict[str, Any]:
    """The JSON Schema of a topic's channel: an object tagged ``__type__`` whose properties
    are those of every class the topic carries (a property the classes disagree on is left
    out, so the schema holds for each of them)."""
    classes = list(dict.fromkeys(classes))
    properties: dict[str, Any] = {}
    conflicts: set[str] = set()
    for cls in classes:
        for name, schema in serialize.json_schema_for(cls)["properties"].items():
            if name == serialize.TYPE_KEY:
                continue
            if properties.setdefault(name, schema) != schema:
                conflicts.add(name)
    tags = [serialize.type_tag(cls) for cls in classes]
    return {
        "$schema": serialize.JSON_SCHEMA_DRAFT,
        "title": schema_name(topic),
        "description": (f"coarseframe {topic!r} records, one of: {', '.join(tags)} "
                        "(named by __type__)" if tags else f"coarseframe {topic!r} records"),
        "type": "object",
        "properties": {serialize.TYPE_KEY: {"type": "string"},
                       **{k: v for k, v in properties.items() if k not in conflicts}},
        "required": [serialize.TYPE_KEY] if tags else [],
    }


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Ctrl-C held back until the block is done (in the main thread, where Python raises
    it): a KeyboardInterrupt inside the MCAP writer would leave half a record in the file,
    and the summary and footer that :meth:`Recorder.close` writes after it would make the
    log unreadable from there. The signal is then handled as it would have been."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is None):  # None: not Python's to restore
        yield
        return
    caught: list[tuple[int, Any]] = []
    previous = signal.signal(signal.SIGINT, lambda *received: caught.append(received))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught and callable(previous):
            previous(*caught[0])
        elif caught and previous == signal.SIG_DFL:
            signal.raise_signal(signal.SIGINT)


class Recorder:
    """Writes every ``(topic, record)`` it is notified of to an MCAP log.

    Attach it like any observer (``CoarseTimestepper(model, observers=[recorder])``) and close
    it (or use it as a context manager) to write the log's summary and footer; a log that was
    never closed is still readable up to its last flush.

    :param path: the log file; created, or (with ``overwrite``) overwritten if it exists.
    :param topic_classes: the record classes a topic will carry, so its channel schema lists
        all their fields; the class of a topic's first record is always included. Any valid
        topic name may be given (a plugin's own topics too).
    :param chunk_size: bytes of messages buffered before a chunk is written out.
    :param flush_interval: seconds after which any record makes the recorder flush.
    :param overwrite: replace an existing file (False: an existing file is an error).
    :param stop_run_on_failure: raise :class:`~coarseframe.log.format.LogWriteFailed` out of
        :meth:`notify` when the log cannot be written, to end the run (False: log it and go on).
    :raises LogError: if the file cannot be created or written, exists and ``overwrite`` is
        False, or is being written by another recorder (another process's run).
    """

    def __init__(self, path: str | os.PathLike[str], *,
                 topic_classes: Mapping[str, Iterable[type]] | None = None,
                 chunk_size: int = 64 * 1024, flush_interval: float = 2.0,
                 overwrite: bool = True, stop_run_on_failure: bool = False) -> None:
        check_range("chunk_size", chunk_size, 1, math.inf)
        check_range("flush_interval", flush_interval, 0.0, math.inf)
        self._topic_classes = {_known_topic(topic, "topic_classes"): tuple(classes)
                               for topic, classes in (topic_classes or {}).items()}
        not_attrs = [repr(c) for cs in self._topic_classes.values() for c in cs
                     if not (isinstance(c, type) and attrs.has(c))]
        if not_attrs:
            raise LogError(f"topic_classes must list attrs classes, got {', '.join(not_attrs)}")
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self.stop_run_on_failure = bool(stop_run_on_failure)
        self.written = 0
        """Records accepted so far (each has the MCAP sequence number 1, 2, ...)."""
        self.flushed = 0
        """Records known to be on disk: a crash from now on loses none of them."""
        self.failed = False
        self.error: str | None = None
        """Why writing failed (one line), once :attr:`failed`."""
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, dict[str, Any]] = {}
        self._dropped = 0
        self._file = _open_locked(self.path, overwrite=overwrite)  # closed by close()
        self._writer: Writer | None = Writer(self._file, chunk_size=int(chunk_size),
                                             compression=CompressionType.ZSTD)
        try:
            self._writer.start(profile=PROFILE, library=f"coarseframe {_version()}; "
                                                        f"{LIBRARY_IDENTIFIER}")
            self._writer.add_metadata(FORMAT_RECORD, {
                "format_version": str(FORMAT_VERSION),
                "coarseframe_version": _version(),
                "created": datetime.now(UTC).isoformat(timespec="seconds"),
            })
            self._flush()
        except OSError as exc:
            self._writer = None
            self._close_file()
            raise LogError(f"cannot write log file {str(path)!r}: {exc.strerror or exc}") from None

    def __repr__(self) -> str:
        return f"Recorder({str(self.path)!r})"

    @property
    def closed(self) -> bool:
        return self._file.closed

    def register_topic(self, topic: str, schema: Mapping[str, Any]) -> None:
        """Give a topic (a plugin's own, typically) an explicit JSON Schema for its channel,
        instead of the one built from its records' classes. Call before its first record.

        The schema must be a JSON object schema (``"type": "object"``) that Foxglove can read:
        see :func:`coarseframe.serialize.json_schema_for` for the rules.

        :raises LogError: the topic name is invalid, already has a channel, or the schema is
            not a JSON-encodable object schema.
        """
        _known_topic(topic, "register_topic")
        if not isinstance(schema, Mapping) or schema.get("type") != "object":
            raise LogError(f"register_topic({topic!r}): the schema must be a JSON Schema of an "
                           f"object ({{'type': 'object', ...}}), got {schema!r:.80}")
        try:
            json.dumps(schema, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise LogError(f"register_topic({topic!r}): the schema is not JSON: {exc}") from None
        with self._lock:
            if topic in self._channels:
                raise LogError(f"register_topic({topic!r}): the topic already has a channel "
                               "(register it before its first record)")
            self._schemas[topic] = dict(schema)

    # -- the observer ------------------------------------------------------------------------
    def notify(self, topic: str, record: Any) -> None:
        """Write one record. Failures are logged, not raised, except a write failure with
        ``stop_run_on_failure`` (:class:`~coarseframe.log.format.LogWriteFailed`)."""
        with self._lock:
            if self._writer is None:
                self._drop(topic)
                return
            try:
                check_topic(topic)
            except ValueError as exc:
                log.error("%r: record not written: %s", self, exc)
                return
            try:
                data = serialize.dumps(record)
            except Exception:  # an unencodable record is skipped; the rest of the log goes on
                log.exception("%r: could not encode a %s record of type %s; skipped", self,
                              topic, type(record).__qualname__)
                return
            try:
                with _interrupts_held():
                    self._write(topic, record, data)
            except Exception as exc:  # the file is unusable: stop writing
                self._fail("writing", exc)
        if self.failed and self.stop_run_on_failure:
            raise self.failure()

    def flush(self) -> None:
        """Put every record so far on disk now (the recorder also does this by itself)."""
        with self._lock:
            if self._writer is not None:
                try:
                    self._flush()
                except Exception as exc:
                    self._fail("flushing", exc)

    def failure(self) -> LogWriteFailed:
        """The exception that says the log failed (for a caller that checks :attr:`failed`)."""
        return LogWriteFailed(str(self.path), self.error or "unknown error", self.flushed,
                              self.written)

    def close(self) -> None:
        """Write the summary and footer and close the file; safe to call twice."""
        with self._lock:
            if not self._file.closed:
                with _interrupts_held():
                    self._finish()
            if self._dropped:
                log.warning("%r: %d record(s) arrived after the log stopped and were not "
                            "written", self, self._dropped)
                self._dropped = 0

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------
    def _write(self, topic: str, record: Any, data: bytes) -> None:
        assert self._writer is not None
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self._register(topic, record)
        now = time.time_ns()
        self._writer.add_message(channel, log_time=now, data=data, publish_time=now,
                                 sequence=self.written + 1)
        self.written += 1
        if topic in FLUSH_TOPICS or time.monotonic() - self._last_flush >= self.flush_interval:
            self._flush()

    def _register(self, topic: str, record: Any) -> int:
        assert self._writer is not None
        explicit = self._schemas.get(topic)
        if explicit is None:
            classes = list(self._topic_classes.get(topic, ()))
            if attrs.has(type(record)):
                classes.append(type(record))
            explicit = topic_schema(topic, classes)
        schema = json.dumps(explicit).encode("utf-8")
        schema_id = self._writer.register_schema(schema_name(topic), SCHEMA_ENCODING, schema)
        return self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id)

    def _flush(self) -> None:
        assert self._writer is not None
        self._writer.flush()
        os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()
        self.flushed = self.written

    def _finish(self) -> None:
        try:
            if self._writer is not None:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
                self.flushed = self.written
        except Exception as exc:
            self._fail("finishing", exc)
        finally:
            self._writer = None
            self._close_file()

    def _fail(self, action: str, exc: BaseException) -> None:
        self.error = _describe(exc)
        # with stop_run_on_failure the exception raised out of the run says it instead
        log.log(logging.DEBUG if self.stop_run_on_failure else logging.ERROR,
                "%r: %s failed; recording stopped (%s). The log stays readable up to record "
                "%d of %d", self, action, self.error, self.flushed, self.written)
        log.debug("%r: the write failure", self, exc_info=exc)
        self.failed = True
        self._writer = None
        self._close_file()

    def _drop(self, topic: str) -> None:
        if not self._dropped:
            log.warning("%r %s: %s record not written (further ones are counted)", self,
                        "stopped after a write failure" if self.failed else "is closed", topic)
        self._dropped += 1

    def _close_file(self) -> None:
        try:
            self._file.close()
        except OSError:  # the buffer could not be written either; the intact prefix remains
            log.debug("%r: closing the file failed", self, exc_info=True)


def _known_topic(topic: str, where: str) -> str:
    try:
        return check_topic(topic)
    except ValueError as exc:
        raise LogError(f"{where}: {exc}") from None


def _describe(exc: BaseException) -> str:
    """One line for an I/O failure: ``File too large (EFBIG)``."""
    if isinstance(exc, OSError) and exc.errno is not None:
        name = errno.errorcode.get(exc.errno, str(exc.errno))
        return f"{exc.strerror or os.strerror(exc.errno)} ({name})"
    return f"{type(exc).__name__}: {exc}"


def _open_locked(path: Path, *, overwrite: bool) -> Any:
    """The log file opened for writing under an exclusive ``flock``, emptied only once the
    lock is held (so a second writer can never truncate the log a first one is writing)."""
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
    if not overwrite:
        flags |= os.O_EXCL
    try:
        fd = os.open(path, flags, 0o666)
    except FileExistsError:
        raise LogError(f"log file {str(path)!r} exists; refusing to overwrite it (--force "
                       "replaces it)") from None
    except OSError as exc:
        raise LogError(f"cannot create log file {str(path)!r}: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise LogError(f"log file {str(path)!r} is being written by another run (it is "
                       "locked); choose another path") from None
    except OSError:
        pass  # a file system without flock (some network mounts): write unlocked
    try:
        if stat.S_ISREG(os.fstat(fd).st_mode):
            os.ftruncate(fd, 0)
        return os.fdopen(fd, "wb")
    except OSError as exc:
        os.close(fd)
        raise LogError(f"cannot create log file {str(path)!r}: {exc.strerror or exc}") from None
