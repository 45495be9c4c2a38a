"""WGS84 Earth model: normal gravity with height, Earth rate in NED, radii.

Sources: NIMA TR8350.2 (WGS84), Somigliana's closed formula for normal gravity on
the ellipsoid and its second-order free-air expansion in height (eq. 4-3 there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np

from .constants import A_M, G0_MPS2, GAMMA_E_MPS2, GAMMA_P_MPS2, GM_M3_S2, OMEGA_IE_RAD_S, F

__all__ = [
    "A_M",
    "B_M",
    "E2",
    "G0_MPS2",
    "GAMMA_E_MPS2",
    "GAMMA_P_MPS2",
    "GM_M3_S2",
    "K_SOMIGLIANA",
    "M_GEOD",
    "OMEGA_IE_RAD_S",
    "F",
    "Site",
    "earth_rate_ned_rad_s",
    "normal_gravity_mps2",
    "radii_m",
    "radii_m_scalar",
]

#: WGS84 semi-minor axis, m.
B_M = A_M * (1.0 - F)
#: WGS84 first eccentricity squared.
E2 = F * (2.0 - F)
#: Somigliana's constant k of the normal-gravity formula.
K_SOMIGLIANA = (B_M * GAMMA_P_MPS2 - A_M * GAMMA_E_MPS2) / (A_M * GAMMA_E_MPS2)
#: The geodetic parameter m = omega^2 a^2 b / GM.
M_GEOD = OMEGA_IE_RAD_S**2 * A_M**2 * B_M / GM_M3_S2


@dataclass(frozen=True)
class Site:
    """Geodetic position of the unit: latitude/longitude in rad, height above the ellipsoid in m."""

    latitude_rad: float
    longitude_rad: float
    height_m: float = 0.0

    @classmethod
    def from_deg(cls, latitude_deg: float, longitude_deg: float = 0.0, height_m: float = 0.0) -> Site:
        return cls(np.radians(latitude_deg), np.radians(longitude_deg), float(height_m))

    @property
    def latitude_deg(self) -> float:
        return float(np.degrees(self.latitude_rad))

    @property
    def gravity_mps2(self) -> float:
        return normal_gravity_mps2(self.latitude_rad, self.height_m)

    @property
    def earth_rate_ned_rad_s(self) -> np.ndarray:
        return earth_rate_ned_rad_s(self.latitude_rad)


def normal_gravity_mps2(latitude_rad: float, height_m: float = 0.0) -> float:
    """Magnitude of WGS84 normal gravity (gravitation plus centrifugal), m/s^2."""
    s2 = np.sin(latitude_rad) ** 2
    gamma0 = GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    h = height_m
    return float(gamma0 * (1.0 - 2.0 / A_M * (1.0 + F + M_GEOD - 2.0 * F * s2) * h + 3.0 * h * h / A_M**2))


def earth_rate_ned_rad_s(latitude_rad: float) -> np.ndarray:
    """Earth rotation rate resolved in NED, rad/s: [Omega cos L, 0, -Omega sin L]."""
    return OMEGA_IE_RAD_S * np.array([np.cos(latitude_rad), 0.0, -np.sin(latitude_rad)])


@overload
def radii_m(latitude_rad: float) -> tuple[float, float]: ...


@overload
def radii_m(latitude_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def radii_m(latitude_rad: float | np.ndarray) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
    """Meridian (north-south) and prime-vertical (east-west) radii of curvature, m (at one
    latitude in rad, or elementwise over an array of them)."""
    s2 = np.sin(latitude_rad) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    return A_M * (1.0 - E2) / w**3, A_M / w


def radii_m_scalar(latitude_rad: float) -> tuple[float, float]:
    """:func:`radii_m` of one latitude (rad) on Python floats, the same operations (the same
    bits): a filter correction or an aid's measurement, where numpy's per-call cost is most
    of the work."""
    s = math.sin(latitude_rad)
    w = math.sqrt(1.0 - E2 * (s * s))
    return A_M * (1.0 - E2) / w**3, A_M / w
