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
and epoch if the model is right). Discretisation: the INS part in closed form
(:class:`InsDiscretisation`), the displacement part by Van Loan's exponential once per
epoch length.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ..quat import exp_so3, skew

#: resonators in series in the displacement model (per local axis): a band-pass of order
#: 2 x this, whose skirts fall as omega^(2 x this) away from the displacement's period
DISPLACEMENT_ORDER = 2
_M = 2 * DISPLACEMENT_ORDER  # displacement states per axis
N_INS = 15
N_STATES = N_INS + 3 * _M
PSI, DV, DP, EPS, NAB = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))
DISP = slice(N_INS, N_STATES)  # the displacement model's states, axis-major (N, E, D)


# The three small dense helpers below are written here, not taken from scipy.linalg: importing
# it costs ~0.3 s of CPU at every start of the CLI (a tenth of a replayed hour).


def block_diag(*mats: np.ndarray) -> np.ndarray:
    """The block-diagonal matrix of 2-d arrays (scipy.linalg.block_diag)."""
    out = np.zeros((sum(m.shape[0] for m in mats), sum(m.shape[1] for m in mats)))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r, c = r + m.shape[0], c + m.shape[1]
    return out


def lyapunov(F: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """X with F X + X F^T + Q = 0: the stationary covariance of x' = F x + w, E[w w^T] = Q
    dt (F stable), from the Kronecker form (n^2 unknowns: for the few states here)."""
    n = len(F)
    eye = np.eye(n)
    X = np.linalg.solve(np.kron(F, eye) + np.kron(eye, F), -Q.ravel()).reshape(n, n)
    return 0.5 * (X + X.T)


def expm(M: np.ndarray) -> np.ndarray:
    """exp(M): scaling and squaring with a Taylor series (the scaled norm <= 1/4, 18 terms:
    truncation below 1e-22 relative)."""
    norm = float(np.abs(M).sum(axis=1).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    A = M / 2.0**s
    out = np.eye(len(M))
    term = np.eye(len(M))
    for k in range(1, 19):
        term = term @ A / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def displacement_model(
    w0_rad_s: float, zeta: float, order: int = DISPLACEMENT_ORDER
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One axis of the hull's displacement: ``order`` resonators
    x'' + 2 zeta w0 x' + w0^2 x = u in series, each driven by the previous one's
    rate (the first by white noise of unit intensity), the displacement the last
    one's rate: a band-pass process with no power at zero frequency (a moored hull
    does not wander off) and skirts falling as omega^(2 order). Returns (F, b, c):
    x' = F x + b w, e = c x, scaled so that the stationary var(e) = 1."""
    m = 2 * order
    F = np.zeros((m, m))
    for k in range(order):
        i = 2 * k
        F[i, i + 1] = 1.0
        F[i + 1, i] = -(w0_rad_s**2)
        F[i + 1, i + 1] = -2.0 * zeta * w0_rad_s
        if k:
            F[i + 1, i - 1] = (
                2.0 * zeta * w0_rad_s
            )  # driven by the previous resonator's rate (unit gain at w0)
    b = np.zeros(m)
    b[1] = 1.0
    c = np.zeros(m)
    c[-1] = 1.0
    X = lyapunov(F, np.outer(b, b))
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
    #: the covariance (n0, m^2, row-major 3x3) of the hull's displacement faster than the epochs:
    #: sampled at the epochs' ends it is white measurement noise, added to position_noise_m^2
    sub_epoch_displacement_cov_m2: tuple[float, ...] | None = None
    tilt_prior_rad: float = np.radians(1.0)
    heading_prior_rad: float = np.radians(5.0)
    velocity_prior_mps: float = 0.5
    position_prior_m: float = 1.0


def _inv_spd3(S: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite 3x3 matrix by its cofactors (the
    innovation covariance, once per epoch: np.linalg's call overhead is ~10x the work)."""
    (a, b, c), (_, d, e), (_, _, f) = S.tolist()
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A + b * B + c * C
    return np.array([[A, B, C], [B, D, E], [C, E, F]]) / det


class InsDiscretisation:
    """Phi = exp(F dt) and Q_d = int_0^dt Phi(s) Qc Phi(s)^T ds of the INS part of the error
    model, in closed form (written by hand: the block structure is what makes it cheap).

    The chain bias -> attitude -> velocity -> position is nilpotent up to the Coriolis
    term W = -[w_ie x] on dv, so every block of Phi(s) is one of the matrix functions
    phi_j(s) = sum_k W^k s^(k+j) / (k+j)! times the epoch's A = [f_n0 x], C_bn0 or
    B = A C_bn0:

        Phi[psi, eps] = -s C_bn0
        Phi[dv, psi] = phi_1 A    Phi[dv, dv] = phi_0    Phi[dv, eps] = -phi_2 B    Phi[dv, nab] = phi_1 C_bn0
        Phi[dp, psi] = phi_2 A    Phi[dp, dv] = phi_1    Phi[dp, eps] = -phi_3 B    Phi[dp, nab] = phi_2 C_bn0

    and the noise (white, the same intensity on each axis of a block) gives Q_d blocks
    of the form int phi_i X phi_j^T ds with X = A A^T, B B^T, C_bn0 C_bn0^T or I:
    linear in X, with a 9x9 map per (i, j) that depends only on dt and W. Those maps
    and the phi_j(dt) are computed once per epoch length (series in W dt, |W dt| < 5e-3
    for any allowed epoch: 8 terms are exact to float64); per epoch there are a few 3x3
    products and one 27x27 matrix-vector product. C_bn0 is the epoch's mean attitude,
    not exactly orthogonal, so C_bn0 C_bn0^T is kept. Equal to Van Loan's exponential of
    the full model to rounding (tests/test_sway_filter.py)."""

    _TERMS = 8

    def __init__(
        self, dt: float, w_ie_n0: np.ndarray, q_psi: float, q_dv: float, q_eps: float, q_nab: float
    ) -> None:
        from math import factorial

        W = -skew(w_ie_n0)
        Wk = [np.linalg.matrix_power(W, k) for k in range(self._TERMS)]

        def moment(j: int, a: int) -> np.ndarray:  # int_0^dt s^a phi_j(s) ds
            return sum(
                (
                    Wk[k] * dt ** (k + j + a + 1) / (factorial(k + j) * (k + j + a + 1))
                    for k in range(self._TERMS)
                ),
                np.zeros((3, 3)),
            )

        def kron_moment(
            i: int, j: int
        ) -> np.ndarray:  # int_0^dt phi_i(s) (x) phi_j(s) ds: vec(phi_i X phi_j^T), row-major
            out = np.zeros((9, 9))
            for k in range(self._TERMS):
                for m in range(self._TERMS - k):
                    e = k + i + m + j + 1
                    out += np.kron(Wk[k], Wk[m]) * dt**e / (factorial(k + i) * factorial(m + j) * e)
            return out

        def phi(j: int) -> np.ndarray:
            return sum(
                (Wk[k] * dt ** (k + j) / factorial(k + j) for k in range(self._TERMS)), np.zeros((3, 3))
            )

        self.dt = dt
        self.q = (q_psi, q_dv, q_eps, q_nab)
        Phi = np.eye(N_INS)
        Phi[DV, DV] = phi(0)
        Phi[DP, DV] = phi(1)
        self.Phi0 = Phi
        self.phi_A = np.stack([phi(1), phi(2)])  # rows dv, dp of the psi column (times A)
        self.phi_B = -np.stack([phi(2), phi(3)])  # ... of the eps column (times B)
        self.phi_C = np.stack([phi(1), phi(2)])  # ... of the nab column (times C_bn0)
        # Q_d's (dv, dv), (dv, dp), (dp, dp) blocks, stacked, as a linear map of [A A^T, B B^T, C C^T]
        pairs = ((1, 1), (1, 2), (2, 2))
        self.L = np.block(
            [
                [q_psi * kron_moment(i, j), q_eps * kron_moment(i + 1, j + 1), q_nab * kron_moment(i, j)]
                for i, j in pairs
            ]
        )
        eye = np.eye(3).ravel()
        self.L_const = np.concatenate([q_dv * kron_moment(i - 1, j - 1) @ eye for i, j in pairs])
        Q = np.zeros((N_INS, N_INS))
        Q[PSI, PSI] = q_psi * dt * np.eye(3)
        Q[EPS, EPS] = q_eps * dt * np.eye(3)
        Q[NAB, NAB] = q_nab * dt * np.eye(3)
        self.Q0 = Q
        # (psi, dv), (psi, dp): A^T (q_psi int phi_j)^T + C B^T (q_eps int s phi_{j+1})^T
        self.psi_A = np.stack([(q_psi * moment(1, 0)).T, (q_psi * moment(2, 0)).T])
        self.psi_B = np.stack([(q_eps * moment(2, 1)).T, (q_eps * moment(3, 1)).T])
        self.eps_B = -q_eps * np.stack([moment(2, 0), moment(3, 0)])  # (dv, eps), (dp, eps) times B
        self.nab_C = q_nab * np.stack([moment(1, 0), moment(2, 0)])  # (dv, nab), (dp, nab) times C
        self.psi_psi_C = q_eps * dt**3 / 3.0
        self.psi_eps_C = -q_eps * dt**2 / 2.0
        self._linear_map()

    def _blocks(
        self, f: np.ndarray, C: np.ndarray, B: np.ndarray, X: np.ndarray, CBt: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Phi and the upper triangle of Q_d from the epoch's f_n0, C = C_bn0, B = A C,
        X = [A A^T, B B^T, C C^T], CBt = C B^T, each entering linearly."""
        A = skew(f)
        Phi = self.Phi0.copy()
        Phi[PSI, EPS] = -self.dt * C
        Phi[3:9, PSI] = (self.phi_A @ A).reshape(6, 3)
        Phi[3:9, EPS] = (self.phi_B @ B).reshape(6, 3)
        Phi[3:9, NAB] = (self.phi_C @ C).reshape(6, 3)
        Q = self.Q0.copy()
        Q[PSI, PSI] += self.psi_psi_C * X[2]
        Q[PSI, 3:9] = (A.T @ self.psi_A + CBt @ self.psi_B).transpose(1, 0, 2).reshape(3, 6)
        Q[PSI, EPS] = self.psi_eps_C * C
        Q[DV, DV], Q[DV, DP], Q[DP, DP] = (self.L @ X.ravel() + self.L_const).reshape(3, 3, 3)
        Q[3:9, EPS] = (self.eps_B @ B).reshape(6, 3)
        Q[3:9, NAB] = (self.nab_C @ C).reshape(6, 3)
        return Phi, np.triu(Q)

    def _linear_map(self) -> None:
        """_blocks as one matrix on z = [f, C, B, X, CBt] (57 numbers): per epoch one
        small matrix-vector product instead of a dozen 3x3 products (numpy's per-call
        cost, not the arithmetic, is what an epoch pays)."""
        z0 = np.zeros(57)
        base = np.concatenate([m.ravel() for m in self._blocks(*self._unpack(z0))])
        cols = []
        for i in range(57):
            z = z0.copy()
            z[i] = 1.0
            cols.append(np.concatenate([m.ravel() for m in self._blocks(*self._unpack(z))]) - base)
        M = np.column_stack(cols)
        self.rows = np.nonzero(np.any(M != 0.0, axis=1))[0]  # the entries an epoch changes
        self.M = M[self.rows]
        self.base = base
        n2 = N_INS * N_INS
        phi_rows, q_rows = self.rows[self.rows < n2], self.rows[self.rows >= n2] - n2
        self.n_phi = len(phi_rows)
        self.phi_idx = phi_rows
        r, c = np.divmod(q_rows, N_INS)
        self.q_idx, self.q_idx_t = q_rows, c * N_INS + r

    @staticmethod
    def _unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (
            z[0:3],
            z[3:12].reshape(3, 3),
            z[12:21].reshape(3, 3),
            z[21:48].reshape(3, 3, 3),
            z[48:57].reshape(3, 3),
        )

    def __call__(self, f_n0: np.ndarray, C_bn0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Phi (15, 15) and Q_d (15, 15) for the epoch's specific force (n0, m/s^2) and mean
        attitude C_b^n0."""
        S = np.empty((3, 3, 3))  # not a shared buffer: the instance is shared between filters
        S[0] = skew(f_n0)
        S[2] = C_bn0
        np.matmul(S[0], C_bn0, out=S[1])  # B = A C
        X = S @ S.transpose(0, 2, 1)  # A A^T, B B^T, C C^T
        z = np.concatenate([f_n0, C_bn0.ravel(), S[1].ravel(), X.ravel(), (C_bn0 @ S[1].T).ravel()])
        vals = self.M @ z
        n2 = N_INS * N_INS
        Phi = self.base[:n2].reshape(N_INS, N_INS).copy()
        Q = self.base[n2:].reshape(N_INS, N_INS) + self.base[n2:].reshape(N_INS, N_INS).T
        Q[np.diag_indices(N_INS)] *= 0.5
        Phi.flat[self.phi_idx] += vals[: self.n_phi]
        Q.flat[self.q_idx] += vals[self.n_phi :]
        Q.flat[self.q_idx_t] = Q.flat[self.q_idx]
        return Phi, Q


#: distinct epoch lengths whose discretisations a filter keeps
_CACHE_MAX = 16


def _dt_key(dt: float) -> float:
    """The epoch length the cached discretisations are looked up by, to 10 us: epochs have a
    fixed sample count, and a logger's timestamp jitter (microseconds) must not make every
    epoch a new entry (the discretisation's error from it is below 1e-5 relative)."""
    return round(dt, 5)


@lru_cache(maxsize=8)
def _ins_discretisation(
    dt: float, w_ie_n0: tuple[float, float, float], q_psi: float, q_dv: float, q_eps: float, q_nab: float
) -> InsDiscretisation:
    """Shared between filters (a restart, the iterated start's passes): ~10 ms to build."""
    return InsDiscretisation(dt, np.array(w_ie_n0), q_psi, q_dv, q_eps, q_nab)


def _van_loan(F: np.ndarray, Qc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = exp(F dt) and Q_d = int Phi Qc Phi^T over dt from one exponential (Van Loan 1978)."""
    n = len(F)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    E_ = expm(M * dt)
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
        models = [displacement_model(float(w), noise.sway_damping) for w in w0]
        self.F_e = block_diag(*[F for F, _, _ in models])
        B_e = block_diag(*[b[:, None] for _, b, _ in models])
        self.Qc_e = B_e @ B_e.T
        self.C_e = block_diag(
            *[(s_ * c)[None, :] for (_, _, c), s_ in zip(models, sig_e, strict=True)]
        )  # (3, 3m)
        P_e = block_diag(*[lyapunov(F, np.outer(b, b)) for F, b, _ in models])  # stationary prior, per axis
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
        if noise.sub_epoch_displacement_cov_m2 is not None:
            self.R = self.R + np.asarray(noise.sub_epoch_displacement_cov_m2, dtype=float).reshape(3, 3)
        self.H = np.zeros((3, N_STATES))
        self.H[:, DP] = np.eye(3)
        self.H[:, DISP] = self.C_e
        self._eye = np.eye(N_STATES)
        self._w_ie_x = skew(w_ie_n0)  # w_ie x v as a product
        self.epochs = 0
        self.nis_sum = np.zeros(3)  # sum over epochs of innovation^2 / its predicted variance, per n0 axis
        self._osc_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._ins_cache: dict[float, InsDiscretisation] = {}
        self._tpl_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.prev_epoch: dict[str, Any] | None = (
            None  # the last epoch record the filter consumed (set by the aligner)
        )
        #: the factor on the measured high-rate white noise this filter's noise was built with (the
        #: aligner's bank of noise hypotheses) and the sigma basis that goes with it (set by the aligner)
        self.noise_scale = 1.0
        self.basis = ""

    @property
    def nis_max(self) -> float:
        """The largest per-axis mean of the normalised innovations (about 1 if the noise and
        displacement models are right; far below 1: the model's noise is larger than the data's)."""
        return float(np.max(self.nis_sum)) / max(self.epochs, 1)

    def _oscillator(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact Phi and Q_d of the displacement oscillators over dt (cached: the
        epochs have a fixed number of samples)."""
        key = _dt_key(dt)
        if key not in self._osc_cache:
            self._osc_cache[key] = _van_loan(self.F_e, self.Qc_e, dt)
        return self._osc_cache[key]

    def _discrete(self, dt: float, f_n0: np.ndarray, C_bn0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = _dt_key(dt)
        if len(self._tpl_cache) > _CACHE_MAX:  # bounded whatever the timestamps do
            self._osc_cache.clear()
            self._ins_cache.clear()
            self._tpl_cache.clear()
        ins = self._ins_cache.get(key)
        if ins is None:
            nz = self.nz
            ins = self._ins_cache[key] = _ins_discretisation(
                key,
                tuple(float(w) for w in self.w_ie),
                nz.gyro_arw_rad_sqrt_s**2,
                nz.accel_vrw_mps_sqrt_s**2,
                nz.gyro_bias_drift_rad_s_sqrt_s**2,
                nz.accel_bias_drift_mps2_sqrt_s**2,
            )
        Phi_i, Q_i = ins(f_n0, C_bn0)
        tpl = self._tpl_cache.get(key)
        if tpl is None:  # the displacement blocks, fixed for an epoch length
            Phi_e, Q_e = self._oscillator(dt)
            tpl = self._tpl_cache[key] = (np.zeros((N_STATES, N_STATES)), np.zeros((N_STATES, N_STATES)))
            tpl[0][N_INS:, N_INS:], tpl[1][N_INS:, N_INS:] = Phi_e, Q_e
        Phi, Qd = tpl[0].copy(), tpl[1].copy()
        Phi[:N_INS, :N_INS], Qd[:N_INS, :N_INS] = Phi_i, Q_i
        return Phi, Qd

    def step(
        self,
        dt: float,
        d_alpha_b0: np.ndarray,
        d_pos_b0: np.ndarray,
        C_mean_bb0: np.ndarray,
        dG1: np.ndarray,
        dG2: np.ndarray,
        C_n_n0: np.ndarray | None = None,
    ) -> None:
        """One epoch: mechanise, predict, update with the position, feed back.
        ``C_n_n0`` (n(t) -> n0 at the epoch's end) resolves the hull's displacement,
        modelled per local axis (heave along the local down), in n0: over 300 s the
        local down turns by 1.3 deg, and a 0.3 m heave would leak 7 mm into east."""
        H = self.H
        if C_n_n0 is not None:
            H[:, DISP] = C_n_n0 @ self.C_e
        C = self.C
        dv_n0 = C @ d_alpha_b0
        p_new = self.p + self.v * dt + C @ d_pos_b0 + dG2
        self.v = self.v + dv_n0 + dG1 - (self._w_ie_x @ self.v) * dt
        self.p = p_new
        Phi, Qd = self._discrete(dt, dv_n0 / dt, C @ C_mean_bb0)
        x = Phi @ self.x
        P = Phi @ self.P @ Phi.T + Qd
        HP = H @ P
        S = HP @ H.T + self.R
        K = (_inv_spd3(S) @ HP).T
        nu = self.p - H @ x
        self.nis_sum += nu**2 / np.diag(S)
        self.x = x + K @ nu
        IKH = self._eye - K @ H
        self.P = IKH @ P @ IKH.T + K @ self.R @ K.T
        # feedback: C_true = (I + [psi x]) C_est, v_true = v_est - dv, p_true = p_est - dp
        self.C = exp_so3(self.x[PSI]) @ self.C
        self.v = self.v - self.x[DV]
        self.p = self.p - self.x[DP]
        self.x[PSI] = 0.0
        self.x[DV] = 0.0
        self.x[DP] = 0.0
        self.epochs += 1
