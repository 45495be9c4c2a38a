"""NMEA 0183 / IEC 61162-1 heading sentences: THS, HDT, ROT (talker HE, gyrocompass).

* ``$HETHS,123.4,A*hh`` true heading in degrees with the IEC 61162-1 mode indicator:
  A autonomous (a valid heading), E estimated (still sent, but degraded: the verdict of
  :mod:`gyroservice.integrity`), V not valid (empty field).
* ``$HEHDT,123.4,T*hh`` true heading; invalid → empty field (``$HEHDT,,T*hh``).
* ``$HEROT,-1.5,A*hh`` rate of turn in deg/min, negative = bow to port; A valid / V not.

* ``$PASHR,hhmmss.sss,HHH.HH,T,+R.RR,+P.PP,+H.HH,r.rrr,p.ppp,h.hhh,D,E*hh`` attitude (the
  Applanix POS MV / NovAtel form, read by hydrographic software; :func:`pashr`).

Heading is printed with one decimal (0.1 deg ≈ 1.7 mrad, the resolution repeaters and
autopilots read; ``heading_decimals=2`` is available). A NaN is never printed. Sentences
end with CRLF; the checksum is the XOR of the bytes between ``$`` and ``*`` as two
uppercase hex digits.
"""

from __future__ import annotations

import math

from ..constants import DEG_PER_RAD
from ..integrity import Verdict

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
#: the THS mode indicator of each integrity verdict
THS_MODE: dict[Verdict, str] = {
    Verdict.VALID: THS_AUTONOMOUS,
    Verdict.ESTIMATED: THS_ESTIMATED,
    Verdict.INVALID: THS_INVALID,
}


def ths(
    heading_rad: float | None,
    talker: str = TALKER_GYRO,
    decimals: int = HEADING_DECIMALS_DEFAULT,
    estimated: bool = False,
) -> str:
    """THS; mode V when the heading is missing, else E if ``estimated``, else A."""
    field = format_heading_deg(heading_rad, decimals)
    mode = THS_INVALID if not field else THS_ESTIMATED if estimated else THS_AUTONOMOUS
    return sentence(f"{talker}THS,{field},{mode}")


def hdt(
    heading_rad: float | None, talker: str = TALKER_GYRO, decimals: int = HEADING_DECIMALS_DEFAULT
) -> str:
    return sentence(f"{talker}HDT,{format_heading_deg(heading_rad, decimals)},T")


def rot(rate_rad_s: float | None, talker: str = TALKER_GYRO, decimals: int = ROT_DECIMALS_DEFAULT) -> str:
    field = format_rot_deg_min(rate_rad_s, decimals)
    return sentence(f"{talker}ROT,{field},{'A' if field else 'V'}")


def cycle_bits(
    talker: str = TALKER_GYRO,
    heading_decimals: int = HEADING_DECIMALS_DEFAULT,
    sentences: tuple[str, ...] | list[str] = ("THS", "HDT", "ROT"),
) -> int:
    """Line bits of one cycle of ``sentences`` at their longest ordinary width (heading
    359.9..., rate of turn -999.9 deg/min; PASHR with roll, pitch -90 deg, heave -99.99 m
    and every sigma), 10 bits a character (8N1)."""
    h = math.radians(359.9)
    longest = {
        "THS": lambda: ths(h, talker, heading_decimals),
        "HDT": lambda: hdt(h, talker, heading_decimals),
        "ROT": lambda: rot(math.radians(-999.9 / 60)),
        "PASHR": lambda: pashr(
            86399.999,
            math.radians(359.99),
            math.radians(-90.0),
            math.radians(-90.0),
            -99.99,
            roll_sigma_rad=0.1,
            pitch_sigma_rad=0.1,
            heading_sigma_rad=0.1,
        ),
    }
    return 10 * sum(len(longest[name]()) for name in sentences)


def parse_sentence(line: str) -> list[str]:
    """Split a sentence into fields after verifying its checksum (raises ValueError)."""
    text = line.strip()
    if not text.startswith("$") or "*" not in text:
        raise ValueError(f"not an NMEA sentence: {line!r}")
    body, _, given = text[1:].rpartition("*")
    if checksum(body) != given.upper():
        raise ValueError(f"bad checksum in {line!r}")
    return body.split(",")


def _signed2(value: float | None) -> str:
    """``+1.23`` / ``-1.23`` (the sign always printed), '' when missing."""
    if value is None or not math.isfinite(value):
        return ""
    text = f"{value:+.2f}"
    return "+0.00" if float(text) == 0.0 else text


def pashr(
    utc_s: float,
    heading_rad: float | None,
    roll_rad: float | None,
    pitch_rad: float | None,
    heave_up_m: float | None,
    *,
    roll_sigma_rad: float | None = None,
    pitch_sigma_rad: float | None = None,
    heading_sigma_rad: float | None = None,
    aided: bool = False,
    imu_ok: bool = True,
) -> str:
    """``$PASHR`` (Applanix POS MV "attitude data", NovAtel OEM7 PASHR): UTC time of the
    data (``utc_s``, s since the epoch), true heading (deg, 0..359.99), ``T``, roll and
    pitch (deg, Tait-Bryan angles of the vessel FRD in NED: roll positive starboard down,
    i.e. port up; pitch positive bow up), heave (m, up positive), the 1-sigma of roll,
    pitch and heading (deg), the aiding flag (0 none, 1 GNSS aiding) and the IMU flag (1
    satisfactory, 0 out). A missing value is an empty field."""
    day_s = utc_s % 86400.0
    hh, rem = divmod(day_s, 3600.0)
    mm, ss = divmod(rem, 60.0)
    stamp = f"{int(hh):02d}{int(mm):02d}{ss:06.3f}"
    if stamp.endswith("60.000"):  # rounding up to the next minute: keep it a valid time
        stamp = f"{int(hh):02d}{int(mm):02d}59.999"

    def deg(x: float | None) -> float | None:
        return None if x is None else x * DEG_PER_RAD

    def sig(x: float | None) -> str:
        return "" if x is None or not math.isfinite(x) else f"{min(9.999, x * DEG_PER_RAD):.3f}"

    fields = [
        "PASHR",
        stamp,
        format_heading_deg(heading_rad, 2),
        "T",
        _signed2(deg(roll_rad)),
        _signed2(deg(pitch_rad)),
        _signed2(heave_up_m),
        sig(roll_sigma_rad),
        sig(pitch_sigma_rad),
        sig(heading_sigma_rad),
        "1" if aided else "0",
        "1" if imu_ok else "0",
    ]
    return sentence(",".join(fields))
