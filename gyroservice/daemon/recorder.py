"""Raw-input recorder: keep what the IMU sent, bounded in size.

Stream drivers' bytes go to ``<prefix>-<UTC start>.bin`` files exactly as
received; CAN input goes to ``<prefix>-<UTC start>.log`` files as ``candump -L``
lines (``(1700000000.123456) can0 123#DEADBEEF``, seconds zero-padded to 10 digits as candump does), which
``canplayer`` and
python-can's ``CanutilsLogReader`` read back.

Rotation: a file is closed when the next write would take it past
``max_file_mb``; byte streams are split exactly at the limit (concatenating the
files in name order gives back the stream), CAN lines are never split. After a
rotation the oldest recorder files in the directory (including those of earlier
runs; only ones it created, see Ownership) are deleted until at most ``max_files``
remain, so its own files never take more than ``max_files * max_file_mb`` MB.

Flushing: writes go through a 64 KiB buffer, flushed when it fills and at most
``flush_interval_s`` after the last flush (checked on each write), and on
rotation and close; ``fsync`` happens only on rotation and close. A crash loses
at most about ``flush_interval_s`` of data, not the disk's write bandwidth.

Aiding (``[aiding]``, docs/guide/aiding.md): the aiding frames and sentences go to a sibling
log, ``aiding-<UTC start>.log`` in the same directory, one line each with its arrival
on the IMU data clock and on the wall clock (format in :mod:`gyroservice.aiding.inputs`);
its files rotate under the same ``max_file_mb`` / ``max_files`` rule, counted apart
from the raw files (the directory holds at most twice the budget).

Ownership: every file the recorder creates (``O_EXCL``) carries gyroservice's creation mark
(an extended attribute, :data:`gyroservice.safe_io.CREATED_XATTR`: the bytes stay the raw
stream and plain ``candump -L``), and the rotation deletes only marked files: a file named
like a recording that some other program put in the directory is never deleted (the
daemon refuses to start beside one unless ``[recorder] append = true``, which hands such
files to the rotation: :func:`foreign_recordings`).

Errors: the recorder never raises into the caller for I/O problems (disk full,
directory removed, permission). It counts them in ``stats``, logs the first
and then at most one line per ``error_log_interval_s``, drops the data, and
retries opening a new file after ``retry_after_s``.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, BinaryIO, Literal

from ..file_rotation import SizeBudget
from ..safe_io import created_here, mark_created
from ..wire.candump import format_line

__all__ = [
    "RawRecorder",
    "RecorderStats",
    "aiding_recorder_factory",
    "foreign_recordings",
    "recorder_from_config",
]

log = logging.getLogger(__name__)

_BUFFER = 64 * 1024
_SPACE_ERRNOS = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)}


@dataclass
class RecorderStats:
    bytes_written: int = 0  # accepted into files (buffered or on disk)
    files_opened: int = 0
    files_deleted: int = 0
    write_errors: int = 0  # I/O errors caught (disk full, ...)
    bytes_dropped: int = 0  # data lost because of those errors

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


class RawRecorder:
    """Size-bounded, rotating recorder of raw input.

    ``kind="stream"``: call :meth:`write` with bytes. ``kind="can"``: call
    :meth:`write_can` with ``can.Message`` s (or :meth:`write_line` with
    pre-formatted candump lines). Thread-safe; use as a context manager or call
    :meth:`close`.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        max_file_mb: float = 64.0,
        max_files: int = 16,
        kind: Literal["stream", "can"] = "stream",
        prefix: str = "raw",
        channel: str = "can0",
        flush_interval_s: float = 1.0,
        retry_after_s: float = 5.0,
        error_log_interval_s: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
        wallclock: Callable[[], float] = time.time,
        adopt: bool = False,
    ) -> None:
        if kind not in ("stream", "can"):
            raise ValueError(f"kind must be 'stream' or 'can' (got {kind!r})")
        self.budget = SizeBudget.from_mb(max_file_mb, max_files)
        self.max_file_bytes = self.budget.max_file_bytes
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", prefix):
            raise ValueError(f"bad prefix {prefix!r}")
        self.directory = Path(directory)
        self.max_files = self.budget.max_files
        self.kind = kind
        self.prefix = prefix
        self.channel = channel
        self.suffix = ".bin" if kind == "stream" else ".log"
        self.flush_interval_s = float(flush_interval_s)
        self.retry_after_s = float(retry_after_s)
        self.error_log_interval_s = float(error_log_interval_s)
        self._clock = clock
        self._wallclock = wallclock
        self._name_re = _name_pattern(prefix, self.suffix)
        self.adopt = adopt  # the rotation may delete recorder-named files it did not create
        self.stats = RecorderStats()
        self._lock = threading.RLock()
        self._file: BinaryIO | None = None
        self._path: Path | None = None
        self._size = 0
        self._last_flush = clock()
        self._retry_at = 0.0
        self._last_error_log = -float("inf")
        self._errors_since_log = 0
        self._closed = False

    # ------------------------------------------------------------------ API
    @property
    def current_path(self) -> Path | None:
        return self._path

    @property
    def budget_bytes(self) -> int:
        return self.budget.budget_bytes

    def write(self, data: bytes | bytearray | memoryview) -> None:
        """Record raw bytes (stream input). I/O errors are counted and logged, never raised."""
        if not data:
            return
        try:
            self._write_bytes(bytes(data))
        except OSError as e:  # an I/O failure must not stop the input (a bug does: the daemon exits 70)
            self._error("write", e)
            self._drop(len(data))

    def _write_bytes(self, data: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            view = memoryview(data)
            while view:
                if not self._ensure_file():
                    self._drop(len(view))
                    return
                room = self.max_file_bytes - self._size
                if room <= 0:
                    self._rotate()
                    continue
                chunk = view[:room]
                if not self._write_chunk(bytes(chunk)):
                    self._drop(len(view) - len(chunk))
                    return
                view = view[len(chunk) :]
                if self._size >= self.max_file_bytes:
                    self._rotate()
            self._maybe_flush()

    def write_line(self, line: str) -> None:
        """Record one text line (a newline is added); lines are never split across files."""
        rec = (line.rstrip("\n") + "\n").encode("utf-8", "replace")
        try:
            self._write_record(rec)
        except OSError as e:
            self._error("write", e)
            self._drop(len(rec))

    def _write_record(self, rec: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            if self._file is not None and self.budget.full(self._size, len(rec)):
                self._rotate()
            if not self._ensure_file():
                self._drop(len(rec))
                return
            self._write_chunk(rec)
            self._maybe_flush()

    def write_can(self, messages: Any) -> None:
        """Record one ``can.Message`` or an iterable of them as candump lines."""
        if hasattr(messages, "arbitration_id"):
            messages = [messages]
        for m in messages:
            try:
                line = format_line(m, self.channel or m.channel or "can0")
            except Exception as e:  # not a can.Message: count, never raise
                self._error("format", e)
                continue
            self.write_line(line)

    def flush(self) -> None:
        with self._lock:
            self._flush(sync=False)

    def close(self) -> None:
        """Flush, fsync and close the current file. Further writes are ignored."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._close_file()
            except Exception as e:
                self._error("close", e)

    def files(self) -> list[Path]:
        """This recorder's files in the directory, oldest first (names sort by start time)."""
        try:
            names = [
                e.name for e in os.scandir(self.directory) if e.is_file() and self._name_re.match(e.name)
            ]
        except OSError:
            return []
        return [self.directory / n for n in sorted(names)]

    def own_files(self) -> list[Path]:
        """:meth:`files` that this recorder may delete: the ones gyroservice created (marked),
        or all of them with ``adopt``."""
        files = self.files()
        return files if self.adopt else [f for f in files if created_here(f)]

    def __enter__(self) -> RawRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------- internals
    def _new_path(self) -> Path:
        """``<prefix>-YYYYmmddTHHMMSS.ffffffZ<suffix>`` from the UTC wall clock.

        If that name would not sort after the newest existing file (two files in
        the same microsecond, or the clock stepped back), the time is advanced
        1 us past the newest file so that name order stays creation order.
        """
        t = datetime.fromtimestamp(self._wallclock(), tz=UTC)
        existing = self.files()
        if existing:
            newest = existing[-1].name[len(self.prefix) + 1 : len(self.prefix) + 1 + 23]
            try:
                t_newest = datetime.strptime(newest, "%Y%m%dT%H%M%S.%fZ").replace(tzinfo=UTC)
            except ValueError:
                t_newest = None
            if t_newest is not None and t <= t_newest:
                t = t_newest + timedelta(microseconds=1)
        while True:
            path = self.directory / f"{self.prefix}-{t:%Y%m%dT%H%M%S.%f}Z{self.suffix}"
            if not path.exists():
                return path
            t += timedelta(microseconds=1)

    def _ensure_file(self) -> bool:
        if self._file is not None:
            return True
        now = self._clock()
        if now < self._retry_at:
            return False
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            path = self._new_path()
            self._file = open(path, "xb", buffering=_BUFFER)
            mark_created(self._file.fileno(), "recorder")
        except OSError as e:
            self._error("open", e)
            return False
        self._path = path
        self._size = 0
        self._last_flush = now
        self.stats.files_opened += 1
        self._prune(keep_current=True)
        return True

    def _write_chunk(self, chunk: bytes) -> bool:
        assert self._file is not None  # the callers' _ensure_file() opened it
        try:
            self._file.write(chunk)
        except OSError as e:
            self._error("write", e)
            self._drop(len(chunk))
            self._abandon_file(e)
            return False
        self._size += len(chunk)
        self.stats.bytes_written += len(chunk)
        return True

    def _maybe_flush(self) -> None:
        if self._file is not None and self._clock() - self._last_flush >= self.flush_interval_s:
            self._flush(sync=False)

    def _flush(self, sync: bool) -> None:
        if self._file is None:
            return
        try:
            self._file.flush()
            if sync:
                os.fsync(self._file.fileno())
        except OSError as e:
            self._error("flush", e)
            self._abandon_file(e)
            return
        self._last_flush = self._clock()

    def _rotate(self) -> None:
        self._close_file()
        self._prune(keep_current=False)

    def _close_file(self) -> None:
        if self._file is None:
            return
        self._flush(sync=True)
        if self._file is not None:
            try:
                self._file.close()
            except OSError as e:
                self._error("close", e)
        self._file = None
        self._path = None
        self._size = 0

    def _abandon_file(self, e: BaseException | None = None) -> None:
        """After an I/O error: drop the file object (buffered data is lost) and back off."""
        f, self._file = self._file, None
        self._path = None
        self._size = 0
        if f is not None:
            try:
                f.close()
            except OSError:
                pass  # the buffer could not be written either: already counted
        self._retry_at = self._clock() + self.retry_after_s
        if isinstance(e, OSError) and e.errno in _SPACE_ERRNOS:
            # free space for the retry: the oldest recordings go first
            self._prune(keep_current=False, extra=1)

    def _prune(self, keep_current: bool, extra: int = 0) -> None:
        files = self.own_files()
        open_files = extra  # ``extra`` more files' worth of room for a retry after ENOSPC
        if keep_current and self._path is not None:
            files = [f for f in files if f != self._path]
            open_files += 1
        for old in self.budget.excess(files, open_files):
            try:
                old.unlink()
                self.stats.files_deleted += 1
            except FileNotFoundError:
                pass
            except OSError as e:
                self._error("delete", e)

    def _drop(self, n: int) -> None:
        self.stats.bytes_dropped += n

    def _error(self, what: str, e: BaseException) -> None:
        self.stats.write_errors += 1
        self._errors_since_log += 1
        now = self._clock()
        if now - self._last_error_log >= self.error_log_interval_s:
            name = errno.errorcode.get(getattr(e, "errno", None) or 0, type(e).__name__)
            log.error(
                "recorder %s failed in %s: %s (%s); dropping data, %d error(s) since last report",
                what,
                self.directory,
                getattr(e, "strerror", None) or e,
                name,
                self._errors_since_log,
                extra={
                    "recorder_errors": self.stats.write_errors,
                    "recorder_bytes_dropped": self.stats.bytes_dropped,
                },
            )
            self._last_error_log = now
            self._errors_since_log = 0


def _name_pattern(prefix: str, suffix: str) -> re.Pattern[str]:
    """The names a recorder of ``prefix`` / ``suffix`` gives its files."""
    return re.compile(re.escape(prefix) + r"-\d{8}T\d{6}\.\d{6}Z" + re.escape(suffix) + r"$")


def foreign_recordings(directory: str | os.PathLike[str]) -> list[Path]:
    """Files in ``directory`` named like the raw recorder's or the aiding log's that
    gyroservice did not create (no creation mark), in name order: the rotation would
    count them and delete them."""
    from ..aiding.inputs import LOG_PREFIX

    patterns = [_name_pattern("raw", ".bin"), _name_pattern("raw", ".log"), _name_pattern(LOG_PREFIX, ".log")]
    try:
        entries = [e for e in os.scandir(directory) if e.is_file(follow_symlinks=False)]
    except OSError:
        return []
    names = sorted(e.name for e in entries if any(p.match(e.name) for p in patterns))
    return [Path(directory) / n for n in names if not created_here(Path(directory) / n)]


def recorder_from_config(
    cfg: Any, kind: Literal["stream", "can"], channel: str = "can0"
) -> RawRecorder | None:
    """A :class:`RawRecorder` for a ``RecorderConfig`` (``cfg.recorder``), or None if disabled."""
    rc = getattr(cfg, "recorder", cfg)
    if not rc.enabled:
        return None
    return RawRecorder(
        rc.directory,
        max_file_mb=rc.max_file_mb,
        max_files=rc.max_files,
        kind=kind,
        channel=channel,
        adopt=rc.append,
    )


def aiding_recorder_factory(cfg: Any) -> Callable[[], RawRecorder] | None:
    """A maker of the aiding log's recorder (``aiding-*.log``), or None when the recorder
    or the aiding is disabled."""
    from ..aiding.inputs import LOG_PREFIX

    rc = cfg.recorder
    if not (rc.enabled and cfg.aiding.enabled):
        return None
    return lambda: RawRecorder(
        rc.directory,
        max_file_mb=rc.max_file_mb,
        max_files=rc.max_files,
        kind="can",
        prefix=LOG_PREFIX,
        adopt=rc.append,
    )
