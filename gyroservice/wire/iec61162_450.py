"""IEC 61162-450 framing of NMEA 0183 sentences in a UDP datagram (pure codec).

Written from the public description of the framing (the standard itself is not at hand):
a datagram is the 6-byte header ``UdPbC`` + NUL, then a TAG block
``\\s:<source>,c:<unix time s>[,n:<line count>]*hh\\`` (the checksum is the XOR of the bytes
between the opening backslash and ``*``, as for a sentence), then the sentence(s), each
ending in CR LF. ``s:`` names the sender: a talker and a 4-digit instance (the SFI, e.g.
``HE0001``); ``c:`` is the UNIX time in whole seconds; ``n:`` a line counter 1..999 that
wraps, for a receiver to see lost datagrams.
"""

from __future__ import annotations

import re
from functools import reduce

HEADER = b"UdPbC\x00"
LINE_COUNT_MAX = 999
_SOURCE_RE = re.compile(r"[A-Z]{2}[0-9]{4}")


def check_source(source: str) -> str:
    """``source`` when it is a valid SFI (two upper-case letters, four digits), else ValueError."""
    if not _SOURCE_RE.fullmatch(source):
        raise ValueError(
            f"source must be two upper-case letters and four digits, e.g. 'HE0001' (got {source!r})"
        )
    return source


def tag_block(source: str, unix_time_s: float | None = None, line_count: int | None = None) -> str:
    """The TAG block ``\\s:..,c:..,n:..*hh\\`` (``c:`` and ``n:`` left out when None)."""
    fields = [f"s:{check_source(source)}"]
    if unix_time_s is not None:
        fields.append(f"c:{int(unix_time_s)}")
    if line_count is not None:
        if not 1 <= line_count <= LINE_COUNT_MAX:
            raise ValueError(f"line count {line_count} not in 1..{LINE_COUNT_MAX}")
        fields.append(f"n:{line_count}")
    body = ",".join(fields)
    checksum = reduce(lambda a, b: a ^ b, body.encode("ascii"), 0)
    return f"\\{body}*{checksum:02X}\\"


def datagram(
    sentences: bytes, source: str, unix_time_s: float | None, line_count: int | None = None
) -> bytes:
    """One datagram: header, TAG block, ``sentences`` (already CR LF terminated)."""
    return HEADER + tag_block(source, unix_time_s, line_count).encode("ascii") + sentences


def next_line_count(count: int | None) -> int:
    """The line count after ``count`` (None: the first, 1); 999 wraps to 1."""
    return 1 if count is None or count >= LINE_COUNT_MAX else count + 1


__all__ = ["HEADER", "LINE_COUNT_MAX", "check_source", "datagram", "next_line_count", "tag_block"]
