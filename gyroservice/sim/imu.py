"""Stationary IMU simulator with the paper's error model, eq. (32)-(33):

    measured = (I + M) @ truth + bias + white noise  [+ bias instability]

``M`` holds the scale-factor errors on its diagonal and the misalignments off it
(dimensionless). White noise is angle random walk (gyro) and velocity random walk
(accelerometer). Bias instability is a flicker-like drift whose Allan deviation is flat at
the profile's figure (a datasheet's "bias instability" is that Allan floor): a bank of
first-order Gauss-Markov processes, one per decade of correlation time (0.1 s to 10^4 s),
flat within 5 % from 0.3 s to 3000 s (:class:`_BiasInstability`). It starts at 0:
the turn-on bias is drawn separately. Output comes in blocks, so hours of data never sit
in memory at once.

What real units add on top (all off by default, so a plain profile simulates as before):

- **bias steps**: a gyro (rad/s) and an accelerometer (m/s^2) bias change, body FRD, that
  starts at a given time of the run and stays (a sensor fault the service must see);
- **integer-count quantisation with carried remainder**: the unit sends its delta angle and
  delta velocity as whole counts of ``gyro_quantum_rad`` / ``accel_quantum_mps`` (e.g.
  0.1 arcsec and 125 ug*s) and carries the rounding remainder into the next sample
  (:class:`IncrementQuantiser`), so the sum of the output increments never strays more than
  half a count from the sum of the true ones: the quantisation does not accumulate.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..attitude import dcm_bn_from_euler
from ..earth import Site
from ..samples import ImuBlock

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile


@dataclass(frozen=True)
class ImuErrors:
    gyro_matrix: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    gyro_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_matrix: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    accel_bias_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_arw_rad_sqrt_s: float = 0.0
    accel_vrw_mps_sqrt_s: float = 0.0
    gyro_bias_instability_rad_s: float = 0.0  # Allan-deviation floor of the drift
    accel_bias_instability_mps2: float = 0.0  # Allan-deviation floor of the drift
    gyro_bias_step_rad_s: np.ndarray = field(
        default_factory=lambda: np.zeros(3)
    )  # body FRD, from gyro_bias_step_t_s
    gyro_bias_step_t_s: float = float("inf")  # run time (s from the first sample) the gyro step starts
    accel_bias_step_mps2: np.ndarray = field(
        default_factory=lambda: np.zeros(3)
    )  # body FRD, from accel_bias_step_t_s
    accel_bias_step_t_s: float = float("inf")  # run time (s from the first sample) the accel step starts
    gyro_quantum_rad: float = 0.0  # delta-angle count (0: not quantised)
    accel_quantum_mps: float = 0.0  # delta-velocity count (0: not quantised)

    def __post_init__(self) -> None:
        for name in ("gyro_quantum_rad", "accel_quantum_mps"):
            q = getattr(self, name)
            if not (np.isfinite(q) and q >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {q}")
        for name in ("gyro_bias_step_rad_s", "accel_bias_step_mps2"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 3 finite values (body FRD), got {getattr(self, name)!r}")
        for name in ("gyro_bias_step_t_s", "accel_bias_step_t_s"):
            if np.isnan(getattr(self, name)):
                raise ValueError(f"{name} must be a time in s (inf: no step), not NaN")

    def with_real_unit(
        self,
        *,
        gyro_quantum_rad: float = 0.0,
        accel_quantum_mps: float = 0.0,
        gyro_bias_step_rad_s: ArrayLike | None = None,
        gyro_bias_step_t_s: float = float("inf"),
        accel_bias_step_mps2: ArrayLike | None = None,
        accel_bias_step_t_s: float = float("inf"),
    ) -> ImuErrors:
        """The same errors plus integer-count quantisation (quanta in rad and m/s) and
        bias steps (body FRD, rad/s and m/s^2, starting at the given run times in s)."""
        from dataclasses import replace

        return replace(
            self,
            gyro_quantum_rad=float(gyro_quantum_rad),
            accel_quantum_mps=float(accel_quantum_mps),
            gyro_bias_step_rad_s=np.zeros(3)
            if gyro_bias_step_rad_s is None
            else np.asarray(gyro_bias_step_rad_s, float),
            gyro_bias_step_t_s=float(gyro_bias_step_t_s),
            accel_bias_step_mps2=np.zeros(3)
            if accel_bias_step_mps2 is None
            else np.asarray(accel_bias_step_mps2, float),
            accel_bias_step_t_s=float(accel_bias_step_t_s),
        )

    @classmethod
    def from_profile(
        cls,
        profile: SensorProfile,
        rng: np.random.Generator | None = None,
        biases: bool = True,
        noise: bool = True,
    ) -> ImuErrors:
        """Noise figures of a sensor profile; biases drawn from its 1-sigma values when ``rng`` is given."""
        gb = np.zeros(3)
        ab = np.zeros(3)
        if biases and rng is not None:
            gb = rng.normal(0.0, profile.gyro_bias_sigma_rad_s, 3)
            ab = rng.normal(0.0, profile.accel_bias_sigma_mps2, 3)
        return cls(
            gyro_bias_rad_s=gb,
            accel_bias_mps2=ab,
            gyro_arw_rad_sqrt_s=profile.gyro_arw_rad_sqrt_s if noise else 0.0,
            accel_vrw_mps_sqrt_s=profile.accel_vrw_mps_sqrt_s if noise else 0.0,
            gyro_bias_instability_rad_s=profile.gyro_bias_instability_rad_s if noise else 0.0,
            accel_bias_instability_mps2=profile.accel_bias_instability_mps2 if noise else 0.0,
        )


@dataclass(frozen=True)
class Pose:
    """A stationary unit: where it is and how it sits (Euler angles in rad)."""

    site: Site
    roll_rad: float
    pitch_rad: float
    yaw_rad: float

    @property
    def C_bn(self) -> np.ndarray:
        return dcm_bn_from_euler(self.roll_rad, self.pitch_rad, self.yaw_rad)

    def truth_body(self) -> tuple[np.ndarray, np.ndarray]:
        """True (gyro rad/s, specific force m/s^2) in body FRD."""
        C = self.C_bn
        return C @ self.site.earth_rate_ned_rad_s, C @ np.array([0.0, 0.0, -self.site.gravity_mps2])


#: Correlation times of the Gauss-Markov bank behind the bias instability, s.
BIAS_INSTABILITY_TAUS_S = (0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0)


def gauss_markov_allan_var(T_s: np.ndarray, tau_s: float, sigma: float = 1.0) -> np.ndarray:
    """Allan variance of a stationary first-order Gauss-Markov process (variance sigma^2,
    correlation time tau) at averaging times T: sigma^2 (tau/T)^2 (4 e^-x - e^-2x + 2x - 3), x = T/tau."""
    x = np.asarray(T_s, dtype=float) / tau_s
    return sigma**2 * (4 * np.exp(-x) - np.exp(-2 * x) + 2 * x - 3) / x**2


def _bank_plateau() -> float:
    """Allan-deviation plateau of the bank with unit sigmas: geometric mean over 0.3..3000 s."""
    T = np.logspace(np.log10(0.3), np.log10(3000.0), 80)
    adev = np.sqrt(sum(gauss_markov_allan_var(T, tau) for tau in BIAS_INSTABILITY_TAUS_S))
    return float(np.exp(np.mean(np.log(adev))))


_BANK_PLATEAU = _bank_plateau()


class _BiasInstability:
    """Bias drift with an Allan-deviation floor of ``floor``: the sum of first-order
    Gauss-Markov processes with correlation times BIAS_INSTABILITY_TAUS_S and equal
    sigmas floor / plateau, each starting at 0. Three axes, independent."""

    def __init__(self, floor: float, dt_s: float, rng: np.random.Generator) -> None:
        self.floor = float(floor)
        self.rng = rng
        taus = np.asarray(BIAS_INSTABILITY_TAUS_S)
        self.a = np.exp(-dt_s / taus)
        self.q = (self.floor / _BANK_PLATEAU) * np.sqrt(1.0 - self.a**2)
        self.x = np.zeros((len(taus), 3))

    def block(self, n: int) -> np.ndarray:
        out = np.zeros((n, 3))
        if self.floor == 0:
            return out
        from scipy.signal import lfilter

        for k, (a, q) in enumerate(zip(self.a, self.q, strict=False)):
            w = self.rng.normal(0.0, q, (n, 3))
            y, _ = lfilter([1.0], [1.0, -a], w, axis=0, zi=(a * self.x[k])[None, :])
            self.x[k] = y[-1]
            out += y
        return out


class IncrementQuantiser:
    """Integer-count output of increments with the remainder carried, three axes, across
    consecutive blocks: count_k = round((r_{k-1} + x_k dt) / q), r_k = r_{k-1} + x_k dt - count_k q.
    The cumulative output is the cumulative input rounded to a count, so it never differs
    from it by more than q / 2. ``quantum`` 0 passes the data through."""

    def __init__(self, quantum: float, dt_s: float) -> None:
        self.q = float(quantum)
        self.dt = float(dt_s)
        self.remainder = np.zeros(3)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(n, 3) interval-mean rates (or specific forces) -> the same after quantising
        their increments (x dt) to whole counts; the remainder goes to the next call."""
        if self.q == 0 or len(x) == 0:
            return x
        cum = self.remainder + np.cumsum(x * self.dt, axis=0)
        counts_cum = np.round(cum / self.q)
        counts = np.diff(np.vstack([np.zeros((1, 3)), counts_cum]), axis=0)
        self.remainder = cum[-1] - counts_cum[-1] * self.q
        return counts * (self.q / self.dt)


