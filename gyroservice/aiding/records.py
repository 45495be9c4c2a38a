"""The aiding records the navigation filter consumes: one measurement each, stamped on
the IMU's data clock (``t_s``, the same clock as :attr:`gyroservice.samples.ImuBlock.t_s`).

Whoever receives the message (the daemon's aiding reader, ``replay``) maps its arrival
to the data clock; ``source`` names where it came from (``"n2k:129026"``,
``"0183:RMC"``, ...) for the status counters. Angles are true (not magnetic),
clockwise from north, rad; speeds m/s; positions WGS84 geodetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SpeedCourse:
    """Speed and course over ground (129026 COG & SOG rapid, RMC, VTG)."""

    t_s: float
    sog_mps: float
    cog_rad: float
    source: str


@dataclass(frozen=True)
class Position:
    """A position fix (129025 rapid, 129029 GNSS position, GGA, RMC). ``height_m`` is
    above the WGS84 ellipsoid (None when the source gives none); ``horizontal_sigma_m``
    the source's 1-sigma (None: unknown, the filter uses its configured default)."""

    t_s: float
    latitude_rad: float
    longitude_rad: float
    height_m: float | None
    horizontal_sigma_m: float | None
    source: str


@dataclass(frozen=True)
class WaterSpeed:
    """Speed through water along the hull's fore axis (128259, VHW)."""

    t_s: float
    stw_mps: float
    source: str


AidingRecord = SpeedCourse | Position | WaterSpeed


# ---------------------------------------------------------------- physical bounds
MPS_PER_KNOT = 1852.0 / 3600.0
#: a ship's top speed over ground or through water unless the config says otherwise
#: (``[aiding] max_speed_kn``)
DEFAULT_MAX_SPEED_KN = 100.0
#: the highest ``[aiding] max_speed_kn`` the config accepts; the navigation filter's
#: measurements refuse anything faster whatever the config
MAX_SPEED_CEILING_KN = 1000.0
#: a height above the ellipsoid further than this from it is no ship's (and no GNSS
#: receiver's on one): the deepest geoid undulation is ~106 m, aircraft stay below 20 km
MAX_ABS_HEIGHT_M = 20_000.0
#: a position sigma above this is no fix (the Earth's quarter meridian)
MAX_SIGMA_M = 1.0e7
TWO_PI = 2.0 * math.pi


def wrap_2pi(angle_rad: float) -> float:
    """``angle_rad`` (finite) in [0, 2 pi): Python's ``%`` gives exactly 2 pi for a tiny
    negative angle, which is folded to 0."""
    r = angle_rad % TWO_PI
    return 0.0 if r >= TWO_PI else r


def out_of_range(
    record: AidingRecord, max_speed_mps: float = DEFAULT_MAX_SPEED_KN * MPS_PER_KNOT
) -> str | None:
    """Why ``record``'s numbers are not physical (``"bad_time"``, ``"out_of_range_sog"``,
    ``"out_of_range_cog"``, ``"out_of_range_stw"``, ``"out_of_range_latitude"``,
    ``"out_of_range_longitude"``, ``"out_of_range_height"``, ``"out_of_range_sigma"``), or
    None when every number is finite and within its bounds: speeds in [0, ``max_speed_mps``]
    (m/s), course in [0, 2 pi) rad, |latitude| <= pi/2, |longitude| <= pi, |height| <=
    :data:`MAX_ABS_HEIGHT_M`, a sigma positive and at most :data:`MAX_SIGMA_M`. NaN fails
    every comparison below, so it is out of range too."""
    if not math.isfinite(record.t_s):
        return "bad_time"
    if isinstance(record, SpeedCourse):
        if not 0.0 <= record.sog_mps <= max_speed_mps:
            return "out_of_range_sog"
        if not 0.0 <= record.cog_rad < TWO_PI:
            return "out_of_range_cog"
        return None
    if isinstance(record, WaterSpeed):
        return None if 0.0 <= record.stw_mps <= max_speed_mps else "out_of_range_stw"
    if not abs(record.latitude_rad) <= 0.5 * math.pi:
        return "out_of_range_latitude"
    if not abs(record.longitude_rad) <= math.pi:
        return "out_of_range_longitude"
    if record.height_m is not None and not abs(record.height_m) <= MAX_ABS_HEIGHT_M:
        return "out_of_range_height"
    if record.horizontal_sigma_m is not None and not 0.0 < record.horizontal_sigma_m <= MAX_SIGMA_M:
        return "out_of_range_sigma"
    return None
