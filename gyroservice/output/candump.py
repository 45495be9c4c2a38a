"""``candump -L`` log lines: writer and tolerant reader.

Line format, exactly as can-utils' candump writes its log format::

    (1700000000.000000) can0 09F11223#012B54FF7FFF7FFC

seconds zero-padded to 10 digits (candump's ``%010lu.%06lu``), interface name, id in
uppercase hex (8 digits extended, 3 standard), ``#``, uppercase data hex. Remote frames are
``123#R``, CAN FD frames ``123##<flags><data>``.

We write our own instead of python-can's ``CanutilsLogWriter`` because that one appends
`` R``/`` T`` (direction) to every line, which is not what candump writes and which
canboat's tools (canboatjs) reject.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from typing import BinaryIO

import can

from ..file_rotation import SizeBudget
from ..safe_io import open_append_regular, text_lines

#: Longest candump -L line read back: a CAN FD frame with a 15-character interface name
#: is under 170 characters; anything much longer is not a candump line.
MAX_LINE_BYTES = 4096

CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF
CAN_ERR_FLAG = 0x20000000
CANFD_BRS = 0x01
CANFD_ESI = 0x02

_LINE_RE = re.compile(
    r"^\((?P<sec>\d+)\.(?P<usec>\d{6})\)\s+(?P<iface>\S+)\s+"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<body>\S*)\s*$"
)
_HEX_RE = re.compile(r"^(?:[0-9A-Fa-f]{2})*$")


def format_timestamp(timestamp_s: float) -> str:
    """``(SSSSSSSSSS.uuuuuu)`` with integer microsecond rounding; negatives clamp to 0."""
    usec_total = max(0, round(timestamp_s * 1_000_000))
    sec, usec = divmod(usec_total, 1_000_000)
    return f"({sec:010d}.{usec:06d})"


def format_frame(msg: can.Message) -> str:
    """The ``ID#DATA`` part of a candump line."""
    if msg.is_error_frame:
        ident = f"{(msg.arbitration_id & CAN_EFF_MASK) | CAN_ERR_FLAG:08X}"
    elif msg.is_extended_id:
        ident = f"{msg.arbitration_id & CAN_EFF_MASK:08X}"
    else:
        ident = f"{msg.arbitration_id & CAN_SFF_MASK:03X}"
    if msg.is_remote_frame:
        return f"{ident}#R" + (f"{msg.dlc:X}" if 0 < msg.dlc <= 8 else "")
    data = bytes(msg.data).hex().upper()
    if msg.is_fd:
        flags = (CANFD_BRS if msg.bitrate_switch else 0) | (CANFD_ESI if msg.error_state_indicator else 0)
        return f"{ident}##{flags:X}{data}"
    return f"{ident}#{data}"


def format_line(msg: can.Message, channel: str, timestamp_s: float | None = None) -> str:
    """One candump -L line without the newline. ``timestamp_s`` defaults to msg.timestamp."""
    ts = msg.timestamp if timestamp_s is None else timestamp_s
    return f"{format_timestamp(ts)} {channel} {format_frame(msg)}"


