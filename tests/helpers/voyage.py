"""Independent truth for the navigation tests: a ship under way, its IMU increments made
by PyPI ``python-ins`` (``pyins.sim.generate_imu``, its own Earth model and its own
trajectory-to-IMU integration), not by the project's simulator. Everything SI, body FRD, NED.

:func:`ship_truth`, the navigation requirement's ship: from rest, a smooth speed-up to
``speed_mps`` along its heading, sea-state sway (roll 4 deg / 9 s, pitch 1.5 deg / 6 s,
random phases) throughout, and turns of given angles (a raised-cosine rate of turn, peak
``turn_rate_dps``), and, with ``stop_s``, a smooth stop back to rest. The course over ground
is the heading (no leeway, no current).

:func:`voyage_truth`, the under-way tests' voyage: a ship that aligns at the quay (still, or
moored in a narrow-band random swell), leaves, makes three turns and steams a long straight
leg on a given course. The sea is random, not sinusoidal: every motion (roll, pitch, yaw,
surge, heave) is a sum of ``SEA_COMPONENTS`` sinusoids whose frequencies fill a narrow band
about the motion's peak frequency (a Gaussian spectrum, relative width ``SEA_BANDWIDTH``)
with random phases and amplitudes from the spectrum (Rayleigh-distributed around it), scaled
so that its rms is that of a sinusoid of the stated amplitude (amplitude / sqrt 2). The
envelope beats, the phase wanders: what a moored hull or a ship in a swell does.
:func:`daemon_voyage` runs it through the daemon's pipeline.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from gyroservice.aligners.base import Solution
    from gyroservice.config import Config
    from gyroservice.config.profiles import SensorProfile
    from gyroservice.samples import ImuBlock
    from gyroservice.sim.imu import ImuErrors

#: turns: ((angle deg, start s), ...)
Turns = tuple[tuple[float, float], ...]

DEG = np.pi / 180.0
#: Turns of the navigation requirement's 15-min run: (angle deg, start s).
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


def _turns(t: np.ndarray, turns: Turns, peak_dps: float) -> tuple[np.ndarray, np.ndarray]:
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
def ship_truth(
    rate_hz: float = 100.0,
    duration_s: float = 900.0,
    *,
    lat_deg: float = 45.0,
    heading0_deg: float = 30.0,
    speed_mps: float = 5.0,
    start_s: float = 20.0,
    speed_up_s: float = 60.0,
    turns: Turns = TURNS_15MIN,
    turn_rate_dps: float = 3.0,
    roll_deg: float = 4.0,
    roll_period_s: float = 9.0,
    pitch_deg: float = 1.5,
    pitch_period_s: float = 6.0,
    stop_s: float | None = None,
    seed: int = 0,
) -> ShipTruth:
    """The ship's truth and its error-free IMU data (see the module docstring). Cached."""
    from pyins import sim  # type: ignore[import-untyped]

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
    return ShipTruth(
        t,
        lla,
        np.column_stack([roll, pitch, heading]),
        traj[["VN", "VE", "VD"]].to_numpy(),
        gyro,
        accel,
        heading_rate,
    )


def position_error_ned_m(lla_est: np.ndarray, lla_true: np.ndarray) -> np.ndarray:
    """Estimate minus truth in metres north, east, down (small differences)."""
    from gyroservice.earth import radii_m

    rm, rn = radii_m(lla_true[0])
    return np.array(
        [
            (lla_est[0] - lla_true[0]) * (rm + lla_true[2]),
            (lla_est[1] - lla_true[1]) * (rn + lla_true[2]) * np.cos(lla_true[0]),
            -(lla_est[2] - lla_true[2]),
        ]
    )


def fog_class_profile(rate_hz: float = 100.0) -> SensorProfile:
    """R-NAV's FOG class: ARW 0.0005 deg/sqrt(h), gyro bias 0.003 deg/h, 30 ppm scale
    factor; accelerometers as the fog100 profile (50 ug bias, 10 ug instability, 10 ug/sqrt(Hz))."""
    from gyroservice.config.profiles import SensorProfile

    return SensorProfile(
        name="FOG class (navigation requirement)",
        rate_hz=rate_hz,
        gyro_bias_sigma_dph=0.003,
        gyro_arw_dpsh=0.0005,
        gyro_bias_instability_dph=0.0,
        accel_bias_sigma_ug=50.0,
        accel_vrw_mpsph=0.005884,
        accel_bias_instability_ug=10.0,
        gyro_scale_factor_sigma_ppm=30.0,
    )


