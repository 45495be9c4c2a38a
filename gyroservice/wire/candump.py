"""``candump -L`` log lines: format and parse (a pure codec; the file writer and reader are
:mod:`gyroservice.output.candump`).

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

import re
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import can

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
    import can  # here, not at the top: writing a candump file needs no python-can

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
    kwargs: dict[str, Any] = dict(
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
        return can.Message(
            data=data,
            is_fd=True,
            bitrate_switch=bool(flags & CANFD_BRS),
            error_state_indicator=bool(flags & CANFD_ESI),
            **kwargs,
        )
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
    return (
        f"{format_timestamp(timestamp_s)} {channel} {arbitration_id & CAN_EFF_MASK:08X}#{data.hex().upper()}"
    )
