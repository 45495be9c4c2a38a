"""NMEA 2000 aiding decoder: python-can Messages -> :mod:`.records`.

PGNs (field layouts after canboat's PGN database; ``gyroservice/data/n2k-aiding.dbc``):

* 129026 COG & SOG, rapid update (single frame) -> :class:`~.records.SpeedCourse`. A
  magnetic COG is refused (it needs the magnetic variation, which this decoder does not
  have) and counted as ``129026:cog_magnetic``.
* 129025 Position, rapid update (single frame) -> :class:`~.records.Position` (no height).
* 129029 GNSS Position Data (fast packet, 43 bytes + 4 per reference station) ->
  :class:`~.records.Position` with the ellipsoidal height; a fix whose method is not a
  GNSS fix (no fix, dead reckoning, manual, simulator) is refused.
* 128259 Speed (speed through water) -> :class:`~.records.WaterSpeed`.

Fields are decoded by cantools from the DBC, raw (unscaled), so that canboat's
"data not available" (all ones; max positive when signed), "error" (max - 1) and
"reserved" (max - 2) codes are recognised before scaling. Nothing here raises on bad
input: every frame that gives no record is counted in :attr:`N2kAidingDecoder.rejects`
by reason (``"<pgn>:<reason>"``, or a bus-level reason such as ``not_n2k``).

Fast-packet reassembly is written here (:class:`FastPacketAssembler`, ~50 lines): no
kept Python library does it alone. The PyPI ``nmea2000`` package does, inside its
full canboat decoder (native code, four more run-time dependencies); it is the
project's independent test oracle and stays a test dependency, so the daemon's
decoder and the one its tests trust are not the same code.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from ..output.nmea2000 import parse_can_id
from ..resources import data_path
from .records import AidingRecord, Position, SpeedCourse, WaterSpeed

PGN_COG_SOG_RAPID = 129026
PGN_POSITION_RAPID = 129025
PGN_GNSS_POSITION = 129029
PGN_SPEED = 128259
AIDING_PGNS = (PGN_COG_SOG_RAPID, PGN_POSITION_RAPID, PGN_GNSS_POSITION, PGN_SPEED)
FAST_PACKET_PGNS = frozenset({PGN_GNSS_POSITION})

DBC_FILE = "n2k-aiding.dbc"
_MESSAGE_NAMES = {
    PGN_COG_SOG_RAPID: "COG_SOG_Rapid_129026",
    PGN_POSITION_RAPID: "Position_Rapid_129025",
    PGN_GNSS_POSITION: "GNSS_Position_Data_129029",
    PGN_SPEED: "Speed_128259",
}
# bytes a frame must have to carry the fields used (shorter single frames are padded
# with 0xFF, i.e. the fields they lack read as "not available")
_MIN_BYTES = {PGN_COG_SOG_RAPID: 6, PGN_POSITION_RAPID: 8, PGN_GNSS_POSITION: 43, PGN_SPEED: 3}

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


def can_filters() -> list[dict]:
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
    abandons the message under way (``fast_packet_incomplete``). One partial message
    per (source, PGN): memory is bounded by the bus's 254 addresses."""

    def __init__(self, rejects: Counter) -> None:
        self.rejects = rejects
        self._partial: dict[tuple[int, int], _Partial] = {}

    def push(self, source: int, pgn: int, data: bytes, timestamp_s: float) -> bytes | None:
        """Add one frame; the payload (``total_bytes`` long) once the message is complete."""
        if len(data) < 2:
            self.rejects[f"{pgn}:short_frame"] += 1
            return None
        seq, index = data[0] >> 5, data[0] & 0x1F
        key = (source, pgn)
        part = self._partial.get(key)
        if part is not None and (part.sequence != seq or index == 0
                                 or abs(timestamp_s - part.t0_s) > FAST_PACKET_TIMEOUT_S):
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
        return payload[:part.total_bytes]


def _limits(sig) -> tuple[int, bool]:
    """(the "not available" raw code, signed) of a DBC signal."""
    return ((1 << (sig.length - 1)) - 1, True) if sig.is_signed else ((1 << sig.length) - 1, False)


