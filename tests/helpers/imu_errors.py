"""Independent test data for the static aligners: truth from PyPI ``python-ins`` (its
trajectory-to-IMU generator and its own Earth model, not the project's simulator), plus the
errors real units have: white noise, low-passed noise (an IMU's internal filter), delta-angle
and delta-velocity quantisation (with and without carrying the residual to the next sample),
a bias ramp, 1-sample glitches, knocks and coning.

Everything is in body FRD, NED, SI units (rad/s, m/s^2); noise densities are per sqrt(Hz)
(rad/s/sqrt(Hz) = rad/sqrt(s), m/s^2/sqrt(Hz) = m/s/sqrt(s)).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import signal

from gyroservice.attitude import dcm_bn_from_euler
from gyroservice.samples import ImuBlock

DEG = np.pi / 180.0
DPH = DEG / 3600.0  # rad/s per deg/h
UG = 9.80665e-6  # m/s^2 per micro-g

#: fog100 profile noise (config/sensors/fog100.toml): ARW 0.001 deg/sqrt(h), VRW 10 ug/sqrt(Hz)
FOG_ARW_RAD_SQRT_S = 0.001 * DEG / 60.0
FOG_VRW_MPS_SQRT_S = 10.0 * UG
#: KVH 1750 datasheet noise: ARW 0.012 deg/sqrt(h), VRW 0.12 mg/sqrt(Hz)
KVH_ARW_RAD_SQRT_S = 0.012 * DEG / 60.0
KVH_VRW_MPS_SQRT_S = 120.0 * UG
#: Delta-angle / delta-velocity LSB. The KVH 1750 sends float32 values; its internal angle
#: resolution is not in the public ICD. ASSUMED here: 2^-20 rad (0.2 arcsec) and 2^-16 m/s
#: (1.5e-5 m/s), coarse enough that one sample's rounding dwarfs the FOG's white noise at
#: 100 Hz (the case that breaks a per-sample variance), the same LSB at 1 kHz.
KVH_ANGLE_LSB_RAD = 2.0**-20
KVH_VELOCITY_LSB_MPS = 2.0**-16


@lru_cache(maxsize=64)
def pyins_static(lat_deg: float, rph_deg: tuple, rate_hz: float, duration_s: float) -> tuple:
    """pyins truth at a static pose: (t_s, gyro_rad_s, accel_mps2) as interval means
    (pyins 'increment' sensors / dt). Cached: the truth is the same for every run."""
    from pyins import sim

    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    t = np.arange(n + 1) * dt
    lla = np.tile([lat_deg, 0.0, 0.0], (n + 1, 1))
    rph = np.tile(np.asarray(rph_deg, dtype=float), (n + 1, 1))
    _, imu = sim.generate_imu(t, lla, rph, sensor_type="increment")
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] / dt
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] / dt
    return t[1:], g, a


@lru_cache(maxsize=4)
def pyins_coning(
    lat_deg: float,
    rph_deg: tuple,
    rate_hz: float,
    duration_s: float,
    amp_rad_s: float,
    freq_hz: float,
    oversample: int = 20,
) -> tuple:
    """pyins truth for classical coning about the body z axis: roll = b sin(2 pi f t),
    pitch = b cos(2 pi f t) on top of the pose, b = amp / (2 pi f), so the body rate has
    amplitude ``amp_rad_s`` on x and y and the attitude returns every period. Generated at
    ``oversample`` x the rate (pyins' spline then follows the sinusoid) and summed to
    increments at ``rate_hz``: (t_s, gyro_rad_s, accel_mps2) as interval means."""
    from pyins import sim

    fine_hz = rate_hz * oversample
    n = int(round(duration_s * fine_hz))
    t = np.arange(n + 1) / fine_hz
    b_deg = np.degrees(amp_rad_s / (2 * np.pi * freq_hz))
    rph = np.tile(np.asarray(rph_deg, dtype=float), (n + 1, 1))
    rph[:, 0] += b_deg * np.sin(2 * np.pi * freq_hz * t)
    rph[:, 1] += b_deg * np.cos(2 * np.pi * freq_hz * t)
    lla = np.tile([lat_deg, 0.0, 0.0], (n + 1, 1))
    _, imu = sim.generate_imu(t, lla, rph, sensor_type="increment")
    dth = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:].reshape(-1, oversample, 3).sum(axis=1)
    dv = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:].reshape(-1, oversample, 3).sum(axis=1)
    dt = 1.0 / rate_hz
    return (np.arange(1, len(dth) + 1) * dt), dth / dt, dv / dt


def white(rng, n: int, density: float, rate_hz: float) -> np.ndarray:
    """White noise of the given density (per sqrt(Hz)), as interval means at rate_hz."""
    return rng.standard_normal((n, 3)) * density * np.sqrt(rate_hz)


def low_passed(rng, n: int, density: float, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """White noise through a 2nd-order Butterworth low-pass (an IMU's internal filter), unit
    gain at DC: the low-frequency density is ``density``, the per-sample spread smaller."""
    b, a = signal.butter(2, cutoff_hz, fs=rate_hz)
    warm = int(5 * rate_hz / cutoff_hz)
    x = white(rng, n + warm, density, rate_hz)
    return signal.lfilter(b, a, x, axis=0)[warm:]


def quantise(x: np.ndarray, lsb: float, dt: float, carry: bool) -> np.ndarray:
    """Rates/specific forces (interval means) as the unit would send them after quantising the
    increments x*dt to ``lsb``. With ``carry`` the rounding residual goes into the next
    sample (the sum of the output increments stays within one LSB of the true sum)."""
    inc = x * dt
    if carry:
        cum = np.round(np.cumsum(inc, axis=0) / lsb)
        q = np.diff(np.vstack([np.zeros((1, x.shape[1])), cum]), axis=0) * lsb
    else:
        q = np.round(inc / lsb) * lsb
    return q / dt


def knock(
    n: int,
    rate_hz: float,
    at_s: float,
    gyro_amp_rad_s: float = 2 * DEG,
    accel_amp_mps2: float = 0.5 * 9.80665,
    freq_hz: float = 15.0,
    decay_s: float = 0.1,
) -> tuple:
    """A knock that leaves the unit where it was: the attitude and the velocity follow a
    decaying oscillation e^(-t/tau) sin(2 pi f t) from ``at_s`` and return to zero, so the
    rates and specific forces (its derivatives, peak about the amplitudes given) integrate to
    zero over the knock. Returns (gyro, accel) addends (n, 3) as interval means."""
    dt = 1.0 / rate_hz
    t = np.arange(n + 1) * dt - at_s  # interval edges
    w = 2 * np.pi * freq_hz
    env = np.where(t >= 0, np.exp(-np.clip(t, 0, None) / decay_s) * np.sin(w * t), 0.0) / w
    mean_rate = np.diff(env) / dt  # exact interval mean of d(env)/dt, peak ~1
    axes = np.array([1.0, -0.7, 0.4])
    return np.outer(mean_rate, axes) * gyro_amp_rad_s, np.outer(mean_rate, axes[::-1]) * accel_amp_mps2


@dataclass
class Case:
    """One generated run: the block and the truth (NED -> body, the pose's C_bn)."""

    block: ImuBlock
    C_bn_true: np.ndarray


def make_case(
    rng,
    *,
    lat_deg: float = 45.0,
    rph_deg=(2.0, -3.0, 30.0),
    rate_hz: float = 100.0,
    duration_s: float = 60.0,
    noise: str = "white",
    arw: float = FOG_ARW_RAD_SQRT_S,
    vrw: float = FOG_VRW_MPS_SQRT_S,
    cutoff_hz: float | None = None,
    lsb_rad: float = KVH_ANGLE_LSB_RAD,
    lsb_mps: float = KVH_VELOCITY_LSB_MPS,
    gyro_bias_rad_s=None,
    accel_bias_mps2=None,
    ramp_gyro_rad_s2=None,
    glitch: tuple | None = None,
    knock_at_s: float | None = None,
    coning: tuple | None = None,
) -> Case:
    """pyins truth + errors. ``noise``: 'white', 'lowpass' (``cutoff_hz``, default 2 Hz at
    100 Hz, 5 Hz at 1 kHz), 'quant-carry', 'quant' (white noise, then quantised). Biases are
    body-fixed constants; ``ramp_gyro_rad_s2`` a body gyro bias slope from 0 at the first
    sample; ``glitch`` = (time_s, axis, rad_s) adds one sample; ``coning`` = (amp_rad_s,
    freq_hz) uses the coning truth instead of the static one."""
    rph = tuple(float(x) for x in rph_deg)
    if coning is not None:
        t, g0, a0 = pyins_coning(lat_deg, rph, rate_hz, duration_s, float(coning[0]), float(coning[1]))
    else:
        t, g0, a0 = pyins_static(lat_deg, rph, rate_hz, duration_s)
    n = len(t)
    dt = 1.0 / rate_hz
    if noise == "lowpass":
        fc = cutoff_hz if cutoff_hz is not None else (2.0 if rate_hz <= 200 else 5.0)
        ng, na = low_passed(rng, n, arw, rate_hz, fc), low_passed(rng, n, vrw, rate_hz, fc)
    elif noise in ("white", "quant", "quant-carry"):
        ng, na = white(rng, n, arw, rate_hz), white(rng, n, vrw, rate_hz)
    else:
        raise ValueError(f"unknown noise {noise!r}")
    g = g0 + ng
    a = a0 + na
    if gyro_bias_rad_s is not None:
        g = g + np.asarray(gyro_bias_rad_s)
    if accel_bias_mps2 is not None:
        a = a + np.asarray(accel_bias_mps2)
    if ramp_gyro_rad_s2 is not None:
        g = g + np.outer(t - t[0], np.asarray(ramp_gyro_rad_s2))
    if noise.startswith("quant"):
        carry = noise == "quant-carry"
        g = quantise(g, lsb_rad, dt, carry)
        a = quantise(a, lsb_mps, dt, carry)
    if knock_at_s is not None:
        kg, ka = knock(n, rate_hz, knock_at_s)
        g, a = g + kg, a + ka
    if glitch is not None:
        g = g.copy()
        g[int(round(glitch[0] * rate_hz)), int(glitch[1])] += glitch[2]
    C_bn = dcm_bn_from_euler(*np.radians(rph))
    return Case(ImuBlock.from_arrays(t, g, a), C_bn)


def heading_sigma_bound_rad(arw: float, lat_deg: float, duration_s: float) -> float:
    """The single-position noise bound ARW / (W cos L sqrt(T)), rad."""
    return arw / (7.292115e-5 * np.cos(np.radians(lat_deg)) * np.sqrt(duration_s))
