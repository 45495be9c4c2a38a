"""Fine stage of the swaying-base alignment: an error-state Kalman filter on the
inertial-frame (n0) mechanisation, with the hull's position as the measurement.

Navigation state, per epoch k (duration dt, data from :mod:`gyroservice.strapdown`):

    v_k = v_{k-1} + C alpha_k + dG1_k - (w_ie x v_{k-1}) dt
    p_k = p_{k-1} + v_{k-1} dt + C dA_k + dG2_k

with C = C_b0^n0 the current attitude estimate, alpha_k / dA_k the epoch's velocity
increment and position increment (from the velocity at the epoch's start) in b0, dG1 /
dG2 those of gravity in n0. Error state (27), the PSINS ``alignvn`` model in an
inertial frame plus the hull's own motion:

    psi' = -C_bn0 eps                       attitude error (C_est = (I - [psi x]) C), rad
    dv'  = f_n0 x psi + C_bn0 nab - w_ie x dv
    dp'  = dv
    eps' = w_eps, nab' = w_nab               gyro / accel biases (random walks)
    e (per local axis N, E, D, 4 states)     hull displacement about its mooring: two
                                             resonators in series, a band-pass process
                                             (:func:`displacement_model`)

Measurement: the computed position, z = p_k = dp + C_n^n0(t_k) e + noise (a moored hull
stays where it is, up to its displacement e, which lives in the local frame). ARW and
VRW drive psi and dv. After each update the attitude, velocity and position errors are
fed back into the navigation state and zeroed; the biases stay states (their effect is
re-predicted every epoch). The east gyro bias cannot be told from heading on one
heading: its prior carries into the heading variance, which is the floor of the
still-base bound. ``nis_sum`` accumulates the normalised innovations (about 1 per axis
and epoch if the model is right).
"""

from __future__ import annotations

from typing import Any, Callable

from dataclasses import dataclass

import numpy as np

from ..attitude import exp_so3, skew

#: resonators in series in the displacement model (per local axis): a band-pass of order
#: 2 x this, whose skirts fall as omega^(2 x this) away from the displacement's period
DISPLACEMENT_ORDER = 2
_M = 2 * DISPLACEMENT_ORDER  # displacement states per axis
N_INS = 15
N_STATES = N_INS + 3 * _M
PSI, DV, DP, EPS, NAB = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))
DISP = slice(N_INS, N_STATES)  # the displacement model's states, axis-major (N, E, D)


def displacement_model(w0_rad_s: float, zeta: float, order: int = DISPLACEMENT_ORDER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One axis of the hull's displacement: ``order`` resonators
    x'' + 2 zeta w0 x' + w0^2 x = u in series, each driven by the previous one's
    rate (the first by white noise of unit intensity), the displacement the last
    one's rate: a band-pass process with no power at zero frequency (a moored hull
    does not wander off) and skirts falling as omega^(2 order). Returns (F, b, c):
    x' = F x + b w, e = c x, scaled so that the stationary var(e) = 1."""
    from scipy.linalg import solve_continuous_lyapunov  # here: importing scipy.linalg costs ~0.3 s of a CLI start

    m = 2 * order
    F = np.zeros((m, m))
    for k in range(order):
        i = 2 * k
        F[i, i + 1] = 1.0
        F[i + 1, i] = -w0_rad_s**2
        F[i + 1, i + 1] = -2.0 * zeta * w0_rad_s
        if k:
            F[i + 1, i - 1] = 2.0 * zeta * w0_rad_s  # driven by the previous resonator's rate (unit gain at w0)
    b = np.zeros(m)
    b[1] = 1.0
    c = np.zeros(m)
    c[-1] = 1.0
    X = solve_continuous_lyapunov(F, -np.outer(b, b))
    return F, b / np.sqrt(float(c @ X @ c)), c


