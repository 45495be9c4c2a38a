"""The aiding PGNs on NMEA 2000 (a pure codec, no I/O): their numbers, the python-can filter
passing only them, the code values their decoder checks, and fast-packet reassembly.

Fast-packet reassembly is written here (:class:`FastPacketAssembler`, ~50 lines): no
kept Python library does it alone. The PyPI ``nmea2000`` package does, inside its
full canboat decoder (native code, four more run-time dependencies); it is the
project's independent test oracle and stays a test dependency, so the daemon's
decoder and the one its tests trust are not the same code. The fields are decoded into
records by :mod:`gyroservice.aiding.n2k`.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

PGN_COG_SOG_RAPID = 129026
PGN_POSITION_RAPID = 129025
PGN_GNSS_POSITION = 129029
PGN_SPEED = 128259
AIDING_PGNS = (PGN_COG_SOG_RAPID, PGN_POSITION_RAPID, PGN_GNSS_POSITION, PGN_SPEED)
FAST_PACKET_PGNS = frozenset({PGN_GNSS_POSITION})

COG_REF_TRUE, COG_REF_MAGNETIC = 0, 1
# 129029 "Method": 1 GNSS fix, 2 DGNSS, 3 precise GNSS, 4 RTK fixed, 5 RTK float are
# measurements; 0 no fix, 6 estimated (dead reckoning), 7 manual, 8 simulator are not
GNSS_FIX_METHODS = frozenset({1, 2, 3, 4, 5})
GNSS_METHOD_NO_FIX = 0

FAST_PACKET_MAX_BYTES = 223
# frames of one fast packet further apart than this (message timestamps) are not one
# message: the J1939 transport-protocol T1 timeout, which NMEA 2000 devices follow
FAST_PACKET_TIMEOUT_S = 0.75

# the 29-bit id bits that hold the PGN of a PDU2 message (DP, PF, PS)
PGN_ID_MASK = 0x3FFFF00


def can_filters() -> list[dict[str, int | bool]]:
    """python-can ``can_filters`` passing only the aiding PGNs (any priority, any source)."""
    return [{"can_id": pgn << 8, "can_mask": PGN_ID_MASK, "extended": True} for pgn in AIDING_PGNS]


@dataclass
class _Partial:
    sequence: int
    total_bytes: int
    t0_s: float
    frames: dict[int, bytes] = field(default_factory=dict)

    @property
    def frames_needed(self) -> int:
        return 1 + math.ceil(max(0, self.total_bytes - 6) / 7)


class FastPacketAssembler:
    """Fast-packet reassembly per (source, PGN): byte 0 of each frame is
    ``sequence << 5 | frame_index``; frame 0 holds the payload length in byte 1 and 6
    payload bytes, every later frame 7. Frames may come in any order within a message;
    a new sequence id, a second frame 0 or a gap over :data:`FAST_PACKET_TIMEOUT_S`
    abandons the message under way (``fast_packet_incomplete``); a frame with a
    non-finite timestamp is dropped (``bad_time``: no gap can be measured from it). One partial message
    per (source, PGN): memory is bounded by the bus's 254 addresses."""

    def __init__(self, rejects: Counter[str]) -> None:
        self.rejects = rejects
        self._partial: dict[tuple[int, int], _Partial] = {}

    def push(self, source: int, pgn: int, data: bytes, timestamp_s: float) -> bytes | None:
        """Add one frame; the payload (``total_bytes`` long) once the message is complete."""
        if len(data) < 2:
            self.rejects[f"{pgn}:short_frame"] += 1
            return None
        if not math.isfinite(timestamp_s):
            self.rejects[f"{pgn}:bad_time"] += 1
            return None
        seq, index = data[0] >> 5, data[0] & 0x1F
        key = (source, pgn)
        part = self._partial.get(key)
        if part is not None and (
            part.sequence != seq or index == 0 or abs(timestamp_s - part.t0_s) > FAST_PACKET_TIMEOUT_S
        ):
            del self._partial[key]
            self.rejects[f"{pgn}:fast_packet_incomplete"] += 1
            part = None
        if index == 0:
            total = data[1]
            if not 0 < total <= FAST_PACKET_MAX_BYTES:
                self.rejects[f"{pgn}:fast_packet_bad_length"] += 1
                return None
            part = self._partial[key] = _Partial(seq, total, timestamp_s)
            part.frames[0] = bytes(data[2:8])
        else:
            if part is None:
                self.rejects[f"{pgn}:fast_packet_orphan"] += 1  # its frame 0 was never seen
                return None
            if index >= part.frames_needed:
                del self._partial[key]
                self.rejects[f"{pgn}:fast_packet_bad_length"] += 1
                return None
            part.frames[index] = bytes(data[1:8])
        if len(part.frames) < part.frames_needed:
            return None
        del self._partial[key]
        payload = b"".join(part.frames[i] for i in range(part.frames_needed))
        if len(payload) < part.total_bytes:  # a short frame in the middle
            self.rejects[f"{pgn}:fast_packet_bad_length"] += 1
            return None
        return payload[: part.total_bytes]
