"""PSINS ``.imu`` files written by the tests (the format of gyroservice.io_psins): header
rows as the toolbox lays them out, integer counts with the remainder carried."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: the g of the real recording's header (m/s^2): it also scales the accelerometer counts
G_HEADER = 9.780327

COMMENTS = """% PSINS-format SIMU log file. (DO NOT EDIT!)
% written by the test
% 1st line of the data includes(maybe inaccurate):
%   [pitch0(deg), roll0(deg), yaw0(deg), VE0(m/s), VN0(m/s), VU0(m/s)].
% 2nd line of the data includes:
%   [latitude0(deg), longitude0(deg), height0(m), t0(s), sampling-interval(ms), g(m/s^2)].
% 3rd line of the data includes:
%   [gf_x, gf_y, gf_z, af_x, af_y, af_z]

"""


def write_psins(
    path: Path,
    counts: np.ndarray,
    *,
    yaw_ccw_deg: float = -90.6,
    lat: float = 34.25,
    lon: float = 108.9,
    h: float = 380.0,
    t0: float = 0.0,
    interval_ms: float = 10.0,
    g: float = G_HEADER,
    gscale: float = 0.1,
    ascale: float = 125.0,
    att=(0.0, 0.0),
    vel=(0.0, 0.0, 0.0),
) -> Path:
    """A PSINS .imu file as the toolbox lays it out: comments, three header rows (a
    trailing 0 on each when the rows have a dither column), one row per sample."""
    counts = np.asarray(counts)
    tail = " 0" if counts.shape[1] == 7 else ""
    rows = [
        f"{att[0]:f} {att[1]:f} {yaw_ccw_deg:f} {vel[0]:f} {vel[1]:f} {vel[2]:f}{tail}",
        f"{lat:.8f} {lon:.8f} {h:.3f} {t0:.8f} {interval_ms:.8f} {g:f}{tail}",
        f"{gscale:f} {gscale:f} {gscale:f} {ascale:.3f} {ascale:.3f} {ascale:.3f}{tail}",
        "",
    ]
    body = "\n".join(" ".join(str(int(v)) for v in r) for r in counts)
    path.write_text(COMMENTS + "\n".join(rows) + "\n" + body + "\n")
    return path


def carried_counts(increments: np.ndarray, lsb: np.ndarray) -> np.ndarray:
    """Integer counts with the remainder carried: differences of the truncated cumulative
    sums of increments / lsb (so any run of rows sums to within one count of the truth)."""
    return np.diff(
        np.vstack([np.zeros((1, increments.shape[1])), np.fix(np.cumsum(increments / lsb, axis=0))]), axis=0
    )


def still_counts(
    lat_deg: float,
    rph_deg: tuple[float, float, float],
    rate_hz: float,
    duration_s: float,
    *,
    gscale_arcsec: float = 0.1,
    ascale_ug_s: float = 125.0,
    g: float = G_HEADER,
) -> np.ndarray:
    """Counts (n, 6), PSINS axes RFU, of a unit at rest at ``rph_deg`` (roll, pitch,
    heading): PyPI ``python-ins`` increments (independent truth, body FRD) mapped to RFU and
    quantised with the remainder carried."""
    from pyins import sim

    from gyroservice.constants import RAD_PER_ARCSEC

    n = int(round(rate_hz * duration_s))
    t = np.arange(n + 1) / rate_hz
    _, imu = sim.generate_imu(
        t, np.tile([lat_deg, 108.9, 380.0], (n + 1, 1)), np.tile(rph_deg, (n + 1, 1)), sensor_type="increment"
    )
    dth = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:]
    dv = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:]

    def frd_to_rfu(x: np.ndarray) -> np.ndarray:
        return np.column_stack([x[:, 1], x[:, 0], -x[:, 2]])

    inc = np.hstack([frd_to_rfu(dth), frd_to_rfu(dv)])
    return carried_counts(inc, np.array([gscale_arcsec * RAD_PER_ARCSEC] * 3 + [ascale_ug_s * 1e-6 * g] * 3))
