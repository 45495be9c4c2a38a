"""Physical constants and unit conversions, each defined once (units in the names).

Multiply a value in the unit on the right of ``_PER_`` to get the unit on the left:
``rate_rad_s = rate_dph * RAD_S_PER_DPH``. WGS84 values from NIMA TR8350.2;
``gyroservice.earth`` derives the ellipsoid's other parameters from these.
"""

from __future__ import annotations

import math

#: WGS84 Earth rotation rate (inertial), rad/s.
OMEGA_IE_RAD_S = 7.292115e-5
#: WGS84 semi-major axis, m.
A_M = 6378137.0
#: WGS84 flattening (dimensionless).
F = 1.0 / 298.257223563
#: WGS84 geocentric gravitational constant (with atmosphere), m^3/s^2.
GM_M3_S2 = 3.986004418e14
#: WGS84 normal gravity at the equator, m/s^2.
GAMMA_E_MPS2 = 9.7803253359
#: WGS84 normal gravity at the poles, m/s^2.
GAMMA_P_MPS2 = 9.8321849378
#: Standard gravity, the unit "g" of accelerometer data sheets, m/s^2.
G0_MPS2 = 9.80665

#: Seconds per hour.
S_PER_H = 3600.0
#: sqrt(s) per sqrt(h): the factor between deg/sqrt(h) and deg/sqrt(s).
SQRT_S_PER_SQRT_H = 60.0
#: Radians per degree.
RAD_PER_DEG = math.pi / 180.0
#: Degrees per radian.
DEG_PER_RAD = 180.0 / math.pi
#: Radians per arc second.
RAD_PER_ARCSEC = math.pi / 180.0 / 3600.0
#: rad/s per deg/h (gyro bias and drift figures).
RAD_S_PER_DPH = math.pi / 180.0 / 3600.0
#: rad/sqrt(s) per deg/sqrt(h) (gyro angle random walk).
RAD_SQRT_S_PER_DPSH = math.pi / 180.0 / 60.0
#: m/s^2 per micro-g (accelerometer bias figures).
MPS2_PER_UG = G0_MPS2 * 1e-6
#: Ratio per part per million (scale-factor figures).
PER_PPM = 1e-6
