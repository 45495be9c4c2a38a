"""The real bases as independent truth: trajectories made here (:mod:`helpers.motion`),
their error-free increments by PyPI ``python-ins`` (``pyins.sim.generate_imu(...,
sensor_type='increment')``: its own Earth model, its own trajectory-to-IMU integration),
then the tests' own sensor error model (:mod:`helpers.sensor`). Nothing here imports
``gyroservice``: the product's simulator and its aligners are what this checks.

``make_base(kind, duration_s, rate_hz, lat_deg, heading_deg, seed, sensor)`` returns
``(t_s, gyro_rad_s, accel_mps2, truth)``: IMU stamps (n,) at the ends of the sample
intervals, interval-mean rates (n, 3) rad/s and specific forces (n, 3) m/s^2 in body FRD,
and a :class:`BaseTruth` with the true attitude at every trajectory time (the last one is
the attitude at the last sample). Kinds (:data:`KINDS`; amplitudes in deg and m):

- ``still``: a fixed pose;
- ``parked-engine``: a parked vehicle with its engine running: suspension rocking
  (narrow-band, roll 0.01 rms at 1.8 Hz, pitch 0.006 rms at 1.6 Hz, heave 0.2 mm rms), tilt
  steps of 0.1-0.3 in roll and pitch once a minute, and engine lines at 15, 23 and 46 Hz
  (added to the sensor's, :data:`ENGINE_LINES`);
- ``boarding``: people boarding: knocks every ~8 s (3-8 Hz, 0.02-0.05 roll, 1 mm heave)
  and sustained tilts of 0.05-0.15 held 20-40 s;
- ``moored-yaw``: a moored ship whose head swings: roll 5 / 10 s, pitch 3 / 7 s, yaw
  1 / 12 s, surge 0.2 m / 25 s, heave 0.5 m / 8 s, sinusoids with random phases;
- ``moored-random``: the same motions as narrow-band random processes of the same rms
  (resonators, damping 0.06): the issue's random swell;
- ``sea-random``: a random sea in all six motions (yaw 2 / 15 s, sway 0.3 m / 20 s added);
- ``underway``: at rest in a light random sea (roll 3 / 10 s, pitch 1 / 7 s, yaw 0.5 / 12 s,
  heave 0.3 m / 8 s), then from ``start_s`` (60 s) a smooth 60-s speed-up to 5 m/s along the
  heading and a straight leg.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from . import motion as mo
from .sensor import SENSORS, SensorModel, apply_sensor

DEG = np.pi / 180.0
G_MPS2 = 9.80665

#: The parked engine's vibration lines: (Hz, gyro rad/s, accel m/s^2) amplitudes.
ENGINE_LINES = (
    (15.0, 0.01 * DEG, 2e-3 * G_MPS2),
    (23.0, 0.02 * DEG, 4e-3 * G_MPS2),
    (46.0, 0.01 * DEG, 2e-3 * G_MPS2),
)
KINDS = ("still", "parked-engine", "boarding", "moored-yaw", "moored-random", "sea-random", "underway")


@dataclass(frozen=True)
class BaseTruth:
    """The true trajectory at ``t_s`` (n+1,) from 0 (the IMU sample k covers
    [t_s[k], t_s[k+1]]): ``rph_rad`` (roll, pitch, heading), ``v_ned_mps``, ``lla``
    (lat, lon rad, height m). ``kind`` and ``sensor`` name what made it."""

    kind: str
    t_s: np.ndarray
    rph_rad: np.ndarray
    v_ned_mps: np.ndarray
    lla: np.ndarray
    sensor: str

    def C_bn(self, k: int = -1) -> np.ndarray:
        """NED -> body at trajectory time ``t_s[k]`` (default: the last sample's end)."""
        from pyins import transform

        return transform.mat_from_rph(np.degrees(self.rph_rad[k])).T

    @property
    def heading_last_rad(self) -> float:
        """The true heading at the last sample, in [0, 2 pi)."""
        return float(self.rph_rad[-1, 2] % (2 * np.pi))


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(stream)])