def draw_errors(profile: SensorProfile, rng: np.random.Generator) -> ImuErrors:
    """One unit's errors from the profile: turn-on biases, gyro scale factors, noise."""
    from gyroservice.sim.imu import ImuErrors

    e = ImuErrors.from_profile(profile, rng)
    sf = rng.normal(0.0, (profile.gyro_scale_factor_sigma_ppm or 0.0) * 1e-6, 3)
    return ImuErrors(
        gyro_matrix=np.diag(sf),
        gyro_bias_rad_s=e.gyro_bias_rad_s,
        accel_bias_mps2=e.accel_bias_mps2,
        gyro_arw_rad_sqrt_s=e.gyro_arw_rad_sqrt_s,
        accel_vrw_mps_sqrt_s=e.accel_vrw_mps_sqrt_s,
        gyro_bias_instability_rad_s=e.gyro_bias_instability_rad_s,
        accel_bias_instability_mps2=e.accel_bias_instability_mps2,
    )


def noisy_blocks(
    truth: ShipTruth | VoyageTruth,
    errors: ImuErrors,
    seed: int,
    block_s: float = 1.0,
    noise: str = "white",
    start: int = 0,
    stop: int | None = None,
) -> Iterator[ImuBlock]:
    """ImuBlocks of the truth with ``errors`` (the project's error model: matrix, bias,
    white noise, bias instability) or, ``noise="lowpassed"``, the white parts replaced by
    :mod:`imu_errors`'s low-passed (an internal filter at 30 Hz or 0.4 x the rate) and
    quantised noise."""
    from gyroservice.samples import ImuBlock
    from gyroservice.sim.imu import ImuErrors, NoiseSource, measure

    rate_hz = 1.0 / (truth.t_s[1] - truth.t_s[0])
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(seed)
    stop = len(truth.gyro_rad_s) if stop is None else stop
    white = noise == "white"
    src = NoiseSource(
        errors
        if white
        else ImuErrors(
            gyro_bias_instability_rad_s=errors.gyro_bias_instability_rad_s,
            accel_bias_instability_mps2=errors.accel_bias_instability_mps2,
        ),
        dt,
        rng,
    )
    per = max(1, int(round(block_s * rate_hz)))
    if not white:
        from . import imu_errors as ie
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


def aligned_solution(
    truth: ShipTruth,
    errors: ImuErrors,
    profile: SensorProfile,
    rng: np.random.Generator,
    align_s: float = 300.0,
    k: int = 0,
) -> Solution:
    """The Solution a still-base gyrocompass of ``align_s`` leaves at sample ``k``: its
    errors balance the unit's biases (heading = -b_E / (W cos L), north tilt = -b_aE / g,
    east tilt = b_aN / g) plus the white-noise part of the still bound, and its sigmas are
    that bound with the bias floor (what the still aligners report with a profile)."""
    from gyroservice.aligners.base import Solution
    from gyroservice.earth import OMEGA_IE_RAD_S, normal_gravity_mps2
    from gyroservice.quat import exp_so3

    lat = truth.lla[k, 0]
    C_bn = truth.C_bn(k)
    w_h = OMEGA_IE_RAD_S * np.cos(lat)
    g = normal_gravity_mps2(lat)
    b_n = C_bn.T @ errors.gyro_bias_rad_s
    a_n = C_bn.T @ errors.accel_bias_mps2
    s_head = errors.gyro_arw_rad_sqrt_s / (w_h * np.sqrt(align_s))
    s_tilt = errors.accel_vrw_mps_sqrt_s / (g * np.sqrt(align_s))
    phi = np.array(
        [
            -a_n[1] / g + rng.normal(0, s_tilt),
            a_n[0] / g + rng.normal(0, s_tilt),
            -b_n[1] / w_h + rng.normal(0, s_head),
        ]
    )
    C_nb_est = exp_so3(phi) @ C_bn.T
    head_sigma = np.hypot(s_head, profile.gyro_bias_sigma_rad_s / w_h)
    tilt_sigma = np.hypot(s_tilt, profile.accel_bias_sigma_mps2 / g)
    return Solution(
        "synthetic-still",
        C_nb_est.T,
        float(np.degrees(head_sigma)),
        float(np.degrees(tilt_sigma)),
        duration_s=align_s,
        sigma_basis="still-base bound + bias floor",
    )


# ---------------------------------------------------------------- the under-way voyage
SEA_COMPONENTS = 40
SEA_BANDWIDTH = 0.12  # 1-sigma of the spectrum, relative to the peak frequency
#: the swell: (amplitude, period s) of roll, pitch, yaw (deg), surge, heave (m)
SWELL = {
    "roll": (3.0, 10.0),
    "pitch": (1.5, 7.0),
    "yaw": (0.5, 12.0),
    "surge": (0.2, 25.0),
    "heave": (0.5, 8.0),
}


