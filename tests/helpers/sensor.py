"""A non-white sensor error model of the tests' own (not ``gyroservice.sim``'s), applied to
error-free interval means (rad/s, m/s^2, body FRD) at a fixed rate:

white or low-passed noise (an internal 2 Hz filter keeps the low-frequency density and
shrinks the per-sample spread), constant turn-on biases, a slow gyro bias ramp, bias steps
at a given time, engine-like vibration lines (zero-mean oscillations at 10-50 Hz with
harmonics and a wandering engine speed, added as the exact interval means of the
derivative of an oscillating angle / velocity, so they integrate to a bounded wobble), and
integer-count quantisation of the increments with the remainder carried.

Noise densities are per sqrt(Hz): rad/s/sqrt(Hz) = rad/sqrt(s), m/s^2/sqrt(Hz) = m/s/sqrt(s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

DEG = np.pi / 180.0
DPH = DEG / 3600.0  # rad/s per deg/h
UG = 9.80665e-6  # m/s^2 per micro-g
ARCSEC = DEG / 3600.0  # rad per arcsec


@dataclass(frozen=True)
class SensorModel:
    """What is added to the truth. Vectors are body FRD; ``None`` / 0 leaves a part out.

    ``lowpass_hz``: the white noise goes through a 2nd-order Butterworth low-pass with unit DC
    gain; ``engine_lines``: (frequency Hz, gyro rate amplitude rad/s, accel amplitude m/s^2)
    per line, each line's frequency wandering by ``engine_wander`` (relative, a slow random
    walk); ``*_step`` start at ``*_step_t_s`` (s of the run's clock, first sample ~0);
    ``gyro_ramp_rad_s2`` a bias slope from 0 at the first sample; quanta in rad and m/s."""

    arw_rad_sqrt_s: float = 0.001 * DEG / 60.0  # fog100: 0.001 deg/sqrt(h)
    vrw_mps_sqrt_s: float = 10.0 * UG  # fog100: 10 ug/sqrt(Hz)
    lowpass_hz: float | None = None
    gyro_bias_rad_s: tuple = (0.0, 0.0, 0.0)
    accel_bias_mps2: tuple = (0.0, 0.0, 0.0)
    gyro_ramp_rad_s2: tuple = (0.0, 0.0, 0.0)
    gyro_step_rad_s: tuple = (0.0, 0.0, 0.0)
    gyro_step_t_s: float = float("inf")
    accel_step_mps2: tuple = (0.0, 0.0, 0.0)
    accel_step_t_s: float = float("inf")
    engine_lines: tuple = ()
    engine_wander: float = 0.02
    gyro_quantum_rad: float = 0.0
    accel_quantum_mps: float = 0.0
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        for k in (
            "arw_rad_sqrt_s",
            "vrw_mps_sqrt_s",
            "gyro_quantum_rad",
            "accel_quantum_mps",
            "engine_wander",
        ):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"SensorModel.{k} must be finite and >= 0, got {v}")
        if self.lowpass_hz is not None and not self.lowpass_hz > 0:
            raise ValueError(f"SensorModel.lowpass_hz must be > 0, got {self.lowpass_hz}")


#: fog100-class FOG, white noise (ARW 0.001 deg/sqrt(h), VRW 10 ug/sqrt(Hz)).
FOG = SensorModel(name="fog")
#: The same noise through a 2 Hz low-pass.
FOG_LOWPASS = SensorModel(lowpass_hz=2.0, name="fog-lowpass2Hz")
#: The same, quantised as the real RLG unit sends it: 0.1 arcsec and 125 ug*s counts, remainder carried.
FOG_QUANT = SensorModel(gyro_quantum_rad=0.1 * ARCSEC, accel_quantum_mps=125.0 * UG, name="fog-quantised")
#: An RLG-like real unit: ARW 0.002 deg/sqrt(h), VRW 20 ug/sqrt(Hz), the real recording's quanta
#: (0.1 arcsec, 125 ug*s, remainder carried). Its engine lines come with the ``parked-engine`` base.
RLG_REAL = SensorModel(
    arw_rad_sqrt_s=0.002 * DEG / 60.0,
    vrw_mps_sqrt_s=20.0 * UG,
    gyro_quantum_rad=0.1 * ARCSEC,
    accel_quantum_mps=125.0 * UG,
    name="rlg-real",
)
SENSORS = {s.name: s for s in (FOG, FOG_LOWPASS, FOG_QUANT, RLG_REAL)}


def white(rng: np.random.Generator, n: int, density: float, rate_hz: float) -> np.ndarray:
    """(n, 3) white noise of ``density`` (per sqrt(Hz)) as interval means at ``rate_hz``."""
    return rng.standard_normal((n, 3)) * density * np.sqrt(rate_hz)


def low_passed(
    rng: np.random.Generator, n: int, density: float, rate_hz: float, cutoff_hz: float
) -> np.ndarray:
    """White noise through a 2nd-order Butterworth low-pass, unit DC gain (warmed up)."""
    b, a = signal.butter(2, cutoff_hz, fs=rate_hz)
    warm = int(5 * rate_hz / cutoff_hz)
    return signal.lfilter(b, a, white(rng, n + warm, density, rate_hz), axis=0)[warm:]


def quantise_carry(x: np.ndarray, quantum: float, dt_s: float) -> np.ndarray:
    """Interval means -> the same after sending each increment x dt as whole counts of
    ``quantum`` with the rounding remainder carried to the next sample: the output's
    cumulative sum is the input's rounded to a count (never more than q / 2 away)."""
    if quantum == 0:
        return x
    counts_cum = np.round(np.cumsum(x * dt_s, axis=0) / quantum)
    return np.diff(np.vstack([np.zeros((1, x.shape[1])), counts_cum]), axis=0) * (quantum / dt_s)


def vibration_lines(
    rng: np.random.Generator, n: int, rate_hz: float, lines: tuple, wander: float
) -> tuple[np.ndarray, np.ndarray]:
    """Engine-like vibration: per line an oscillating angle / velocity of amplitude amp / w
    whose phase advances at the line's frequency times (1 + a slow random wander, rms
    ``wander``, correlation ~10 s), on three axes with fixed random mixing; returned as the
    exact interval means of its derivative ((n, 3) gyro rad/s, accel m/s^2): zero mean, and
    integrating to a bounded wobble (no net rotation, no net velocity)."""
    dt = 1.0 / rate_hz
    g = np.zeros((n, 3))
    a = np.zeros((n, 3))
    for f, amp_g, amp_a in lines:
        # slow wander of the engine speed: a first-order Gauss-Markov of 10 s, rms ``wander``
        k = np.exp(-dt / 10.0)
        drive = rng.standard_normal(n + 1) * wander * np.sqrt(1 - k * k)
        dev = signal.lfilter([1.0], [1.0, -k], drive, zi=[k * rng.normal(0.0, wander)])[0]
        phase = 2 * np.pi * f * np.cumsum(np.r_[0.0, (1.0 + dev[1:]) * dt]) + rng.uniform(0, 2 * np.pi)
        w = 2 * np.pi * f
        mix_g, mix_a = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
        mix_g /= np.linalg.norm(mix_g) / np.sqrt(3)
        mix_a /= np.linalg.norm(mix_a) / np.sqrt(3)
        osc = np.sin(phase) / w  # the displacement-like integral, at interval edges
        mean_rate = np.diff(osc) / dt
        g += np.outer(mean_rate, mix_g) * amp_g
        a += np.outer(mean_rate, mix_a) * amp_a
    return g, a


def apply_sensor(
    model: SensorModel,
    rng: np.random.Generator,
    t_s: np.ndarray,
    gyro_rad_s: np.ndarray,
    accel_mps2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The unit's output for error-free interval means at stamps ``t_s`` (evenly spaced).
    Order: noise, biases, ramp, steps, vibration lines, then quantisation (last, as the unit does)."""
    n = len(t_s)
    if n < 2:
        raise ValueError("apply_sensor: need at least 2 samples")
    dt = float(t_s[1] - t_s[0])
    rate = 1.0 / dt
    if model.lowpass_hz is not None:
        ng = low_passed(rng, n, model.arw_rad_sqrt_s, rate, model.lowpass_hz)
        na = low_passed(rng, n, model.vrw_mps_sqrt_s, rate, model.lowpass_hz)
    else:
        ng, na = white(rng, n, model.arw_rad_sqrt_s, rate), white(rng, n, model.vrw_mps_sqrt_s, rate)
    run_t = np.asarray(t_s) - (t_s[0] - dt)  # s of the run's clock: the first interval ends at dt
    g = gyro_rad_s + ng + np.asarray(model.gyro_bias_rad_s) + np.outer(run_t, model.gyro_ramp_rad_s2)
    a = accel_mps2 + na + np.asarray(model.accel_bias_mps2)
    g = g + np.outer(run_t >= model.gyro_step_t_s, model.gyro_step_rad_s)
    a = a + np.outer(run_t >= model.accel_step_t_s, model.accel_step_mps2)
    if model.engine_lines:
        vg, va = vibration_lines(rng, n, rate, model.engine_lines, model.engine_wander)
        g, a = g + vg, a + va
    return quantise_carry(g, model.gyro_quantum_rad, dt), quantise_carry(a, model.accel_quantum_mps, dt)