def _displacement(rng, t, dt, amp_m: float, period_s: float, random: bool) -> tuple[np.ndarray, np.ndarray]:
    """(displacement m, velocity m/s) of one translation: a sinusoid of amplitude ``amp_m``
    (random phase) or a narrow-band process of the same rms."""
    if random:
        x = mo.resonator(rng, len(t), dt, period_s, amp_m / np.sqrt(2.0))
        return x, np.gradient(x, dt)
    ph = rng.uniform(0, 2 * np.pi)
    w = 2 * np.pi / period_s
    return amp_m * np.sin(w * t + ph), amp_m * w * np.cos(w * t + ph)


def _angle(rng, t, dt, amp_deg: float, period_s: float, random: bool) -> np.ndarray:
    if random:
        return mo.resonator(rng, len(t), dt, period_s, amp_deg * DEG / np.sqrt(2.0))
    return mo.sinusoid(t, amp_deg * DEG, period_s, rng.uniform(0, 2 * np.pi))


def _motion(kind: str, t: np.ndarray, dt: float, rng: np.random.Generator, start_s: float):
    """(d_roll, d_pitch, d_yaw rad, v_surge, v_sway, v_down m/s) of ``kind`` about the pose."""
    z = np.zeros_like(t)
    dr, dp, dy, vs, vw, vd = z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
    if kind == "still":
        pass
    elif kind == "parked-engine":
        dr += mo.resonator(rng, len(t), dt, 1 / 1.8, 0.01 * DEG, damping=0.1)
        dp += mo.resonator(rng, len(t), dt, 1 / 1.6, 0.006 * DEG, damping=0.1)
        vd += np.gradient(mo.resonator(rng, len(t), dt, 1 / 1.8, 2e-4, damping=0.1), dt)
        for t0 in np.arange(60.0, t[-1], 60.0):
            dr += mo.smooth_step(t, rng.uniform(0.1, 0.3) * DEG * rng.choice([-1, 1]), t0, 2.0)
            dp += mo.smooth_step(t, rng.uniform(0.1, 0.3) * DEG * rng.choice([-1, 1]), t0 + 0.5, 2.0)
    elif kind == "boarding":
        hv = z.copy()
        t0 = rng.exponential(8.0)
        while t0 < t[-1]:
            f, w = rng.uniform(3.0, 8.0), rng.uniform(0.15, 0.4)
            dr += mo.knock(
                t, rng.uniform(0.02, 0.05) * DEG * rng.choice([-1, 1]), t0, f, w, rng.uniform(0, 6.28)
            )
            dp += mo.knock(
                t, rng.uniform(0.01, 0.03) * DEG * rng.choice([-1, 1]), t0, f, w, rng.uniform(0, 6.28)
            )
            hv += mo.knock(t, rng.uniform(0.5e-3, 1.5e-3), t0, f, w, rng.uniform(0, 6.28))
            t0 += rng.exponential(8.0)
        vd += np.gradient(hv, dt)
        t0 = rng.uniform(10.0, 40.0)
        while t0 < t[-1]:
            hold = rng.uniform(20.0, 40.0)
            a = rng.uniform(0.05, 0.15) * DEG * rng.choice([-1, 1])
            target = dr if rng.uniform() < 0.5 else dp
            target += mo.smooth_step(t, a, t0, 1.5) - mo.smooth_step(t, a, t0 + hold, 1.5)
            t0 += hold + rng.uniform(20.0, 60.0)
    elif kind in ("moored-yaw", "moored-random", "sea-random"):
        rnd = kind != "moored-yaw"
        dr += _angle(rng, t, dt, 5.0, 10.0, rnd)
        dp += _angle(rng, t, dt, 3.0, 7.0, rnd)
        dy += _angle(
            rng, t, dt, 2.0 if kind == "sea-random" else 1.0, 15.0 if kind == "sea-random" else 12.0, rnd
        )
        vs += _displacement(rng, t, dt, 0.2, 25.0, rnd)[1]
        vd += _displacement(rng, t, dt, 0.5, 8.0, rnd)[1]
        if kind == "sea-random":
            vw += _displacement(rng, t, dt, 0.3, 20.0, True)[1]
    elif kind == "underway":
        dr += _angle(rng, t, dt, 3.0, 10.0, True)
        dp += _angle(rng, t, dt, 1.0, 7.0, True)
        dy += _angle(rng, t, dt, 0.5, 12.0, True)
        vd += _displacement(rng, t, dt, 0.3, 8.0, True)[1]
        vs += mo.speed_up(t, 5.0, start_s, 60.0)
    else:
        raise ValueError(f"unknown base {kind!r}; choose one of {', '.join(KINDS)}")
    return dr, dp, dy, vs, vw, vd