@dataclass(frozen=True)
class FilterNoise:
    """Noise and prior figures, SI units: white noise densities (rad/sqrt(s), m/s/sqrt(s)),
    bias sigmas (rad/s, m/s^2) and their drift densities, the hull's displacement model."""

    gyro_arw_rad_sqrt_s: float
    accel_vrw_mps_sqrt_s: float
    gyro_bias_sigma_rad_s: float
    accel_bias_sigma_mps2: float
    gyro_bias_drift_rad_s_sqrt_s: float
    accel_bias_drift_mps2_sqrt_s: float
    displacement_sigma_m: tuple[float, float, float]
    sway_period_s: float | tuple[float, float, float] = 10.0
    sway_damping: float = 0.15
    position_noise_m: float = 1e-4
    tilt_prior_rad: float = np.radians(1.0)
    heading_prior_rad: float = np.radians(5.0)
    velocity_prior_mps: float = 0.5
    position_prior_m: float = 1.0


def _expm_nilpotent(M: np.ndarray) -> np.ndarray:
    """exp(M) by its Taylor series to order 9. The INS error model's chain bias ->
    attitude -> velocity -> position makes M (and Van Loan's block matrix) nilpotent of
    order 8 up to the Earth-rate Coriolis term (|w_ie dt| ~ 1e-4), so the series is
    exact to float64 there; scipy's expm costs ~50x more per epoch."""
    out = np.eye(len(M))
    term = np.eye(len(M))
    for k in range(1, 10):
        term = term @ M / k
        out = out + term
    return out