class NoiseSource:
    """The random part of the error model for consecutive blocks: white noise (ARW,
    VRW) and the bias instability drift, drawn in a fixed order from ``rng``;
    :meth:`output` adds the real-unit parts (bias steps, integer-count quantisation)."""

    def __init__(self, errors: ImuErrors, dt_s: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.errors = errors
        self.q_g = IncrementQuantiser(errors.gyro_quantum_rad, dt_s)
        self.q_a = IncrementQuantiser(errors.accel_quantum_mps, dt_s)
        self.sig_g = errors.gyro_arw_rad_sqrt_s / np.sqrt(dt_s)
        self.sig_a = errors.accel_vrw_mps_sqrt_s / np.sqrt(dt_s)
        self.gm_g = _BiasInstability(errors.gyro_bias_instability_rad_s, dt_s, rng)
        self.gm_a = _BiasInstability(errors.accel_bias_instability_mps2, dt_s, rng)

    def add(self, g: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add the noise of len(g) samples to (n, 3) gyro and accel arrays, in place."""
        n = g.shape[0]
        if self.sig_g > 0:
            g += self.rng.normal(0.0, self.sig_g, (n, 3))
        if self.sig_a > 0:
            a += self.rng.normal(0.0, self.sig_a, (n, 3))
        g += self.gm_g.block(n)
        a += self.gm_a.block(n)
        return g, a

    def output(self, run_t_s: np.ndarray, g: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the unit sends for (n, 3) measured gyro and accel arrays (after :func:`measure`)
        at run times ``run_t_s`` (s from the first sample): noise (:meth:`add`), then the bias
        steps from their start times, then integer-count quantisation with carried remainder."""
        g, a = self.add(g, a)
        e = self.errors
        t = np.asarray(run_t_s, dtype=float)
        if np.isfinite(e.gyro_bias_step_t_s) and np.any(e.gyro_bias_step_rad_s):
            g += (t >= e.gyro_bias_step_t_s)[:, None] * np.asarray(e.gyro_bias_step_rad_s)[None, :]
        if np.isfinite(e.accel_bias_step_t_s) and np.any(e.accel_bias_step_mps2):
            a += (t >= e.accel_bias_step_t_s)[:, None] * np.asarray(e.accel_bias_step_mps2)[None, :]
        return self.q_g.apply(g), self.q_a.apply(a)


def measure(
    truth_gyro: np.ndarray, truth_accel: np.ndarray, errors: ImuErrors
) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic part of eq. (32)-(33) applied to (n, 3) truths."""
    g = truth_gyro @ (np.eye(3) + errors.gyro_matrix).T + errors.gyro_bias_rad_s
    a = truth_accel @ (np.eye(3) + errors.accel_matrix).T + errors.accel_bias_mps2
    return g, a


def simulate_static(
    pose: Pose,
    errors: ImuErrors,
    rate_hz: float,
    duration_s: float,
    seed: int | None = 0,
    block_s: float = 10.0,
    t0_s: float = 0.0,
) -> Iterator[ImuBlock]:
    """Yield blocks of a stationary run of ``duration_s`` at ``rate_hz``."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n_total = int(round(duration_s * rate_hz))
    per_block = max(1, int(round(block_s * rate_hz)))
    w_b, f_b = pose.truth_body()
    w_meas, f_meas = measure(w_b[None, :], f_b[None, :], errors)
    noise = NoiseSource(errors, dt, rng)
    k = 0
    while k < n_total:
        n = min(per_block, n_total - k)
        t = t0_s + (k + np.arange(n)) * dt
        g, a = noise.output(
            t - t0_s, np.broadcast_to(w_meas, (n, 3)).copy(), np.broadcast_to(f_meas, (n, 3)).copy()
        )
        yield ImuBlock(t, g, a, np.ones(n, dtype=bool))
        k += n


def effective_errors_ned(pose: Pose, errors: ImuErrors) -> tuple[np.ndarray, np.ndarray]:
    """The constant output errors of ``errors`` at ``pose``, resolved in NED:
    (gyro rad/s, accel m/s^2). Scale factor and misalignment act on the truths."""
    w_b, f_b = pose.truth_body()
    wm, fm = measure(w_b[None, :], f_b[None, :], errors)
    C_nb = pose.C_bn.T
    return C_nb @ (wm[0] - w_b), C_nb @ (fm[0] - f_b)