@lru_cache(maxsize=32)
def _truth(
    kind: str,
    duration_s: float,
    rate_hz: float,
    lat_deg: float,
    heading_deg: float,
    roll_deg: float,
    pitch_deg: float,
    seed: int,
    start_s: float,
) -> tuple:
    from pyins import sim

    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    if n < 2:
        raise ValueError(f"make_base: duration {duration_s} s at {rate_hz} Hz gives fewer than 2 samples")
    t = np.arange(n + 1) * dt
    dr, dp, dy, vs, vw, vd = _motion(kind, t, dt, _rng(seed, 1), start_s)
    psi0 = heading_deg * DEG
    rph = np.column_stack([roll_deg * DEG + dr, pitch_deg * DEG + dp, psi0 + dy])
    v = np.column_stack([vs * np.cos(psi0) - vw * np.sin(psi0), vs * np.sin(psi0) + vw * np.cos(psi0), vd])
    traj, imu = sim.generate_imu(
        t, np.array([lat_deg, 10.0, 50.0]), np.degrees(rph), v, sensor_type="increment"
    )
    gyro = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] / dt
    accel = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] / dt
    lla = traj[["lat", "lon", "alt"]].to_numpy().copy()
    lla[:, :2] *= DEG
    out = (t, rph, traj[["VN", "VE", "VD"]].to_numpy(), lla, gyro, accel)
    for a in out:
        a.setflags(write=False)
    return out


def make_base(
    kind: str,
    duration_s: float = 120.0,
    rate_hz: float = 100.0,
    lat_deg: float = 45.0,
    heading_deg: float = 30.0,
    seed: int = 0,
    sensor: SensorModel | str | None = "fog",
    *,
    roll_deg: float = 0.5,
    pitch_deg: float = -0.3,
    start_s: float = 60.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, BaseTruth]:
    """One run of base ``kind`` (:data:`KINDS`): ``duration_s`` at ``rate_hz`` at latitude
    ``lat_deg``, mean pose (``roll_deg``, ``pitch_deg``, ``heading_deg``), the motion and the
    sensor errors drawn from ``seed`` (separate streams), ``sensor`` a :class:`SensorModel`, a
    name of :data:`helpers.sensor.SENSORS` or ``None`` (error-free). ``start_s``: when
    ``underway`` starts to move. Returns ``(t_s, gyro_rad_s, accel_mps2, truth)``; the
    error-free truth is cached, the arrays returned are new."""
    if kind not in KINDS:
        raise ValueError(f"unknown base {kind!r}; choose one of {', '.join(KINDS)}")
    if not (duration_s > 0 and rate_hz > 0 and -89.0 <= lat_deg <= 89.0):
        raise ValueError("make_base: need duration_s > 0, rate_hz > 0, |lat_deg| <= 89")
    t, rph, v, lla, g0, a0 = _truth(
        kind,
        float(duration_s),
        float(rate_hz),
        float(lat_deg),
        float(heading_deg),
        float(roll_deg),
        float(pitch_deg),
        int(seed),
        float(start_s),
    )
    model = SENSORS[sensor] if isinstance(sensor, str) else sensor
    if kind == "parked-engine":
        model = replace(
            model if model is not None else SensorModel(arw_rad_sqrt_s=0.0, vrw_mps_sqrt_s=0.0, name="none"),
            engine_lines=tuple(model.engine_lines if model is not None else ()) + ENGINE_LINES,
        )
    stamps = t[1:].copy()
    if model is None:
        g, a = g0.copy(), a0.copy()
    else:
        g, a = apply_sensor(model, _rng(seed, 2), stamps, g0, a0)
    return stamps, g, a, BaseTruth(kind, t, rph, v, lla, model.name if model is not None else "none")
