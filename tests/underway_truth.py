"""Independent truth for the under-way tests: a ship that aligns at the quay (still, or
moored in a narrow-band random swell), leaves, makes three turns and steams a long
straight leg on a given course, its IMU increments made by PyPI ``python-ins``
(``pyins.sim.generate_imu``), not by the project's simulator.

The sea is random, not sinusoidal: every motion (roll, pitch, yaw, surge, heave) is a sum
of ``SEA_COMPONENTS`` sinusoids whose frequencies fill a narrow band about the motion's
peak frequency (a Gaussian spectrum, relative width ``SEA_BANDWIDTH``) with random phases
and amplitudes from the spectrum (Rayleigh-distributed around it), scaled so that its rms
is that of a sinusoid of the stated amplitude (amplitude / sqrt 2). The envelope beats, the
phase wanders: what a moored hull or a ship in a swell does. Everything SI, body FRD, NED.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

DEG = np.pi / 180.0
SEA_COMPONENTS = 40
SEA_BANDWIDTH = 0.12  # 1-sigma of the spectrum, relative to the peak frequency
#: the swell: (amplitude, period s) of roll, pitch, yaw (deg), surge, heave (m)
SWELL = {"roll": (3.0, 10.0), "pitch": (1.5, 7.0), "yaw": (0.5, 12.0), "surge": (0.2, 25.0), "heave": (0.5, 8.0)}


def narrow_band(t: np.ndarray, amplitude: float, period_s: float, rng: np.random.Generator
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


def _turns(t: np.ndarray, turns: tuple, peak_dps: float) -> np.ndarray:
    """Heading change (rad) of raised-cosine turns ((angle deg, start s), ...)."""
    psi = np.zeros_like(t)
    for angle_deg, t0 in turns:
        d = 2.0 * abs(angle_deg) / peak_dps
        x = np.clip(t - t0, 0.0, d)
        psi += angle_deg * DEG / d * (x - d / (2 * np.pi) * np.sin(2 * np.pi * x / d))
    return psi


def turns_to(course_deg: float, heading0_deg: float, depart_s: float, speed_up_s: float,
             peak_dps: float) -> tuple[tuple[float, float], ...]:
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
def voyage_truth(rate_hz: float = 100.0, *, lat_deg: float = 45.0, course_deg: float = 180.0,
                 quay_swell: float = 1.0, quay_s: float = 240.0, leg_s: float = 600.0, speed_mps: float = 5.0,
                 speed_up_s: float = 60.0, heading0_deg: float = 30.0, turn_rate_dps: float = 4.0,
                 seed: int = 0) -> VoyageTruth:
    """The voyage (module docstring): ``quay_s`` at the quay, moored in
    ``quay_swell`` of the open sea's swell (0: still, a calm harbour; surge and heave
    included, no drift), the swell growing to the open sea's as the ship leaves; a smooth speed-up to ``speed_mps``; three
    turns ending on ``course_deg``; then ``leg_s`` straight on it, in the swell. Cached."""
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
    heading = heading0_deg * DEG + _turns(t, turns, turn_rate_dps) + env * sea["yaw"][0] * DEG
    x = np.clip((t - quay_s) / speed_up_s, 0.0, 1.0)
    speed = speed_mps * x * x * (3.0 - 2.0 * x)
    course = heading0_deg * DEG + _turns(t, turns, turn_rate_dps)  # over ground: the heading without the yaw sway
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
    return VoyageTruth(t, lla, np.column_stack([roll, pitch, heading]), traj[["VN", "VE", "VD"]].to_numpy(),
                       gyro, accel, quay_s, leg0)


def daemon_config(d, lat_deg: float, duration_s: float, rate_hz: float = 100.0):
    """The daemon's defaults (method ``auto``, navigation on) at the voyage's start (lon 10,
    height 0), the ``fog100`` profile, ``[alignment] duration_s``."""
    from gyroservice.analysis.demo import write_config
    from gyroservice.config import load_config

    path = write_config(d, driver="kvh1750", url=str(d / "cap.bin"), transport="file", rate_hz=rate_hz,
                        channel="can0", duration_s=duration_s, sensor="fog100", level="WARNING")
    text = path.read_text().replace("latitude_deg = 45.0", f"latitude_deg = {lat_deg}")
    text = text.replace("longitude_deg = 7.0", "longitude_deg = 10.0").replace("height_m = 100.0", "height_m = 0.0")
    path.write_text(text.replace('method = "differential"', 'method = "auto"'))
    return load_config(path)


def daemon_voyage(d, quay_swell: float, course_deg: float, lat_deg: float, *, quay_s: float = 240.0,
                  align_s: float = 120.0, seed: int = 3, sea_seed: int = 0, rate_hz: float = 100.0,
                  step_s: float = 0.5) -> dict:
    """A voyage (:func:`voyage_truth`) through the daemon's pipeline in ``step_s`` steps, the
    unit's errors drawn from the profile (``seed``). Returns the truth, the pipeline, the
    rows (one per published step: sample count, heading error deg (down component of the
    rotation vector, NED), sigma deg, refinements so far, in place, state) and the
    navigation status at the departure and at the end."""
    import math

    from nav_truth import draw_errors, noisy_blocks

    from gyroservice.attitude import attitude_error_ned
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline

    tr = voyage_truth(rate_hz, lat_deg=lat_deg, course_deg=course_deg, quay_swell=quay_swell, quay_s=quay_s,
                      seed=sea_seed)
    cfg = daemon_config(d, lat_deg, align_s, rate_hz)
    pipe = Pipeline(EngineOptions.from_config(cfg))
    err = draw_errors(cfg.sensor_profile, np.random.default_rng(seed))
    rows, at_departure = [], None
    depart_n = int(round(tr.depart_s * rate_hz))
    for b in noisy_blocks(tr, err, seed, block_s=step_s):
        pipe.process(b)
        k = pipe.samples_in
        if at_departure is None and k >= depart_n and pipe.nav is not None:
            at_departure = pipe.navigation_status()
        if pipe.state.publishes_heading and pipe._C_nb is not None:
            e = math.degrees(float(attitude_error_ned(pipe._C_nb.T, tr.C_bn(k))[2]))
            rows.append((k, e, math.degrees(pipe.snapshot.sigma_rad), pipe.realign.refinements, pipe.nav.in_place,
                         pipe.state))
    return {"quay_swell": quay_swell, "truth": tr, "pipe": pipe, "rows": rows, "departure": at_departure,
            "end": pipe.navigation_status()}