class N2kAidingDecoder:
    """Decodes the aiding PGNs from ``can.Message`` s. :meth:`decode` returns the records
    one frame completes (none, or one), stamped ``t_s`` (the data-clock time the caller
    maps the arrival to). Counters: ``frames`` seen, ``records`` made, ``rejects`` by
    reason."""

    def __init__(self, dbc_path=None) -> None:
        import cantools

        db = cantools.database.load_file(str(dbc_path or data_path(DBC_FILE)), database_format="dbc")
        self._msgs = {pgn: db.get_message_by_name(name) for pgn, name in _MESSAGE_NAMES.items()}
        self._signals = {pgn: {s.name: s for s in m.signals} for pgn, m in self._msgs.items()}
        self.frames = 0
        self.records = 0
        self.rejects: Counter = Counter()
        self.fast = FastPacketAssembler(self.rejects)

    def decode(self, msg, t_s: float) -> list[AidingRecord]:
        self.frames += 1
        if not getattr(msg, "is_extended_id", False) or msg.is_error_frame or msg.is_remote_frame:
            self.rejects["not_n2k"] += 1
            return []
        head = parse_can_id(msg.arbitration_id)
        pgn, data = head.pgn, bytes(msg.data)
        if pgn not in self._msgs:
            self.rejects["other_pgn"] += 1
            return []
        if pgn in FAST_PACKET_PGNS:
            data = self.fast.push(head.source, pgn, data, float(msg.timestamp or 0.0))
            if data is None:
                return []
        record = self._record(pgn, data, t_s)
        if record is None:
            return []
        self.records += 1
        return [record]

    # ---------------------------------------------------------------- fields
    def _raw(self, pgn: int, data: bytes) -> dict | None:
        m = self._msgs[pgn]
        if len(data) < _MIN_BYTES[pgn]:
            self.rejects[f"{pgn}:short_frame"] += 1
            return None
        if len(data) < m.length:
            data = data + b"\xff" * (m.length - len(data))
        return m.decode(data[:m.length], scaling=False, decode_choices=False)

    def _value(self, pgn: int, raw: dict, name: str, what: str) -> float | None:
        """The scaled value of signal ``name``, or None (counted as ``<pgn>:<what>_not_available``)
        when its raw code is "not available", "error" or "reserved" (the three top codes)."""
        sig = self._signals[pgn][name]
        na, _ = _limits(sig)
        value = int(raw[name])
        if value >= na - 2:
            self.rejects[f"{pgn}:{what}_not_available"] += 1
            return None
        return value * sig.scale + sig.offset

    def _record(self, pgn: int, data: bytes, t_s: float) -> AidingRecord | None:
        raw = self._raw(pgn, data)
        if raw is None:
            return None
        source = f"n2k:{pgn}"
        if pgn == PGN_COG_SOG_RAPID:
            ref = int(raw["COG_Reference"])
            if ref != COG_REF_TRUE:
                self.rejects[f"{pgn}:cog_magnetic" if ref == COG_REF_MAGNETIC else f"{pgn}:cog_reference_unknown"] += 1
                return None
            cog = self._value(pgn, raw, "COG", "cog")
            sog = self._value(pgn, raw, "SOG", "sog") if cog is not None else None
            if cog is None or sog is None:
                return None
            if cog >= 2 * math.pi + 1e-4:
                self.rejects[f"{pgn}:out_of_range"] += 1
                return None
            return SpeedCourse(t_s, sog, cog % (2 * math.pi), source)
        if pgn == PGN_SPEED:
            stw = self._value(pgn, raw, "Speed_Water_Referenced", "stw")
            return None if stw is None else WaterSpeed(t_s, stw, source)
        if pgn == PGN_GNSS_POSITION:
            method = int(raw["Method"])
            if method not in GNSS_FIX_METHODS:
                self.rejects[f"{pgn}:no_fix" if method == GNSS_METHOD_NO_FIX else f"{pgn}:not_gnss_fix"] += 1
                return None
        lat = self._value(pgn, raw, "Latitude", "position")
        lon = self._value(pgn, raw, "Longitude", "position") if lat is not None else None
        if lat is None or lon is None:
            return None
        if abs(lat) > 90.0 or abs(lon) > 180.0:
            self.rejects[f"{pgn}:out_of_range"] += 1
            return None
        height = None
        if pgn == PGN_GNSS_POSITION:
            sig = self._signals[pgn]["Altitude"]
            alt_raw = int(raw["Altitude"])
            height = None if alt_raw >= _limits(sig)[0] - 2 else alt_raw * sig.scale
        return Position(t_s, math.radians(lat), math.radians(lon), height, None, source)
