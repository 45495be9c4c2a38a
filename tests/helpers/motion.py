"""Base motions of the tests' independent truth, made here with this module's own code
(not ``gyroservice.sim``): narrow-band random processes from a discretised second-order
resonator driven by white noise, sinusoids, smooth steps, Gaussian knocks and a smooth
speed-up. Every function takes trajectory times ``t_s`` (s, from 0) and returns arrays of
the same length; angles in rad, displacements in m, velocities in m/s.
"""

from __future__ import annotations

import numpy as np
from scipy import signal


def resonator(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    period_s: float,
    rms: float,
    damping: float = 0.06,
    warmup_periods: float | None = None,
) -> np.ndarray:
    """A stationary narrow-band Gaussian process: white noise through the exactly
    discretised (impulse-invariant) resonator x'' + 2 z w x' + w^2 x = e, an AR(2) process
    x_k = 2 r cos(th) x_{k-1} - r^2 x_{k-2} + e_k with r = exp(-z w dt), th = w sqrt(1 - z^2) dt,
    w = 2 pi / period_s, z = ``damping``. Its spectrum peaks at ``period_s`` with a relative
    half-power width of about 2 z; its envelope wanders (Rayleigh) with a correlation time
    of about 1 / (z w). ``rms`` is the stationary standard deviation (the noise is scaled by
    the AR(2) variance formula, not by the run's own spread, so each run's rms is random)."""
    if not (n > 0 and dt_s > 0 and period_s > 2 * dt_s and 0 < damping < 1 and rms >= 0):
        raise ValueError("resonator: need n > 0, dt > 0, period > 2 dt, 0 < damping < 1, rms >= 0")
    w = 2.0 * np.pi / period_s
    r = np.exp(-damping * w * dt_s)
    th = w * np.sqrt(1.0 - damping**2) * dt_s
    a1, a2 = 2.0 * r * np.cos(th), -r * r
    var_unit = (1.0 + r * r) / ((1.0 - r * r) * ((1.0 + r * r) ** 2 - a1 * a1))
    warm = int(
        np.ceil(
            (warmup_periods if warmup_periods is not None else 8.0 / (damping * 2 * np.pi)) * period_s / dt_s
        )
    )
    e = rng.standard_normal(n + warm) * (rms / np.sqrt(var_unit))
    return signal.lfilter([1.0], [1.0, -a1, -a2], e)[warm:]


def sinusoid(t_s: np.ndarray, amplitude: float, period_s: float, phase_rad: float) -> np.ndarray:
    """``amplitude sin(2 pi t / period_s + phase_rad)``."""
    return amplitude * np.sin(2.0 * np.pi * np.asarray(t_s) / period_s + phase_rad)


def smooth_step(t_s: np.ndarray, amplitude: float, t0_s: float, rise_s: float) -> np.ndarray:
    """A change of ``amplitude`` from ``t0_s`` over ``rise_s`` (a raised-cosine ramp), held after."""
    u = np.clip((np.asarray(t_s) - t0_s) / rise_s, 0.0, 1.0)
    return amplitude * 0.5 * (1.0 - np.cos(np.pi * u))


def knock(
    t_s: np.ndarray, amplitude: float, t0_s: float, freq_hz: float, width_s: float, phase_rad: float
) -> np.ndarray:
    """A Gaussian-windowed oscillation about ``t0_s``: the base rings and returns to where it was."""
    x = np.asarray(t_s) - t0_s
    return amplitude * np.exp(-((x / width_s) ** 2)) * np.sin(2.0 * np.pi * freq_hz * x + phase_rad)


def speed_up(t_s: np.ndarray, speed_mps: float, t0_s: float, ramp_s: float) -> np.ndarray:
    """Speed (m/s) rising from 0 at ``t0_s`` to ``speed_mps`` over ``ramp_s`` (cubic smoothstep), held."""
    u = np.clip((np.asarray(t_s) - t0_s) / ramp_s, 0.0, 1.0)
    return speed_mps * u * u * (3.0 - 2.0 * u)
