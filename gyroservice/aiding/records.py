"""The aiding records the navigation filter consumes: one measurement each, stamped on
the IMU's data clock (``t_s``, the same clock as :attr:`gyroservice.samples.ImuBlock.t_s`).

Whoever receives the message (the daemon's aiding reader, ``replay``) maps its arrival
to the data clock; ``source`` names where it came from (``"n2k:129026"``,
``"0183:RMC"``, ...) for the status counters. Angles are true (not magnetic),
clockwise from north, rad; speeds m/s; positions WGS84 geodetic.
"""

from __future__ import annotations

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
