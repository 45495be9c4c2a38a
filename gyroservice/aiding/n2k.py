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

Every value is bounded before it reaches a record (:func:`~.records.out_of_range`): a SOG
or STW above ``max_speed_mps`` (``[aiding] max_speed_kn``), a COG beyond 2 pi, a position
beyond the poles or the antimeridian, a height beyond 20 km or a non-finite data-clock
stamp gives no record and is counted (``"129026:out_of_range_sog"``, ``"bad_time"``, ...).

The PGN numbers and fast-packet reassembly are the codec's
(:mod:`gyroservice.wire.nmea2000_aiding`).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from typing import TYPE_CHECKING, cast

from ..resources import data_path
from ..wire.nmea2000 import parse_can_id
from ..wire.nmea2000_aiding import (
    COG_REF_MAGNETIC,
    COG_REF_TRUE,
    FAST_PACKET_PGNS,
    GNSS_FIX_METHODS,
    GNSS_METHOD_NO_FIX,
    PGN_COG_SOG_RAPID,
    PGN_GNSS_POSITION,
    PGN_POSITION_RAPID,
    PGN_SPEED,
    FastPacketAssembler,
)
from .records import (
    DEFAULT_MAX_SPEED_KN,
    MPS_PER_KNOT,
    AidingRecord,
    Position,
    SpeedCourse,
    WaterSpeed,
    out_of_range,
    wrap_2pi,
)

if TYPE_CHECKING:  # python-can and cantools are imported when a decoder is made
    import can
    import cantools
    from cantools.database.can import Signal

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


def _limits(sig: Signal) -> tuple[int, bool]:
    """(the "not available" raw code, signed) of a DBC signal."""
    return ((1 << (sig.length - 1)) - 1, True) if sig.is_signed else ((1 << sig.length) - 1, False)


class N2kAidingDecoder:
    """Decodes the aiding PGNs from ``can.Message`` s. :meth:`decode` returns the records
    one frame completes (none, or one), stamped ``t_s`` (the data-clock time the caller
    maps the arrival to). Counters: ``frames`` seen, ``records`` made, ``rejects`` by
    reason. ``max_speed_mps``: the fastest SOG or STW taken (m/s; default 100 kn)."""

    def __init__(
        self,
        dbc_path: str | os.PathLike[str] | None = None,
        max_speed_mps: float = DEFAULT_MAX_SPEED_KN * MPS_PER_KNOT,
    ) -> None:
        import cantools

        self.max_speed_mps = max_speed_mps

        db = cast(
            "cantools.database.can.Database",  # a .dbc file loads as a CAN database
            cantools.database.load_file(str(dbc_path or data_path(DBC_FILE)), database_format="dbc"),
        )
        self._msgs = {pgn: db.get_message_by_name(name) for pgn, name in _MESSAGE_NAMES.items()}
        self._signals = {pgn: {s.name: s for s in m.signals} for pgn, m in self._msgs.items()}
        self.frames = 0
        self.records = 0
        self.rejects: Counter[str] = Counter()
        self.fast = FastPacketAssembler(self.rejects)

    def decode(self, msg: can.Message, t_s: float) -> list[AidingRecord]:
        self.frames += 1
        if not math.isfinite(t_s):
            self.rejects["bad_time"] += 1
            return []
        if not getattr(msg, "is_extended_id", False) or msg.is_error_frame or msg.is_remote_frame:
            self.rejects["not_n2k"] += 1
            return []
        head = parse_can_id(msg.arbitration_id)
        pgn, data = head.pgn, bytes(msg.data)
        if pgn not in self._msgs:
            self.rejects["other_pgn"] += 1
            return []
        if pgn in FAST_PACKET_PGNS:
            whole = self.fast.push(head.source, pgn, data, float(msg.timestamp or 0.0))
            if whole is None:
                return []
            data = whole
        record = self._record(pgn, data, t_s)
        if record is None:
            return []
        reason = out_of_range(record, self.max_speed_mps)
        if reason is not None:
            self.rejects[f"{pgn}:{reason}"] += 1
            return []
        self.records += 1
        return [record]

    # ---------------------------------------------------------------- fields
    def _raw(self, pgn: int, data: bytes) -> dict[str, float] | None:
        m = self._msgs[pgn]
        if len(data) < _MIN_BYTES[pgn]:
            self.rejects[f"{pgn}:short_frame"] += 1
            return None
        if len(data) < m.length:
            data = data + b"\xff" * (m.length - len(data))
        # unscaled, no choice names: each signal's raw number
        return cast("dict[str, float]", m.decode(data[: m.length], scaling=False, decode_choices=False))

    def _value(self, pgn: int, raw: dict[str, float], name: str, what: str) -> float | None:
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
                self.rejects[
                    f"{pgn}:cog_magnetic" if ref == COG_REF_MAGNETIC else f"{pgn}:cog_reference_unknown"
                ] += 1
                return None
            cog = self._value(pgn, raw, "COG", "cog")
            sog = self._value(pgn, raw, "SOG", "sog") if cog is not None else None
            if cog is None or sog is None:
                return None
            if cog >= 2 * math.pi + 1e-4:  # one LSB over: 2 pi rounded up, i.e. north
                self.rejects[f"{pgn}:out_of_range_cog"] += 1
                return None
            return SpeedCourse(t_s, sog, wrap_2pi(cog), source)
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
            which = "latitude" if abs(lat) > 90.0 else "longitude"
            self.rejects[f"{pgn}:out_of_range_{which}"] += 1
            return None
        height = None
        if pgn == PGN_GNSS_POSITION:
            sig = self._signals[pgn]["Altitude"]
            alt_raw = int(raw["Altitude"])
            height = None if alt_raw >= _limits(sig)[0] - 2 else alt_raw * sig.scale
        return Position(t_s, math.radians(lat), math.radians(lon), height, None, source)
