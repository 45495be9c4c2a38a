"""NMEA 0183 / IEC 61162-1 heading sentences: THS, HDT, ROT (talker HE, gyrocompass).

* ``$HETHS,123.4,A*hh`` true heading in degrees with the IEC 61162-1 mode indicator:
  A autonomous (a valid heading), E estimated (valid, but degraded: its 1-sigma is above
  ``[output.nmea0183] estimated_sigma_deg`` or the configured aiding has been lost for
  ``[aiding] lost_after_s``; :func:`ths_mode`), V not valid (empty field).
* ``$HEHDT,123.4,T*hh`` true heading; invalid → empty field (``$HEHDT,,T*hh``).
* ``$HEROT,-1.5,A*hh`` rate of turn in deg/min, negative = bow to port; A valid / V not.

Heading is printed with one decimal (0.1 deg ≈ 1.7 mrad, the resolution repeaters and
autopilots read; ``heading_decimals=2`` is available). A NaN is never printed. Sentences
end with CRLF; the checksum is the XOR of the bytes between ``$`` and ``*`` as two
uppercase hex digits.
"""

from __future__ import annotations

import math

from ..constants import DEG_PER_RAD

TALKER_GYRO = "HE"
S_PER_MIN = 60.0
HEADING_DECIMALS_DEFAULT = 1
ROT_DECIMALS_DEFAULT = 1


def checksum(body: str) -> str:
    """XOR of the characters of ``body`` (the text between ``$`` and ``*``), 2 hex digits."""
    value = 0
    for byte in body.encode("ascii"):
        value ^= byte
    return f"{value:02X}"


def sentence(body: str) -> str:
    """``$body*hh\\r\\n``."""
    return f"${body}*{checksum(body)}\r\n"


def _fmt(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]  # never print "-0.0"
    return text


def format_heading_deg(heading_rad: float | None, decimals: int = HEADING_DECIMALS_DEFAULT) -> str:
    """Heading in degrees wrapped into [0, 360) after rounding; '' when missing/non-finite."""
    if heading_rad is None or not math.isfinite(heading_rad):
        return ""
    deg = round(math.fmod(heading_rad * DEG_PER_RAD, 360.0), decimals)
    if deg < 0.0:
        deg = round(deg + 360.0, decimals)
    if deg >= 360.0:
        deg = 0.0
    return _fmt(deg + 0.0, decimals)


def format_rot_deg_min(rate_rad_s: float | None, decimals: int = ROT_DECIMALS_DEFAULT) -> str:
    """Rate of turn in deg/min; '' when missing/non-finite."""
    if rate_rad_s is None or not math.isfinite(rate_rad_s):
        return ""
    return _fmt(rate_rad_s * DEG_PER_RAD * S_PER_MIN, decimals)


THS_AUTONOMOUS, THS_ESTIMATED, THS_INVALID = "A", "E", "V"


def ths_mode(heading_rad: float | None, sigma_rad: float | None, sigma_limit_rad: float,
             aiding_lost: bool) -> tuple[str, str | None]:
    """THS mode indicator and, for E, why: V without a heading; E when the heading's
    1-sigma is above ``sigma_limit_rad`` or ``aiding_lost``; else A. An unknown sigma
    (None) alone does not make the heading estimated."""
    if heading_rad is None or not math.isfinite(heading_rad):
        return THS_INVALID, None
    if sigma_rad is not None and sigma_rad > sigma_limit_rad:
        return THS_ESTIMATED, (f"heading sigma {sigma_rad * DEG_PER_RAD:.3g} deg above "
                               f"{sigma_limit_rad * DEG_PER_RAD:.3g} deg")
    if aiding_lost:
        return THS_ESTIMATED, "aiding lost"
    return THS_AUTONOMOUS, None


def ths(heading_rad: float | None, talker: str = TALKER_GYRO, decimals: int = HEADING_DECIMALS_DEFAULT,
        estimated: bool = False) -> str:
    """THS; mode V when the heading is missing, else E if ``estimated``, else A."""
    field = format_heading_deg(heading_rad, decimals)
    mode = THS_INVALID if not field else THS_ESTIMATED if estimated else THS_AUTONOMOUS
    return sentence(f"{talker}THS,{field},{mode}")


def hdt(heading_rad: float | None, talker: str = TALKER_GYRO, decimals: int = HEADING_DECIMALS_DEFAULT) -> str:
    return sentence(f"{talker}HDT,{format_heading_deg(heading_rad, decimals)},T")


def rot(rate_rad_s: float | None, talker: str = TALKER_GYRO, decimals: int = ROT_DECIMALS_DEFAULT) -> str:
    field = format_rot_deg_min(rate_rad_s, decimals)
    return sentence(f"{talker}ROT,{field},{'A' if field else 'V'}")


def cycle_bits(talker: str = TALKER_GYRO, heading_decimals: int = HEADING_DECIMALS_DEFAULT) -> int:
    """Line bits of one THS + HDT + ROT cycle at its longest ordinary width (heading 359.9...,
    rate of turn -999.9 deg/min), 10 bits a character (8N1)."""
    h = math.radians(359.9)
    text = ths(h, talker, heading_decimals) + hdt(h, talker, heading_decimals) + rot(math.radians(-999.9 / 60))
    return 10 * len(text)


def parse_sentence(line: str) -> list[str]:
    """Split a sentence into fields after verifying its checksum (raises ValueError)."""
    text = line.strip()
    if not text.startswith("$") or "*" not in text:
        raise ValueError(f"not an NMEA sentence: {line!r}")
    body, _, given = text[1:].rpartition("*")
    if checksum(body) != given.upper():
        raise ValueError(f"bad checksum in {line!r}")
    return body.split(",")