def _van_loan(F: np.ndarray, Qc: np.ndarray, dt: float, exp_fn: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Phi = exp(F dt) and Q_d = int Phi Qc Phi^T over dt from one exponential (Van Loan 1978)."""
    n = len(F)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    E_ = exp_fn(M * dt)
    Phi = E_[n:, n:].T
    Qd = Phi @ E_[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


class SwayFilter:
    """The error-state filter; ``step`` once per epoch."""

    def __init__(self, C_b0n0: np.ndarray, w_ie_n0: np.ndarray, noise: FilterNoise) -> None:
        self.C = C_b0n0.copy()
        self.w_ie = w_ie_n0
        self.nz = noise
        self.v = np.zeros(3)
        self.p = np.zeros(3)
        self.x = np.zeros(N_STATES)
        w0 = 2.0 * np.pi / np.broadcast_to(np.asarray(noise.sway_period_s, dtype=float), (3,))
        sig_e = np.asarray(noise.displacement_sigma_m, dtype=float)
        # per local axis: e_i = sig_e_i * c x_i, x_i' = F_i x_i + b_i w_i (stationary var(e_i) = sig_e_i^2)
        from scipy.linalg import block_diag, solve_continuous_lyapunov

        models = [displacement_model(float(w), noise.sway_damping) for w in w0]
        self.F_e = block_diag(*[F for F, _, _ in models])
        B_e = block_diag(*[b[:, None] for _, b, _ in models])
        self.Qc_e = B_e @ B_e.T
        self.C_e = block_diag(*[(s_ * c)[None, :] for (_, _, c), s_ in zip(models, sig_e)])  # (3, 3m)
        P_e = solve_continuous_lyapunov(self.F_e, -self.Qc_e)  # stationary prior
        P = np.zeros(N_STATES)
        P[0:2] = noise.tilt_prior_rad**2
        P[2] = noise.heading_prior_rad**2
        P[DV] = noise.velocity_prior_mps**2
        P[DP] = noise.position_prior_m**2
        P[EPS] = noise.gyro_bias_sigma_rad_s**2
        P[NAB] = noise.accel_bias_sigma_mps2**2
        self.P = np.diag(P)
        self.P[DISP, DISP] = 0.5 * (P_e + P_e.T)
        self.R = np.eye(3) * noise.position_noise_m**2
        self.H = np.zeros((3, N_STATES))
        self.H[:, DP] = np.eye(3)
        self.H[:, DISP] = self.C_e
        self.epochs = 0
        self.nis_sum = np.zeros(3)  # sum over epochs of innovation^2 / its predicted variance, per n0 axis
        self._osc_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.prev_epoch: dict[str, Any] | None = None  # the last epoch record the filter consumed (set by the aligner)

    def _oscillator(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact Phi and Q_d of the displacement oscillators over dt (cached: the
        epochs have a fixed number of samples)."""
        key = round(dt, 9)
        if key not in self._osc_cache:
            from scipy.linalg import expm  # here: importing scipy.linalg costs ~0.3 s of every CLI start
            self._osc_cache[key] = _van_loan(self.F_e, self.Qc_e, dt, expm)
        return self._osc_cache[key]

    def _discrete(self, dt: float, f_n0: np.ndarray, C_bn0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = N_INS
        F = np.zeros((n, n))
        F[PSI, EPS] = -C_bn0
        F[DV, PSI] = skew(f_n0)
        F[DV, NAB] = C_bn0
        F[DV, DV] = -skew(self.w_ie)
        F[DP, DV] = np.eye(3)
        nz = self.nz
        q = np.zeros(n)
        q[PSI] = nz.gyro_arw_rad_sqrt_s**2
        q[DV] = nz.accel_vrw_mps_sqrt_s**2
        q[EPS] = nz.gyro_bias_drift_rad_s_sqrt_s**2
        q[NAB] = nz.accel_bias_drift_mps2_sqrt_s**2
        Phi_i, Q_i = _van_loan(F, np.diag(q), dt, _expm_nilpotent)
        Phi_e, Q_e = self._oscillator(dt)
        Phi = np.zeros((N_STATES, N_STATES))
        Qd = np.zeros((N_STATES, N_STATES))
        Phi[:n, :n], Qd[:n, :n] = Phi_i, Q_i
        Phi[n:, n:], Qd[n:, n:] = Phi_e, Q_e
        return Phi, Qd

    def step(self, dt: float, d_alpha_b0: np.ndarray, d_pos_b0: np.ndarray, C_mean_bb0: np.ndarray,
             dG1: np.ndarray, dG2: np.ndarray, C_n_n0: np.ndarray | None = None) -> None:
        """One epoch: mechanise, predict, update with the position, feed back.
        ``C_n_n0`` (n(t) -> n0 at the epoch's end) resolves the hull's displacement,
        modelled per local axis (heave along the local down), in n0: over 300 s the
        local down turns by 1.3 deg, and a 0.3 m heave would leak 7 mm into east."""
        if C_n_n0 is not None:
            self.H[:, DISP] = C_n_n0 @ self.C_e
        C = self.C
        p_new = self.p + self.v * dt + C @ d_pos_b0 + dG2
        self.v = self.v + C @ d_alpha_b0 + dG1 - np.cross(self.w_ie, self.v) * dt
        self.p = p_new
        Phi, Qd = self._discrete(dt, C @ d_alpha_b0 / dt, C @ C_mean_bb0)
        self.x = Phi @ self.x
        self.P = Phi @ self.P @ Phi.T + Qd
        S = self.H @ self.P @ self.H.T + self.R
        K = np.linalg.solve(S, self.H @ self.P).T
        nu = self.p - self.H @ self.x
        self.nis_sum += nu**2 / np.diag(S)
        self.x = self.x + K @ nu
        IKH = np.eye(N_STATES) - K @ self.H
        self.P = IKH @ self.P @ IKH.T + K @ self.R @ K.T
        # feedback: C_true = (I + [psi x]) C_est, v_true = v_est - dv, p_true = p_est - dp
        self.C = exp_so3(self.x[PSI]) @ self.C
        self.v = self.v - self.x[DV]
        self.p = self.p - self.x[DP]
        self.x[PSI] = 0.0
        self.x[DV] = 0.0
        self.x[DP] = 0.0
        self.epochs += 1
