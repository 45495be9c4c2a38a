"""Independent truth for the heave tests: python-ins makes the IMU data of a rolling,
pitching hull whose output reference point heaves, surges and sways as given; the IMU is
``ARM_V_M`` from that point (vessel FRD) and its box may be mounted off the hull's axes.
Noise: FOG-class white noise, a low-passed part and an accelerometer bias drift."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, UG, low_passed, white

RATE = 50.0
LAT_DEG, LON_DEG = 45.0, 10.0
HEADING_DEG = 30.0
ARM_V_M = (3.0, 4.0, 0.0)  # 5 m from the IMU to the reference point, vessel FRD
EARTH_RADIUS_M = 6378137.0


def swell(
    rng: np.random.Generator, t: np.ndarray, rms_m: float, periods_s: tuple[float, float]
) -> np.ndarray:
    """A random swell: 40 sinusoids, periods uniform in ``periods_s``, Rayleigh amplitudes
    scaled to ``rms_m``, random phases."""
    per = rng.uniform(*periods_s, 40)
    amp = rng.rayleigh(1.0, 40)
    amp *= rms_m / math.sqrt(0.5 * float(np.sum(amp**2)))
    ph = rng.uniform(0.0, 2.0 * np.pi, 40)
    return (amp[:, None] * np.sin(2 * np.pi * t[None, :] / per[:, None] + ph[:, None])).sum(axis=0)


def hull(
    duration_s: float,
    heave_up_m,
    surge_m=None,
    sway_m=None,
    seed: int = 1,
    *,
    rate_hz: float = RATE,
    mount_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    heading_deg: float = HEADING_DEG,
    lat_deg: float = LAT_DEG,
    lon_deg: float = LON_DEG,
    height_m: float = 0.0,
    speed_mps: float = 0.0,
    turn_deg=None,
):
    """python-ins IMU data (rate rad/s, specific force m/s^2, FRD; FOG noise, a low-passed
    part and a bias ramp) of a rolling, pitching hull whose reference point heaves (up),
    surges and sways as given (functions of t), the box mounted ``mount_deg`` (roll, pitch,
    heading about the vessel's axes) off, under way at ``speed_mps`` along the heading,
    which turns by ``turn_deg(t)`` (deg); returns (t, truth dict, gyro, accel, C_nb of the
    box at every t); the truth's ``v_ned_mps`` is the track's velocity at each sample."""
    from pyins import sim  # type: ignore[import-untyped]

    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n + 1) / rate_hz
    roll = 4.0 * np.sin(2 * np.pi * t / 9.0 + 0.2)
    pitch = 1.5 * np.sin(2 * np.pi * t / 6.5 + 1.0)
    heading = np.full_like(t, heading_deg) + (0.0 if turn_deg is None else turn_deg(t))
    hull_rot = Rotation.from_euler("ZYX", np.column_stack([heading, pitch, roll]), degrees=True)  # C_v^n
    box = hull_rot * Rotation.from_euler("xyz", mount_deg, degrees=True)  # C_b^n = C_v^n C_b^v
    h = heave_up_m(t)
    su = np.zeros_like(t) if surge_m is None else surge_m(t)
    sw = np.zeros_like(t) if sway_m is None else sway_m(t)
    psi = np.radians(heading)
    track_v = speed_mps * np.column_stack([np.cos(psi), np.sin(psi), np.zeros_like(t)])
    track = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (track_v[1:] + track_v[:-1]) / rate_hz, axis=0)]
    )
    ref_n = track + np.column_stack(
        [su * np.cos(psi) - sw * np.sin(psi), su * np.sin(psi) + sw * np.cos(psi), -h]
    )
    imu_n = ref_n - hull_rot.apply(np.asarray(ARM_V_M))  # the IMU, the arm back from the point
    lla = np.column_stack(
        [
            lat_deg + np.degrees(imu_n[:, 0] / EARTH_RADIUS_M),
            lon_deg + np.degrees(imu_n[:, 1] / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg)))),
            height_m - imu_n[:, 2],
        ]
    )
    rph_box = np.degrees(box.as_euler("ZYX"))[:, ::-1]
    rph_box[:, 2] = np.unwrap(rph_box[:, 2], period=360.0)
    _, imu = sim.generate_imu(t, lla, rph_box, sensor_type="increment")
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * rate_hz
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * rate_hz
    g = g + white(rng, n, FOG_ARW_RAD_SQRT_S, rate_hz)
    a = (
        a
        + white(rng, n, FOG_VRW_MPS_SQRT_S, rate_hz)
        + low_passed(rng, n, FOG_VRW_MPS_SQRT_S, rate_hz, 2.0)
        + np.array([2e-4, -1e-4, 3e-4])  # bias, and a drift of 20 ug an hour
        + np.outer(t[1:] / 3600.0, [0.0, 20 * UG, 20 * UG])
    )
    truth = {
        "heave_m": h[1:],
        "surge_m": su[1:],
        "sway_m": sw[1:],
        "rate_mps": np.gradient(h, 1 / rate_hz)[1:],
        "v_ned_mps": track_v[1:],
    }
    return t[1:], truth, g, a, box.as_matrix()
