"""Independent truth for the navigation tests: a ship under way, its IMU increments made
by PyPI ``python-ins`` (``pyins.sim.generate_imu``, its own Earth model and its own
trajectory-to-IMU integration), not by the project's simulator.

The ship (issue 12): from rest, a smooth speed-up to ``speed_mps`` along its heading,
sea-state sway (roll 4 deg / 9 s, pitch 1.5 deg / 6 s, random phases) throughout, and
turns of given angles (a raised-cosine rate of turn, peak ``turn_rate_dps``), and, with
``stop_s``, a smooth stop back to rest. The course
over ground is the heading (no leeway, no current). Everything SI, body FRD, NED.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

DEG = np.pi / 180.0
#: Turns of issue 12's 15-min run: (angle deg, start s).
TURNS_15MIN = ((90.0, 150.0), (-120.0, 400.0), (45.0, 650.0))


@dataclass(frozen=True)
class ShipTruth:
    """``t_s`` (n+1,) trajectory times from 0; the IMU samples are the n intervals
    between them, stamped at their ends (``t_s[1:]``). ``lla`` (lat, lon rad, height m),
    ``rph_rad`` (roll, pitch, heading), ``v_ned_mps`` at every ``t_s``; ``gyro_rad_s``,
    ``accel_mps2`` (n, 3) interval means (pyins increments / dt); ``heading_rate_rad_s``
    the true rate of change of heading at every ``t_s``."""

    t_s: np.ndarray
    lla: np.ndarray
    rph_rad: np.ndarray
    v_ned_mps: np.ndarray
    gyro_rad_s: np.ndarray
    accel_mps2: np.ndarray
    heading_rate_rad_s: np.ndarray

    def C_bn(self, k: int) -> np.ndarray:
        from gyroservice.attitude import dcm_bn_from_euler

        return dcm_bn_from_euler(*self.rph_rad[k])


def _turns(t: np.ndarray, turns: tuple, peak_dps: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading change (rad) and its rate (rad/s) of raised-cosine turns."""
    psi = np.zeros_like(t)
    rate = np.zeros_like(t)
    for angle_deg, t0 in turns:
        d = 2.0 * abs(angle_deg) / peak_dps
        x = np.clip(t - t0, 0.0, d)
        a = angle_deg * DEG
        psi += a / d * (x - d / (2 * np.pi) * np.sin(2 * np.pi * x / d))
        inside = (t > t0) & (t < t0 + d)
        rate += np.where(inside, a / d * (1.0 - np.cos(2 * np.pi * x / d)), 0.0)
    return psi, rate


@lru_cache(maxsize=8)
def ship_truth(rate_hz: float = 100.0, duration_s: float = 900.0, *, lat_deg: float = 45.0, heading0_deg: float = 30.0,
               speed_mps: float = 5.0, start_s: float = 20.0, speed_up_s: float = 60.0, turns: tuple = TURNS_15MIN,
               turn_rate_dps: float = 3.0, roll_deg: float = 4.0, roll_period_s: float = 9.0, pitch_deg: float = 1.5,
               pitch_period_s: float = 6.0, stop_s: float | None = None, seed: int = 0) -> ShipTruth:
    """The ship's truth and its error-free IMU data (see the module docstring). Cached."""
    from pyins import sim

    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n + 1) / rate_hz
    dpsi, heading_rate = _turns(t, turns, turn_rate_dps)
    heading = heading0_deg * DEG + dpsi
    ph_r, ph_p = rng.uniform(0, 2 * np.pi, 2)
    roll = roll_deg * DEG * np.sin(2 * np.pi * t / roll_period_s + ph_r)
    pitch = pitch_deg * DEG * np.sin(2 * np.pi * t / pitch_period_s + ph_p)
    x = np.clip((t - start_s) / speed_up_s, 0.0, 1.0)
    speed = speed_mps * x * x * (3.0 - 2.0 * x)  # smoothstep from rest
    if stop_s is not None:  # and back to rest, in the same time
        y = np.clip((t - stop_s) / speed_up_s, 0.0, 1.0)
        speed *= 1.0 - y * y * (3.0 - 2.0 * y)
    v = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), np.zeros_like(t)])
    rph_deg = np.column_stack([roll, pitch, heading]) / DEG
    traj, imu = sim.generate_imu(t, np.array([lat_deg, 10.0, 0.0]), rph_deg, v, sensor_type="increment")
    dt = 1.0 / rate_hz
    gyro = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] / dt
    accel = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] / dt
    lla = traj[["lat", "lon", "alt"]].to_numpy().copy()
    lla[:, :2] *= DEG
    return ShipTruth(t, lla, np.column_stack([roll, pitch, heading]), traj[["VN", "VE", "VD"]].to_numpy(),
                     gyro, accel, heading_rate)


def position_error_ned_m(lla_est: np.ndarray, lla_true: np.ndarray) -> np.ndarray:
    """Estimate minus truth in metres north, east, down (small differences)."""
    from gyroservice.earth import radii_m

    rm, rn = radii_m(lla_true[0])
    return np.array([(lla_est[0] - lla_true[0]) * (rm + lla_true[2]),
                     (lla_est[1] - lla_true[1]) * (rn + lla_true[2]) * np.cos(lla_true[0]),
                     -(lla_est[2] - lla_true[2])])