def parse_line(line: str) -> can.Message:
    """Parse one candump -L line; raises ValueError when malformed."""
    m = _LINE_RE.match(line.strip())
    if m is None:
        raise ValueError(f"not a candump -L line: {line!r}")
    ident_text, body = m.group("id"), m.group("body")
    ident = int(ident_text, 16)
    extended = len(ident_text) == 8
    error = extended and bool(ident & CAN_ERR_FLAG)
    if extended and ident & ~(CAN_EFF_MASK | CAN_ERR_FLAG):
        raise ValueError(f"id out of range: {ident_text}")
    if not extended and ident > CAN_SFF_MASK:
        raise ValueError(f"standard id out of range: {ident_text}")
    kwargs = dict(
        timestamp=int(m.group("sec")) + int(m.group("usec")) / 1e6,
        arbitration_id=ident & CAN_EFF_MASK,
        is_extended_id=extended,
        is_error_frame=error,
        channel=m.group("iface"),
    )
    if body.startswith("#"):  # CAN FD: ##<flags><data>
        if len(body) < 2 or not _HEX_RE.match(body[2:]) or not re.match(r"[0-9A-Fa-f]", body[1]):
            raise ValueError(f"bad CAN FD body: {body!r}")
        flags, data = int(body[1], 16), bytes.fromhex(body[2:])
        if len(data) > 64:
            raise ValueError("CAN FD payload over 64 bytes")
        return can.Message(data=data, is_fd=True, bitrate_switch=bool(flags & CANFD_BRS),
                           error_state_indicator=bool(flags & CANFD_ESI), **kwargs)
    if body[:1] in ("R", "r"):
        rest = body[1:]
        if rest and not re.fullmatch(r"[0-8]", rest):
            raise ValueError(f"bad remote frame length: {body!r}")
        return can.Message(is_remote_frame=True, dlc=int(rest or "0"), **kwargs)
    if not _HEX_RE.match(body) or len(body) > 16:
        raise ValueError(f"bad data field: {body!r}")
    return can.Message(data=bytes.fromhex(body), **kwargs)


def format_data_line(arbitration_id: int, data: bytes, channel: str, timestamp_s: float) -> str:
    """``format_line`` for an extended-id data frame given as id and payload (no
    ``can.Message``): the NMEA 2000 publisher's path, one f-string per frame."""
    return f"{format_timestamp(timestamp_s)} {channel} {arbitration_id & CAN_EFF_MASK:08X}#{data.hex().upper()}"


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
    owner calls :meth:`flush` (the publisher does after each poll that sent frames)."""

    def __init__(self, path: str | os.PathLike, channel: str, *, budget: SizeBudget | None = None,
                 autoflush: bool = True) -> None:
        self.path = os.fspath(path)
        self.channel = channel
        self.budget = budget
        self.autoflush = autoflush
        parent = os.path.dirname(self.path)
        if parent:
            os.makedirs(parent, exist_ok=True)
        self._fh: BinaryIO = open_append_regular(self.path)
        self._size = os.fstat(self._fh.fileno()).st_size
        self.lines_written = 0

    def write(self, msg: can.Message, timestamp_s: float | None = None) -> str:
        """Write ``msg`` (time ``timestamp_s``, default ``msg.timestamp``); returns the line."""
        return self._put(format_line(msg, self.channel, timestamp_s) + "\n")

    def write_data(self, arbitration_id: int, data: bytes, timestamp_s: float) -> str:
        """Write an extended-id data frame; returns the line."""
        return self._put(format_data_line(arbitration_id, data, self.channel, timestamp_s) + "\n")

    def _put(self, line: str) -> str:
        raw = line.encode("ascii", "replace")
        if self.budget is not None and self.budget.full(self._size, len(raw)):
            self._rotate()
        self._fh.write(raw)
        self._size += len(raw)
        if self.autoflush:
            self._fh.flush()
        self.lines_written += 1
        return line

    def flush(self) -> None:
        self._fh.flush()

    def _rotate(self) -> None:
        self._fh.close()
        keep = self.budget.max_files - 1  # closed files kept beside the one being written
        for i in range(keep - 1, 0, -1):
            src = f"{self.path}.{i}"
            if os.path.lexists(src):
                os.replace(src, f"{self.path}.{i + 1}")
        if keep > 0:
            os.replace(self.path, f"{self.path}.1")
        self._fh = open_append_regular(self.path, truncate=True)
        self._size = 0

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> CandumpWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CandumpReader:
    """Iterates ``can.Message`` objects from candump -L lines (a path or an iterable of
    lines). Blank lines are ignored; malformed lines are skipped and counted in
    ``malformed``."""

    def __init__(self, source: str | os.PathLike | Iterable[str]) -> None:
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
