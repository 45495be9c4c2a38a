"""``candump -L`` files: the writer (append, optional rotation within a size budget) and a
tolerant reader. The line format itself is :mod:`gyroservice.wire.candump`."""

from __future__ import annotations

import binascii
import errno
import os
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, BinaryIO

from ..file_rotation import SizeBudget
from ..safe_io import (
    NOT_CREATED_HERE,
    UnsafeFileError,
    created_here,
    open_append_owned,
    open_append_regular,
    text_lines,
)
from ..wire.candump import CAN_EFF_MASK, MAX_LINE_BYTES, format_line, format_timestamp, parse_line

if TYPE_CHECKING:
    import can


class CandumpWriter:
    """Appends candump -L lines to a regular file, optionally rotating within ``budget``
    (:class:`~gyroservice.file_rotation.SizeBudget`, the recorder's rule): before a line would
    take the file past ``budget.max_file_bytes`` it is renamed to ``path.1``, older ones
    shift up, and ``path.<max_files - 1>`` is the oldest kept, so the set never exceeds
    ``budget.budget_bytes``. Without a budget the file grows (``replay --out``).

    ``path`` must be (or become) a regular file: a symbolic link, device, FIFO or
    directory is refused with :class:`~gyroservice.safe_io.UnsafeFileError` (an OSError),
    checked on the opened descriptor.

    With ``autoflush`` (default) every line is flushed as it is written; without it the
    owner calls :meth:`flush` (the publisher does after each poll that sent frames).

    ``append``: None (a file named on a command line, ``replay --out``) appends to whatever
    regular file is there. False (the daemon's ``[output.nmea2000] log``) touches only
    files gyroservice created (:func:`~gyroservice.safe_io.open_append_owned`, the mark in
    an extended attribute, so the lines stay plain ``candump -L``): a new file is created
    and marked, a file of ours is appended to (a restart continues its log), any other file
    is refused with :class:`~gyroservice.safe_io.UnsafeFileError`, and a rotation that
    would move or overwrite a file we did not create is refused the same way (the line is
    not written; the files stay as they are). True: the config said ``append = true``:
    the files there are taken as the log's own, appended to and rotated."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        channel: str,
        *,
        budget: SizeBudget | None = None,
        autoflush: bool = True,
        append: bool | None = None,
    ) -> None:
        self.path = os.fspath(path)
        self.channel = channel
        self.budget = budget
        self.autoflush = autoflush
        parent = os.path.dirname(self.path)
        if parent:
            os.makedirs(parent, exist_ok=True)
        self.append = append
        self._fh: BinaryIO = self._open()
        self._size = os.fstat(self._fh.fileno()).st_size
        self.lines_written = 0
        # the parts of a data line that repeat: "(time) channel " for the last time written
        # (a poll's frames share it) and "ID#" per arbitration id (a node sends a handful)
        self._prefix_t_s: float | None = None
        self._prefix = b""
        self._ident: dict[int, bytes] = {}

    def write(self, msg: can.Message, timestamp_s: float | None = None) -> str:
        """Write ``msg`` (time ``timestamp_s``, default ``msg.timestamp``); returns the line."""
        return self._put(format_line(msg, self.channel, timestamp_s) + "\n")

    def write_data(self, arbitration_id: int, data: bytes, timestamp_s: float) -> str:
        """Write an extended-id data frame; returns the line
        (:func:`~gyroservice.wire.candump.format_data_line` and a newline)."""
        raw = self._data_line(arbitration_id, data, timestamp_s)
        self._put_raw(raw)
        return raw.decode("ascii")

    def write_data_frames(self, frames: Iterable[tuple[int, bytes, float]]) -> int:
        """Write extended-id data frames, each ``(arbitration id, payload, time s)``, as
        :meth:`write_data` would one by one (the same bytes, the same rotation), in one write
        to the file when there is no budget to rotate within; the number of lines."""
        if self.budget is not None:  # a rotation may fall between two lines
            n = 0
            for arbitration_id, data, timestamp_s in frames:
                self._put_raw(self._data_line(arbitration_id, data, timestamp_s))
                n += 1
            return n
        lines = [self._data_line(i, d, t) for i, d, t in frames]
        if lines:
            self._put_raw(b"".join(lines), len(lines))
        return len(lines)

    def _data_line(self, arbitration_id: int, data: bytes, timestamp_s: float) -> bytes:
        if timestamp_s != self._prefix_t_s:
            self._prefix = f"{format_timestamp(timestamp_s)} {self.channel} ".encode("ascii", "replace")
            self._prefix_t_s = timestamp_s
        ident = self._ident.get(arbitration_id)
        if ident is None:
            if len(self._ident) >= 256:  # not a node's handful: stay bounded
                self._ident.clear()
            ident = self._ident[arbitration_id] = b"%08X#" % (arbitration_id & CAN_EFF_MASK)
        return self._prefix + ident + binascii.b2a_hex(data).upper() + b"\n"

    def _put(self, line: str) -> str:
        self._put_raw(line.encode("ascii", "replace"))
        return line

    def _put_raw(self, raw: bytes, lines: int = 1) -> None:
        if self._fh.closed:  # a rotation could not open the next file: try again (OSError if not)
            self._fh = self._open()
            self._size = os.fstat(self._fh.fileno()).st_size
        if self.budget is not None and self.budget.full(self._size, len(raw)):
            self._rotate()
        self._fh.write(raw)
        self._size += len(raw)
        if self.autoflush:
            self._fh.flush()
        self.lines_written += lines

    def flush(self) -> None:
        if not self._fh.closed:
            self._fh.flush()

    def _open(self) -> BinaryIO:
        if self.append is None:
            return open_append_regular(self.path)
        return open_append_owned(self.path, "candump log", adopt=self.append)

    def _rotate(self) -> None:
        assert self.budget is not None  # rotation happens only within a budget
        keep = self.budget.max_files - 1  # closed files kept beside the one being written
        if keep == 0:  # one file: it starts again (the descriptor is ours: no path race)
            self._fh.flush()
            os.ftruncate(self._fh.fileno(), 0)
            self._size = 0
            return
        if self.append is False:
            check_rotation_set(self.path, self.budget.max_files)
        self._fh.close()
        for i in range(keep - 1, 0, -1):
            src = f"{self.path}.{i}"
            if os.path.lexists(src):
                os.replace(src, f"{self.path}.{i + 1}")
        if os.path.lexists(self.path):
            os.replace(self.path, f"{self.path}.1")
        self._fh = self._open() if self.append is False else open_append_regular(self.path, truncate=True)
        self._size = 0

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> CandumpWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def rotation_set(path: str | os.PathLike[str], max_files: int) -> list[str]:
    """The paths a rotating log of ``max_files`` files uses: ``path``, ``path.1`` ...
    ``path.<max_files - 1>``."""
    p = os.fspath(path)
    return [p] + [f"{p}.{i}" for i in range(1, max_files)]


def check_rotation_set(path: str | os.PathLike[str], max_files: int) -> None:
    """Raise :class:`~gyroservice.safe_io.UnsafeFileError` naming the first file of the
    log's rotation set (:func:`rotation_set`) that exists and was not created by
    gyroservice: writing or rotating would append to it, move it or overwrite it."""
    for p in rotation_set(path, max_files):
        if created_here(p) is False:
            raise UnsafeFileError(p, NOT_CREATED_HERE, errno.EEXIST)


class CandumpReader:
    """Iterates ``can.Message`` objects from candump -L lines (a path or an iterable of
    lines). Blank lines are ignored; malformed lines are skipped and counted in
    ``malformed``."""

    def __init__(self, source: str | os.PathLike[str] | Iterable[str]) -> None:
        self._source = source
        self.malformed = 0
        self.too_long = 0  # lines over MAX_LINE_BYTES, skipped unread
        self.lines = 0

    def _lines(self) -> Iterator[str | None]:
        if isinstance(self._source, (str, os.PathLike)):
            yield from text_lines(self._source, MAX_LINE_BYTES)
        else:
            yield from self._source

    def __iter__(self) -> Iterator[can.Message]:
        for line in self._lines():
            if line is None:
                self.lines += 1
                self.too_long += 1
                continue
            if not line.strip():
                continue
            self.lines += 1
            try:
                yield parse_line(line)
            except ValueError:
                self.malformed += 1
