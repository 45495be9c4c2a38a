"""NMEA 0183 aiding decoder: RMC, VTG, VHW, GGA sentences (any talker) -> :mod:`.records`.

Sentences are parsed by pynmea2 with the checksum required and checked. Validity
fields are honoured: RMC status V (void), an RMC / VTG mode indicator or a GGA fix
quality that says not valid (N / 0), estimated (E / 6, dead reckoning), manual (M / 7)
or simulator (S / 8) gives no record; a VTG with only a magnetic track is refused (it
needs the magnetic variation). Every sentence that gives no record is counted in
:attr:`Nmea0183AidingDecoder.rejects` by reason (``"RMC:status_void"``, ``"bad_checksum"``,
...); other sentence types (GSV, GSA, ...) are counted in ``ignored``. Nothing raises.

* RMC -> :class:`~.records.Position` (no height) and :class:`~.records.SpeedCourse`
* VTG -> :class:`~.records.SpeedCourse`
* GGA -> :class:`~.records.Position`, height above the ellipsoid = altitude above
  mean sea level + geoidal separation (None when the separation is not given)
* VHW -> :class:`~.records.WaterSpeed`

Every number is bounded before it reaches a record (:func:`~.records.out_of_range`): a
speed above ``max_speed_mps`` (``[aiding] max_speed_kn``), a course outside [0, 360] deg,
a latitude or longitude beyond the poles or the antimeridian, a height beyond 20 km, a
non-finite data-clock stamp is counted under its reason (``"RMC:out_of_range_sog"``,
``"GGA:out_of_range_height"``, ``"bad_time"``, ...) and gives no record.

Line framing (:meth:`Nmea0183AidingDecoder.lines`) keeps at most :data:`MAX_LINE_BYTES`
of an unfinished line: memory stays bounded whatever the port sends.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import pynmea2

from ..errors import GyroserviceError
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

MPS_PER_KMH = 1.0 / 3.6
# IEC 61162-1: at most 82 characters with $ and CRLF; proprietary and 4.x sentences
# run a little longer, so lines up to this length are parsed, longer ones counted
MAX_LINE_BYTES = 256
AIDING_SENTENCES = ("RMC", "VTG", "VHW", "GGA")

# RMC / VTG mode indicator (NMEA 2.3+): A autonomous, D differential, P precise,
# R RTK fixed, F RTK float are measurements; the rest are not
_MODE_REFUSED = {"N": "mode_not_valid", "E": "mode_estimated", "M": "mode_manual", "S": "mode_simulator"}
# GGA fix quality: 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed, 5 RTK float are fixes
_GGA_REFUSED = {"0": "no_fix", "6": "mode_estimated", "7": "mode_manual", "8": "mode_simulator"}


class _Refused(GyroserviceError):
    """A sentence (or part of one) that gives no record; the reason is counted."""


def _num(text: str, what: str) -> float:
    if not text:
        raise _Refused(f"{what}_not_available")
    try:
        value = float(text)
    except ValueError:
        raise _Refused("malformed") from None
    if not math.isfinite(value):
        raise _Refused("malformed")
    return value


def _position(msg: pynmea2.NMEASentence, kind: str, t_s: float, height_m: float | None) -> Position:
    if (
        not _raw(msg, "lat")
        or not _raw(msg, "lon")
        or _raw(msg, "lat_dir") not in ("N", "S")
        or _raw(msg, "lon_dir") not in ("E", "W")
    ):
        raise _Refused("position_not_available")
    try:
        lat, lon = float(msg.latitude), float(msg.longitude)  # pynmea2: ddmm.mmm -> signed degrees
    except (ValueError, TypeError):
        raise _Refused("malformed") from None
    if not abs(lat) <= 90.0:
        raise _Refused("out_of_range_latitude")
    if not abs(lon) <= 180.0:
        raise _Refused("out_of_range_longitude")
    return Position(t_s, math.radians(lat), math.radians(lon), height_m, None, f"0183:{kind}")


def _speed_course(sog_mps: float, cog_deg: float, kind: str, t_s: float) -> SpeedCourse:
    if not sog_mps >= 0.0:
        raise _Refused("out_of_range_sog")
    if not 0.0 <= cog_deg <= 360.0:
        raise _Refused("out_of_range_cog")
    return SpeedCourse(t_s, sog_mps, wrap_2pi(math.radians(cog_deg)), f"0183:{kind}")


def _raw(msg: pynmea2.NMEASentence, name: str) -> str:
    """A field as sent (pynmea2's typed attributes turn an empty field into None and
    0.0 into a falsy float; the text is what the validity rules are about)."""
    i = msg.name_to_idx.get(name)
    return msg.data[i].strip() if i is not None and i < len(msg.data) else ""


def _check_mode(msg: pynmea2.NMEASentence, attr: str) -> None:
    mode = _raw(msg, attr)[:1]
    if mode in _MODE_REFUSED:
        raise _Refused(_MODE_REFUSED[mode])


class Nmea0183AidingDecoder:
    """Bytes or lines -> aiding records. Counters: ``lines`` seen, ``records`` made,
    ``ignored`` (other sentence types), ``rejects`` by reason. ``max_speed_mps``: the
    fastest SOG or STW taken (m/s; default 100 kn)."""

    def __init__(self, max_speed_mps: float = DEFAULT_MAX_SPEED_KN * MPS_PER_KNOT) -> None:
        self.max_speed_mps = max_speed_mps
        self.lines_seen = 0
        self.records = 0
        self.ignored = 0
        self.rejects: Counter[str] = Counter()
        self._buf = bytearray()
        self._overlong = False

    # ---------------------------------------------------------------- framing
    def lines(self, data: bytes) -> list[str]:
        """The complete lines in ``data`` (after what earlier calls left), without CR/LF;
        an over-long line is dropped and counted as ``too_long``, a non-ASCII one as
        ``malformed``."""
        out = []
        buf = self._buf
        buf += data
        while True:
            i = buf.find(b"\n")
            if i < 0:
                break
            raw = bytes(buf[:i]).strip(b"\r\n\0 ")
            del buf[: i + 1]
            if self._overlong:
                self._overlong = False
                continue
            if not raw:
                continue
            try:
                out.append(raw.decode("ascii"))
            except UnicodeDecodeError:
                self.rejects["malformed"] += 1
        if len(buf) > MAX_LINE_BYTES:
            if not self._overlong:
                self.rejects["too_long"] += 1
            self._overlong = True  # drop the rest of this line, up to its newline
            buf.clear()
        return out

    def feed(self, data: bytes, t_s: float) -> list[AidingRecord]:
        """``lines`` + ``decode_line`` for each, all stamped ``t_s``."""
        return [r for line in self.lines(data) for r in self.decode_line(line, t_s)]

    # ---------------------------------------------------------------- sentences
    def decode_line(self, line: str, t_s: float) -> list[AidingRecord]:
        """The records of one sentence (none, one, or two for RMC), stamped ``t_s``."""
        self.lines_seen += 1
        if not math.isfinite(t_s):
            self.rejects["bad_time"] += 1
            return []
        line = line.strip()
        if len(line) > MAX_LINE_BYTES:
            self.rejects["too_long"] += 1
            return []
        try:
            msg = pynmea2.parse(line, check=True)
        except pynmea2.ChecksumError as exc:
            self.rejects["bad_checksum" if "missing" not in str(exc) else "no_checksum"] += 1
            return []
        except (pynmea2.ParseError, ValueError, TypeError):  # SentenceTypeError is a ParseError
            self.rejects["malformed"] += 1
            return []
        kind = getattr(msg, "sentence_type", "")
        if kind not in AIDING_SENTENCES:
            self.ignored += 1
            return []
        parts = getattr(self, f"_{kind.lower()}")(msg, t_s)
        if "malformed" in parts:  # a field that does not parse: nothing of the sentence is trusted
            parts = ["malformed"]
        out: list[AidingRecord] = []
        for part in parts:
            reason = part if isinstance(part, str) else out_of_range(part, self.max_speed_mps)
            if reason is not None:
                self.rejects[f"{kind}:{reason}"] += 1
            else:
                out.append(part)
        self.records += len(out)
        return out

    @staticmethod
    def _parts(*makers: Callable[[], AidingRecord]) -> list[AidingRecord | str]:
        """Run each record maker; a refusal becomes its reason (a str) in the result."""
        out: list[AidingRecord | str] = []
        for make in makers:
            try:
                out.append(make())
            except _Refused as exc:
                out.append(str(exc))
        return out

    def _rmc(self, msg: pynmea2.NMEASentence, t_s: float) -> list[AidingRecord | str]:
        if _raw(msg, "status") != "A":
            return ["status_void"]
        try:
            _check_mode(msg, "mode_indicator")
        except _Refused as exc:
            return [str(exc)]
        return self._parts(
            lambda: _position(msg, "RMC", t_s, None),
            lambda: _speed_course(
                _num(_raw(msg, "spd_over_grnd"), "sog") * MPS_PER_KNOT,
                _num(_raw(msg, "true_course"), "cog"),
                "RMC",
                t_s,
            ),
        )

    def _vtg(self, msg: pynmea2.NMEASentence, t_s: float) -> list[AidingRecord | str]:
        try:
            _check_mode(msg, "faa_mode")
        except _Refused as exc:
            return [str(exc)]

        def make() -> SpeedCourse:
            if not _raw(msg, "true_track"):
                raise _Refused("cog_magnetic" if _raw(msg, "mag_track") else "cog_not_available")
            if _raw(msg, "spd_over_grnd_kts"):
                sog = _num(_raw(msg, "spd_over_grnd_kts"), "sog") * MPS_PER_KNOT
            else:
                sog = _num(_raw(msg, "spd_over_grnd_kmph"), "sog") * MPS_PER_KMH
            return _speed_course(sog, _num(_raw(msg, "true_track"), "cog"), "VTG", t_s)

        return self._parts(make)

    def _gga(self, msg: pynmea2.NMEASentence, t_s: float) -> list[AidingRecord | str]:
        quality = _raw(msg, "gps_qual")
        if quality in _GGA_REFUSED or quality == "":
            return [_GGA_REFUSED.get(quality, "no_fix")]

        def make() -> Position:
            height = None
            if _raw(msg, "altitude") and _raw(msg, "geo_sep"):
                height = _num(_raw(msg, "altitude"), "height") + _num(_raw(msg, "geo_sep"), "height")
            return _position(msg, "GGA", t_s, height)

        return self._parts(make)

    def _vhw(self, msg: pynmea2.NMEASentence, t_s: float) -> list[AidingRecord | str]:
        def make() -> WaterSpeed:
            if _raw(msg, "water_speed_knots"):
                stw = _num(_raw(msg, "water_speed_knots"), "stw") * MPS_PER_KNOT
            else:
                stw = _num(_raw(msg, "water_speed_km"), "stw") * MPS_PER_KMH
            if not stw >= 0.0:
                raise _Refused("out_of_range_stw")
            return WaterSpeed(t_s, stw, "0183:VHW")

        return self._parts(make)