def narrow_band(
    t: np.ndarray, amplitude: float, period_s: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A narrow-band random process and its time derivative at ``t``: rms
    ``amplitude / sqrt(2)``, spectrum a Gaussian about ``1 / period_s`` (see the module
    docstring)."""
    f0 = 1.0 / period_s
    f = np.abs(f0 * (1.0 + SEA_BANDWIDTH * rng.standard_normal(SEA_COMPONENTS)))
    a = rng.rayleigh(1.0, SEA_COMPONENTS)
    a *= amplitude / np.sqrt(np.sum(a**2))  # rms of the sum: sqrt(sum a^2 / 2) = amplitude / sqrt 2
    ph = rng.uniform(0.0, 2.0 * np.pi, SEA_COMPONENTS)
    w = 2.0 * np.pi * f
    arg = np.outer(t, w) + ph
    return np.sin(arg) @ a, np.cos(arg) @ (a * w)


@dataclass(frozen=True)
class VoyageTruth:
    """``t_s`` (n+1,) from 0; the IMU samples are the n intervals between them, stamped at
    their ends. ``lla`` (rad, rad, m), ``rph_rad``, ``v_ned_mps`` at every ``t_s``;
    ``gyro_rad_s``, ``accel_mps2`` (n, 3) interval means; ``depart_s`` when the ship leaves
    the quay, ``leg_s`` when its last turn has ended (the straight leg begins)."""

    t_s: np.ndarray
    lla: np.ndarray
    rph_rad: np.ndarray
    v_ned_mps: np.ndarray
    gyro_rad_s: np.ndarray
    accel_mps2: np.ndarray
    depart_s: float
    leg_s: float

    def C_bn(self, k: int) -> np.ndarray:
        from gyroservice.attitude import dcm_bn_from_euler

        return dcm_bn_from_euler(*self.rph_rad[k])


def turns_to(
    course_deg: float, heading0_deg: float, depart_s: float, speed_up_s: float, peak_dps: float
) -> tuple[tuple[float, float], ...]:
    """Three turns (+90, -60, then whatever ends on ``course_deg``; starts 30 s apart
    after the speed-up) from ``heading0_deg``."""
    last = (course_deg - heading0_deg - 30.0 + 180.0) % 360.0 - 180.0
    angles = (90.0, -60.0, last)
    out, t0 = [], depart_s + speed_up_s + 10.0
    for a in angles:
        out.append((a, t0))
        t0 += 2.0 * abs(a) / peak_dps + 15.0
    return tuple(out)


@lru_cache(maxsize=8)
def voyage_truth(
    rate_hz: float = 100.0,
    *,
    lat_deg: float = 45.0,
    course_deg: float = 180.0,
    quay_swell: float = 1.0,
    quay_s: float = 240.0,
    leg_s: float = 600.0,
    speed_mps: float = 5.0,
    speed_up_s: float = 60.0,
    heading0_deg: float = 30.0,
    turn_rate_dps: float = 4.0,
    seed: int = 0,
) -> VoyageTruth:
    """The voyage (module docstring): ``quay_s`` at the quay, moored in
    ``quay_swell`` of the open sea's swell (0: still, a calm harbour; surge and heave
    included, no drift), the swell growing to the open sea's as the ship leaves; a smooth
    speed-up to ``speed_mps``; three turns ending on ``course_deg``; then ``leg_s`` straight on
    it, in the swell. Cached."""
    from pyins import sim

    rng = np.random.default_rng(seed)
    turns = turns_to(course_deg, heading0_deg, quay_s, speed_up_s, turn_rate_dps)
    a, t0 = turns[-1]
    leg0 = t0 + 2.0 * abs(a) / turn_rate_dps
    duration_s = leg0 + leg_s
    n = int(round(duration_s * rate_hz))
    t = np.arange(n + 1) / rate_hz
    sea = {k: narrow_band(t, amp, per, rng) for k, (amp, per) in SWELL.items()}
    # the swell at the quay is ``quay_swell`` of the open sea's (0: a still start in a calm
    # harbour), growing to all of it as the ship leaves (smoothstep over the speed-up)
    x = np.clip((t - quay_s) / speed_up_s, 0.0, 1.0)
    env = quay_swell + (1.0 - quay_swell) * x * x * (3.0 - 2.0 * x)
    denv = (1.0 - quay_swell) * np.where((x > 0) & (x < 1), 6.0 * x * (1.0 - x) / speed_up_s, 0.0)
    roll = env * sea["roll"][0] * DEG
    pitch = env * sea["pitch"][0] * DEG
    heading = heading0_deg * DEG + _turns(t, turns, turn_rate_dps)[0] + env * sea["yaw"][0] * DEG
    x = np.clip((t - quay_s) / speed_up_s, 0.0, 1.0)
    speed = speed_mps * x * x * (3.0 - 2.0 * x)
    course = (
        heading0_deg * DEG + _turns(t, turns, turn_rate_dps)[0]
    )  # over ground: the heading without the yaw sway
    surge_v = env * sea["surge"][1] + denv * sea["surge"][0]
    heave_v = env * sea["heave"][1] + denv * sea["heave"][0]
    along = speed + surge_v
    v = np.column_stack([along * np.cos(course), along * np.sin(course), heave_v])
    rph_deg = np.column_stack([roll, pitch, heading]) / DEG
    traj, imu = sim.generate_imu(t, np.array([lat_deg, 10.0, 0.0]), rph_deg, v, sensor_type="increment")
    dt = 1.0 / rate_hz
    gyro = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] / dt
    accel = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] / dt
    lla = traj[["lat", "lon", "alt"]].to_numpy().copy()
    lla[:, :2] *= DEG
    return VoyageTruth(
        t,
        lla,
        np.column_stack([roll, pitch, heading]),
        traj[["VN", "VE", "VD"]].to_numpy(),
        gyro,
        accel,
        quay_s,
        leg0,
    )


def daemon_config(d: Path, lat_deg: float, duration_s: float, rate_hz: float = 100.0) -> Config:
    """The daemon's defaults (method ``auto``, navigation on) at the voyage's start (lon 10,
    height 0), the ``fog100`` profile, ``[alignment] duration_s``."""
    from gyroservice.config import load_config

    from .harness import write_config

    path = write_config(
        d,
        driver="kvh1750",
        url=str(d / "cap.bin"),
        transport="file",
        rate_hz=rate_hz,
        channel="can0",
        duration_s=duration_s,
        sensor="fog100",
        level="WARNING",
    )
    text = path.read_text().replace("latitude_deg = 45.0", f"latitude_deg = {lat_deg}")
    text = text.replace("longitude_deg = 7.0", "longitude_deg = 10.0").replace(
        "height_m = 100.0", "height_m = 0.0"
    )
    path.write_text(text.replace('method = "differential"', 'method = "auto"'))
    return load_config(path)


def daemon_voyage(
    d: Path,
    quay_swell: float,
    course_deg: float,
    lat_deg: float,
    *,
    quay_s: float = 240.0,
    align_s: float = 120.0,
    seed: int = 3,
    sea_seed: int = 0,
    rate_hz: float = 100.0,
    step_s: float = 0.5,
) -> dict[str, Any]:
    """A voyage (:func:`voyage_truth`) through the daemon's pipeline in ``step_s`` steps, the
    unit's errors drawn from the profile (``seed``). Returns the truth, the pipeline, the
    rows (one per published step: sample count, heading error deg (down component of the
    rotation vector, NED), sigma deg, refinements so far, in place, state) and the
    navigation status at the departure and at the end."""
    import math

    from gyroservice.attitude import attitude_error_ned
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline

    tr = voyage_truth(
        rate_hz, lat_deg=lat_deg, course_deg=course_deg, quay_swell=quay_swell, quay_s=quay_s, seed=sea_seed
    )
    cfg = daemon_config(d, lat_deg, align_s, rate_hz)
    pipe = Pipeline(EngineOptions.from_config(cfg))
    err = draw_errors(cfg.sensor_profile, np.random.default_rng(seed))
    rows: list[tuple[Any, ...]] = []
    at_departure = None
    depart_n = int(round(tr.depart_s * rate_hz))
    for b in noisy_blocks(tr, err, seed, block_s=step_s):
        pipe.process(b)
        k = pipe.samples_in
        if at_departure is None and k >= depart_n and pipe.nav is not None:
            at_departure = pipe.navigation_status()
        if pipe.state.publishes_heading and pipe._C_nb is not None:
            e = math.degrees(float(attitude_error_ned(pipe._C_nb.T, tr.C_bn(k))[2]))
            sigma_rad, nav = pipe.snapshot.sigma_rad, pipe.nav
            assert sigma_rad is not None and nav is not None, (
                "a published heading has a sigma and a navigator"
            )
            rows.append((k, e, math.degrees(sigma_rad), pipe.realign.refinements, nav.in_place, pipe.state))
    return {
        "quay_swell": quay_swell,
        "truth": tr,
        "pipe": pipe,
        "rows": rows,
        "departure": at_departure,
        "end": pipe.navigation_status(),
    }