def fog_class_profile(rate_hz: float = 100.0):
    """Issue 12's FOG class: ARW 0.0005 deg/sqrt(h), gyro bias 0.003 deg/h, 30 ppm scale
    factor; accelerometers as the fog100 profile (50 ug bias, 10 ug instability, 10 ug/sqrt(Hz))."""
    from gyroservice.config.profiles import SensorProfile

    return SensorProfile(name="FOG class (issue 12)", rate_hz=rate_hz, gyro_bias_sigma_dph=0.003, gyro_arw_dpsh=0.0005,
                         gyro_bias_instability_dph=0.0, accel_bias_sigma_ug=50.0, accel_vrw_mpsph=0.005884,
                         accel_bias_instability_ug=10.0, gyro_scale_factor_sigma_ppm=30.0)


def draw_errors(profile, rng: np.random.Generator):
    """One unit's errors from the profile: turn-on biases, gyro scale factors, noise."""
    from gyroservice.sim.imu import ImuErrors

    e = ImuErrors.from_profile(profile, rng)
    sf = rng.normal(0.0, (profile.gyro_scale_factor_sigma_ppm or 0.0) * 1e-6, 3)
    return ImuErrors(gyro_matrix=np.diag(sf), gyro_bias_rad_s=e.gyro_bias_rad_s, accel_bias_mps2=e.accel_bias_mps2,
                     gyro_arw_rad_sqrt_s=e.gyro_arw_rad_sqrt_s, accel_vrw_mps_sqrt_s=e.accel_vrw_mps_sqrt_s,
                     gyro_bias_instability_rad_s=e.gyro_bias_instability_rad_s,
                     accel_bias_instability_mps2=e.accel_bias_instability_mps2)


def noisy_blocks(truth: ShipTruth, errors, seed: int, block_s: float = 1.0, noise: str = "white",
                 start: int = 0, stop: int | None = None):
    """ImuBlocks of the truth with ``errors`` (the project's error model: matrix, bias,
    white noise, bias instability) or, ``noise="lowpassed"``, the white parts replaced by
    tests/imu_errors.py's low-passed (an internal filter at 30 Hz or 0.4 x the rate) and
    quantised noise."""
    from gyroservice.samples import ImuBlock
    from gyroservice.sim.imu import ImuErrors, NoiseSource, measure

    rate_hz = 1.0 / (truth.t_s[1] - truth.t_s[0])
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(seed)
    stop = len(truth.gyro_rad_s) if stop is None else stop
    white = noise == "white"
    src = NoiseSource(errors if white else ImuErrors(gyro_bias_instability_rad_s=errors.gyro_bias_instability_rad_s,
                                                     accel_bias_instability_mps2=errors.accel_bias_instability_mps2),
                      dt, rng)
    per = max(1, int(round(block_s * rate_hz)))
    if not white:
        import imu_errors as ie
    for k in range(start, stop, per):
        sl = slice(k, min(k + per, stop))
        g, a = measure(truth.gyro_rad_s[sl], truth.accel_mps2[sl], errors)
        g, a = src.add(g, a)
        if not white:
            n = len(g)
            cut = min(30.0, 0.4 * rate_hz)
            g = g + ie.low_passed(rng, n, errors.gyro_arw_rad_sqrt_s, rate_hz, cut)
            a = a + ie.low_passed(rng, n, errors.accel_vrw_mps_sqrt_s, rate_hz, cut)
            g = ie.quantise(g, ie.KVH_ANGLE_LSB_RAD / 64, dt, carry=True)
            a = ie.quantise(a, ie.KVH_VELOCITY_LSB_MPS / 16, dt, carry=True)
        yield ImuBlock(truth.t_s[1:][sl], g, a, np.ones(len(g), dtype=bool))


def aligned_solution(truth: ShipTruth, errors, profile, rng: np.random.Generator, align_s: float = 300.0, k: int = 0):
    """The Solution a still-base gyrocompass of ``align_s`` leaves at sample ``k``: its
    errors balance the unit's biases (heading = -b_E / (W cos L), north tilt = -b_aE / g,
    east tilt = b_aN / g) plus the white-noise part of the still bound, and its sigmas are
    that bound with the bias floor (what the still aligners report with a profile)."""
    from gyroservice.aligners.base import Solution
    from gyroservice.quat import exp_so3
    from gyroservice.earth import OMEGA_IE_RAD_S, normal_gravity_mps2

    lat = truth.lla[k, 0]
    C_bn = truth.C_bn(k)
    w_h = OMEGA_IE_RAD_S * np.cos(lat)
    g = normal_gravity_mps2(lat)
    b_n = C_bn.T @ errors.gyro_bias_rad_s
    a_n = C_bn.T @ errors.accel_bias_mps2
    s_head = errors.gyro_arw_rad_sqrt_s / (w_h * np.sqrt(align_s))
    s_tilt = errors.accel_vrw_mps_sqrt_s / (g * np.sqrt(align_s))
    phi = np.array([-a_n[1] / g + rng.normal(0, s_tilt), a_n[0] / g + rng.normal(0, s_tilt),
                    -b_n[1] / w_h + rng.normal(0, s_head)])
    C_nb_est = exp_so3(phi) @ C_bn.T
    head_sigma = np.hypot(s_head, profile.gyro_bias_sigma_rad_s / w_h)
    tilt_sigma = np.hypot(s_tilt, profile.accel_bias_sigma_mps2 / g)
    return Solution("synthetic-still", C_nb_est.T, float(np.degrees(head_sigma)), float(np.degrees(tilt_sigma)),
                    duration_s=align_s, sigma_basis="still-base bound + bias floor")
