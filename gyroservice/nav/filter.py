"""Error-state Kalman filter of the strapdown navigation (:mod:`.mechanisation`).

State (29, errors of the estimate: estimate minus truth):

====== ========== ==================================================================
index  name       meaning, unit, frame
====== ========== ==================================================================
0-2    phi        attitude error, small rotation vector in NED (rad):
                  C_nb_est = Exp(phi) C_nb_true; phi_D is the heading error
3-5    dv         velocity error, NED, m/s
6-8    dp         position error, NED, m (north, east, down)
9-11   b_g        gyro bias left after compensation, body FRD, rad/s
12-14  b_a        accelerometer bias left after compensation, body FRD, m/s^2
15-17  s_g        gyro scale-factor error left after compensation, body, 1
18-20  dp_anchor  position error of the swaying-in-place anchor (a clone of dp, m);
                  zero rows and columns while no anchor is held
21-22  current    water current, north and east, m/s (what a speed log's reference
                  moves with; observable only with SOG/COG or position as well)
23-25  w_g        gyro bias wander, body, rad/s (first-order Gauss-Markov)
26-28  w_a        accelerometer bias wander, body, m/s^2 (first-order Gauss-Markov)
====== ========== ==================================================================

Continuous dynamics (phi-angle form; w_in = w_ie + w_en, f_n = C_nb f_b):

    phi'  = -w_in x phi + C_nb (b_g + w_g + diag(w_b) s_g) - dw_in + C_nb n_g
    dv'   = -f_n x phi + C_nb (b_a + w_a) - (2 w_ie + w_en) x dv + v x (2 dw_ie + dw_en)
            + [0, 0, 2 g / R] dp_D + C_nb n_a
    dp'   = dv
    b_g'  = n_bg,  b_a' = n_ba  (the drift below), s_g' = 0, dp_anchor' = 0,
    current' = n_c (a random walk),  w' = -w / tau_w + n_w

with dw_ie = W [-sin L, 0, -cos L] dp_N / (RM + h) and dw_en the transport rate's
derivative in dv (and dp_N). Noise: gyro ARW and accelerometer VRW (white, rad^2/s,
m^2/s^3, isotropic so the frame does not matter); a bias with a flat Allan floor B
(flicker) is a constant (b_g, b_a: its value at the alignment, which also drifts away
early, :class:`NoiseModel`) plus a wander that never stops (w_g, w_a: Gauss-Markov with
sigma B / 0.62, whose Allan deviation peaks at B near 1.9 tau_w). Transition over an interval T: the
averaged matrices of the
mechanisation's sums, Phi = I + F T + (F T)^2 / 2, Q_d = Q T + (F Q + Q F^T) T^2 / 2
+ F Q F^T T^3 / 3 (F T < 1e-2 at the propagation rates used).

Measurements are linear in the error state: y = h(estimate) - z = H dx + noise, gated
by the chi-square test of the innovation y^T S^-1 y (S = H P H^T + R) before use
(Joseph form update, written in rank-m products: :meth:`ErrorStateFilter.update`). After
each used measurement the estimate is fed back into the mechanisation and the error state
is zeroed (:meth:`ErrorStateFilter.take_correction`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np

from ..constants import DEG_PER_RAD, MPS2_PER_UG, OMEGA_IE_RAD_S, RAD_S_PER_DPH
from ..earth import A_M, normal_gravity_mps2, radii_m
from .mechanisation import PropagationSums

if TYPE_CHECKING:
    from ..aligners.base import Solution
    from ..sensor_profile import SensorProfile

PHI, VEL, POS, BG, BA, SG, ANCHOR = (slice(i, i + 3) for i in range(0, 21, 3))
CURRENT = slice(21, 23)
WG, WA = slice(23, 26), slice(26, 29)
N_STATES = 29
#: sigma of a first-order Gauss-Markov process whose Allan deviation peaks at 1 (the peak
#: is 0.618 sigma, at 1.89 tau).
GM_SIGMA_PER_ALLAN_PEAK = 1.0 / 0.618


#: A bias with a flat Allan floor B (flicker) wanders from its value at the alignment to
#: about this many B (2.2 B after 15 min, 2.5 B after 2 h: the flatness makes the growth
#: logarithmic), most of it within minutes.
BIAS_DRIFT_PER_INSTABILITY = 2.0


@dataclass(frozen=True)
class NoiseModel:
    """White noise densities and the bias drift of the filter's process model.

    The biases drift away from their values at the alignment by a variance
    ``S^2 (1 - exp(-t / tau))`` (S = BIAS_DRIFT_PER_INSTABILITY x the profile's bias
    instability, t the time since the alignment, tau ``bias_drift_time_s``): the
    discrete process noise over [t, t + T] is S^2 (exp(-t/tau) - exp(-(t+T)/tau))."""

    gyro_arw_rad_sqrt_s: float
    accel_vrw_mps_sqrt_s: float
    gyro_bias_drift_rad_s: float
    accel_bias_drift_mps2: float
    bias_drift_time_s: float
    current_walk_mps_sqrt_s: float = 0.0
    gyro_wander_rad_s: float = 0.0
    accel_wander_mps2: float = 0.0
    wander_time_s: float = 900.0

    def q_continuous(self) -> np.ndarray:
        q = np.zeros(N_STATES)
        q[PHI] = self.gyro_arw_rad_sqrt_s**2
        q[VEL] = self.accel_vrw_mps_sqrt_s**2
        q[CURRENT] = self.current_walk_mps_sqrt_s**2
        q[WG] = 2.0 * self.gyro_wander_rad_s**2 / self.wander_time_s
        q[WA] = 2.0 * self.accel_wander_mps2**2 / self.wander_time_s
        return np.diag(q)

    def q_bias(self, t_s: float, dt_s: float) -> np.ndarray:
        """Discrete bias drift variances over [t_s, t_s + dt_s] (the 6 bias states)."""
        tau = self.bias_drift_time_s
        frac = math.exp(-t_s / tau) - math.exp(-(t_s + dt_s) / tau)
        return self._bias_drift_var * frac

    @cached_property
    def _bias_drift_var(self) -> np.ndarray:
        return np.r_[np.full(3, self.gyro_bias_drift_rad_s**2), np.full(3, self.accel_bias_drift_mps2**2)]


def error_dynamics(
    sums: PropagationSums,
    v_ned_mps: np.ndarray,
    latitude_rad: float,
    height_m: float,
    wander_time_s: float = 900.0,
) -> np.ndarray:
    """The continuous F (N_STATES square), averaged over the interval of ``sums``.

    Element by element on Python floats into a copy of the constant part (the skew
    matrices and the 3 x 3 products written out): the filter pays this once per epoch,
    and a few dozen small numpy calls cost more than the whole propagation."""
    T = sums.dt_s
    C = sums.C_nb_dt / T
    Cw = sums.C_nb_w_dt / T
    fn, fe, fd = (float(x) / T for x in sums.dv_ned_mps)
    rm, rn = radii_m(latitude_rad)
    h = height_m
    rmh, rnh = float(rm) + h, float(rn) + h
    sl, cl, tl = math.sin(latitude_rad), math.cos(latitude_rad), math.tan(latitude_rad)
    vn, ve, vd = (float(x) for x in v_ned_mps)
    wie_n, wie_d = OMEGA_IE_RAD_S * cl, -OMEGA_IE_RAD_S * sl  # w_ie = (wie_n, 0, wie_d)
    wen_n, wen_e, wen_d = ve / rnh, -vn / rmh, -ve * tl / rnh
    # d(w_ie)/d(dp_N), d(w_en)/d(dv) = [[0, a, 0], [-b, 0, 0], [0, -c, 0]], d(w_en_D)/d(dp_N):
    # dp_N enters through the latitude
    dwie_n, dwie_d = OMEGA_IE_RAD_S * -sl / rmh, OMEGA_IE_RAD_S * -cl / rmh
    a_v, b_v, c_v = 1.0 / rnh, 1.0 / rmh, tl / rnh
    dwen_dp = -ve / (cl**2 * rnh * rmh)
    F = _f_constant(wander_time_s).copy()
    # PHI rows: -[w_in x] phi - dw_en/dv dv - (dw_ie + dw_en)/dp dp + C (b_g + w_g) + Cw s_g
    w0, w1, w2 = wie_n + wen_n, 0.0 + wen_e, wie_d + wen_d
    F[0, 1], F[0, 2], F[1, 0], F[1, 2], F[2, 0], F[2, 1] = w2, -w1, -w2, w0, w1, -w0
    F[0, 4], F[1, 3], F[2, 4] = -a_v, b_v, c_v
    F[0, 6], F[2, 6] = -dwie_n, -(dwie_d + dwen_dp)
    F[0:3, 9:12] = C
    F[0:3, 23:26] = C
    F[0:3, 15:18] = Cw
    # VEL rows: -[f_n x] phi - [(2 w_ie + w_en) x] dv + [v x] (dw_en/dv dv + (2 dw_ie + dw_en)/dp dp) + C
    # (b_a + w_a)
    F[3, 1], F[3, 2], F[4, 0], F[4, 2], F[5, 0], F[5, 1] = fd, -fe, -fd, fn, fe, -fn
    u0, u1, u2 = 2.0 * wie_n + wen_n, 0.0 + wen_e, 2.0 * wie_d + wen_d
    # -[u x] + [v x] @ d(w_en)/d(dv) (the product's third column is zero)
    F[3, 3], F[3, 4], F[3, 5] = vd * b_v, u2 + -ve * c_v, -u1
    F[4, 3], F[4, 4], F[4, 5] = -u2, vd * a_v + vn * c_v, u0
    F[5, 3], F[5, 4] = u1 + -vn * b_v, -u0 + -ve * a_v
    # [v x] @ (2 dw_ie + dw_en)/d(dp): column 0 only, p = (2 dwie_n, 0, 2 dwie_d + dwen_dp)
    p0, p2 = 2.0 * dwie_n, 2.0 * dwie_d + dwen_dp
    F[3, 6], F[4, 6], F[5, 6] = ve * p2, vd * p0 - vn * p2, -ve * p0
    F[5, 8] = 2.0 * normal_gravity_mps2(latitude_rad, h) / A_M
    F[3:6, 12:15] = C
    F[3:6, 26:29] = C
    return F  # the biases' rows are zero (random walks), so are the anchor's (a constant)


@lru_cache(maxsize=4)
def _f_constant(wander_time_s: float) -> np.ndarray:
    """The part of F that does not change: dp' = dv, the wander's decay."""
    F = np.zeros((N_STATES, N_STATES))
    F[POS, VEL] = np.eye(3)
    F[WG, WG] = F[WA, WA] = -np.eye(3) / wander_time_s
    F.flags.writeable = False
    return F


_DIAG = np.arange(N_STATES)
_EYE = np.eye(N_STATES)
_EYE.flags.writeable = False
_BIAS = np.arange(BG.start, BA.stop)
#: the heading error and every gyro-bias-like state (bias, scale factor, wander): what a
#: still or swaying base cannot separate (the east gyro bias and the heading are one
#: observable combination there; Navigator: the consider set before the first motion)
HEADING_AND_GYRO = np.r_[
    2, np.arange(BG.start, BG.stop), np.arange(SG.start, SG.stop), np.arange(WG.start, WG.stop)
]


class ErrorStateFilter:
    """Covariance ``P`` (N_STATES square) and the error estimate ``x`` since the last feedback."""

    def __init__(self, P0: np.ndarray, noise: NoiseModel) -> None:
        if P0.shape != (N_STATES, N_STATES):
            raise ValueError(f"P0 must be {N_STATES} x {N_STATES}")
        self.P = 0.5 * (P0 + P0.T)
        self.x = self._x_zero = np.zeros(N_STATES)  # x is this object while it is zero
        self.noise = noise
        self._Qc = noise.q_continuous()
        self._qc = np.diag(self._Qc).copy()
        self.anchor = False
        self.t_s = 0.0  # data time since the start (the bias drift's clock)
        # (H, S, K, P, P H^T) of the last innovation: its gain, while P is that P
        self._gain: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def propagate(
        self, sums: PropagationSums, v_ned_mps: np.ndarray, latitude_rad: float, height_m: float
    ) -> None:
        """Carry P (and x, zero between feedbacks) over the interval of ``sums``."""
        T = sums.dt_s
        if not T > 0:
            return
        F = error_dynamics(sums, v_ned_mps, latitude_rad, height_m, self.noise.wander_time_s)
        FT = F * T
        Phi = FT.copy()
        Phi[_DIAG, _DIAG] += 1.0
        Phi += (0.5 * FT) @ FT
        FQ = F * self._qc[None, :]  # Q is diagonal
        Qd = (FQ + FQ.T) * (0.5 * T * T)
        Qd[_DIAG, _DIAG] += self._qc * T
        Qd += (FQ @ F.T) * (T**3 / 3.0)
        Qd[_BIAS, _BIAS] += self.noise.q_bias(self.t_s, T)
        self.t_s += T
        P = Phi @ self.P @ Phi.T + Qd
        self.P = 0.5 * (P + P.T)
        if self.x is not self._x_zero:
            self.x = Phi @ self.x

    def innovation(self, y: np.ndarray, H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, float]:
        """(S, chi-square statistic y^T S^-1 y) of a measurement. The gain comes out of the
        same inverse and is kept for an :meth:`update` with this H and S.

        A measurement of one or two rows (every aid, the height hold, the swaying
        displacement) is inverted in closed form on Python floats: numpy's per-call cost for
        a 2 x 2 solve is most of an aiding record's update. A singular or non-finite S gives
        a NaN statistic (the gate rejects it)."""
        A = self.P @ H.T  # P H^T (P is symmetric): the gain's numerator, (H P)^T
        S = H @ A + R
        Si = _inverse(S)
        if Si is None:
            self._gain = None
            return S, float("nan")
        m = len(y)
        if m == 1:
            y0 = float(y[0])
            d2 = y0 * y0 * float(Si[0, 0])  # (a product overflows to inf, a float power raises)
        elif m == 2:
            (y0, y1), ((s00, s01), (s10, s11)) = y.tolist(), Si.tolist()
            d2 = y0 * (s00 * y0 + s01 * y1) + y1 * (s10 * y0 + s11 * y1)
        else:
            d2 = float(y @ Si @ y)
        self._gain = (H, S, A @ Si, self.P, A)
        return S, d2

    def update(
        self, y: np.ndarray, H: np.ndarray, R: np.ndarray, S: np.ndarray, consider: np.ndarray | None = None
    ) -> None:
        """Kalman update with innovation ``y = h(estimate) - z - H x`` already gated.
        ``consider``: states the update must not correct (a Schmidt "consider" update: their
        gain rows are zero; the Joseph form keeps P that of this suboptimal gain, so they
        gain no information and keep their correlations honest).

        The Joseph form (I - K H) P (I - K H)^T + K R K^T, in rank-m products instead of
        three N_STATES-square ones (A = P H^T, S = H A + R): written out, P - K A^T - A K^T +
        (K S) K^T, the same matrix for any gain K (to rounding); with the optimal gain (no
        consider set, every aiding record) that is P - A S^-1 A^T, taken as P - G G^T with
        G = A L^-T (S = L L^T, closed form for 1-2 rows): exactly symmetric, and a third of
        the numpy calls."""
        g = self._gain
        if g is not None and g[0] is H and g[1] is S and g[3] is self.P:
            K, A = g[2], g[4]
        else:
            A = self.P @ H.T
            Si = _inverse(S)
            K = A @ (Si if Si is not None else np.linalg.inv(S))
        self._gain = None
        if consider is not None:
            K = K.copy()
            K[consider, :] = 0.0
        # (x is zero after every feedback: an aid's update skips H x)
        self.x = K @ y if self.x is self._x_zero else self.x + K @ (y - H @ self.x)
        G = _root_gain(A, S) if consider is None else None
        if G is not None:
            self.P = self.P - G @ G.T  # both exactly symmetric (numpy's G G^T is a syrk)
            return
        KAt = K @ A.T
        P = self.P - KAt - KAt.T + (K @ S) @ K.T
        self.P = 0.5 * (P + P.T)

    def take_correction(self) -> np.ndarray:
        """The error estimate to feed back; the error state restarts at zero."""
        x, self.x = self.x, np.zeros(N_STATES)
        self._x_zero = self.x
        return x

    def set_anchor(self) -> None:
        """Clone the position error into the anchor states (start swaying in place)."""
        self._gain = None
        self.P[ANCHOR, :] = self.P[POS, :]
        self.P[:, ANCHOR] = self.P[:, POS]
        self.P[ANCHOR, ANCHOR] = self.P[POS, POS]
        self.anchor = True

    def drop_anchor(self) -> None:
        self._gain = None
        self.P[ANCHOR, :] = 0.0
        self.P[:, ANCHOR] = 0.0
        self.x[ANCHOR] = 0.0
        self.anchor = False

    def sigma(self, idx: slice | int) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.P)[idx], 0.0))


def _inverse(S: np.ndarray) -> np.ndarray | None:
    """S^-1 of an innovation covariance (symmetric), None when it is singular or not
    finite. One and two rows in closed form on floats, more by LAPACK."""
    m = S.shape[0]
    if m == 1:
        s = float(S[0, 0])
        return np.array([[1.0 / s]]) if s != 0.0 and math.isfinite(s) else None
    if m == 2:
        (a, b), (c, d) = S.tolist()
        det = a * d - b * c
        if det == 0.0 or not math.isfinite(det):
            return None
        return np.array([[d / det, -b / det], [-c / det, a / det]])
    if not np.all(np.isfinite(S)):
        return None
    try:
        return np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return None


def _root_gain(A: np.ndarray, S: np.ndarray) -> np.ndarray | None:
    """G = A L^-T with S = L L^T (so G G^T = A S^-1 A^T) for one or two rows, in closed
    form; None for more rows, or an S that is not positive definite to rounding."""
    m = S.shape[0]
    if m == 1:
        s = float(S[0, 0])
        return A * (1.0 / math.sqrt(s)) if s > 0.0 and math.isfinite(s) else None
    if m != 2:
        return None
    (a, b), (c, d) = S.tolist()
    b = 0.5 * (b + c)
    if not (a > 0.0 and math.isfinite(a)):
        return None
    l11 = math.sqrt(a)
    l21 = b / l11
    q = d - l21 * l21
    if not (q > 0.0 and math.isfinite(q)):
        return None
    l22 = math.sqrt(q)
    return A @ np.array([[1.0 / l11, -l21 / (l11 * l22)], [0.0, 1.0 / l22]])


def chi2_quantile(probability: float, dof: int) -> float:
    """The value a chi-square variable with ``dof`` degrees of freedom stays below with
    ``probability`` (the innovation gate): the survival function's closed form for whole
    ``dof`` inverted by bisection, to 1e-13 (tests/test_nav_filter.py checks it against
    scipy.special.chdtri, whose import alone costs ~0.2 s of every daemon and replay
    start). NaN for ``dof`` < 1, as chdtri."""
    if dof < 1:
        return float("nan")
    tail = 1.0 - probability
    lo, hi = 0.0, float(dof)
    while _chi2_sf(hi, dof) > tail:
        hi *= 2.0
    while hi - lo > 1e-13 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _chi2_sf(mid, dof) > tail else (lo, mid)
    return 0.5 * (lo + hi)


def _chi2_sf(x: float, dof: int) -> float:
    """P(chi-square with ``dof`` >= 1 degrees of freedom > x): sum e^(-x/2) (x/2)^i / i!
    (i < dof/2) for even dof, erfc(sqrt(x/2)) + sum sqrt(2/pi) e^(-x/2) x^(i-1/2) / (2i-1)!!
    (1 <= i <= (dof-1)/2) for odd; the terms by their logarithms (no overflow at large
    dof, no cancellation in the tail)."""
    if not x > 0.0:
        return 1.0
    h, lx = 0.5 * x, math.log(x)
    if dof % 2 == 0:
        lt, lh = -h, lx - math.log(2.0)
        total = math.exp(lt)
        for i in range(1, dof // 2):
            lt += lh - math.log(i)
            total += math.exp(lt)
        return total
    total = math.erfc(math.sqrt(h))
    lt = 0.5 * math.log(2.0 / math.pi) + 0.5 * lx - h
    for i in range(1, (dof + 1) // 2):
        if i > 1:
            lt += lx - math.log(2 * i - 1)
        total += math.exp(lt)
    return total


@dataclass(frozen=True)
class InitialState:
    """The filter's start from an alignment: covariance and the bias compensation (body)."""

    P0: np.ndarray
    gyro_bias_body_rad_s: np.ndarray
    accel_bias_body_mps2: np.ndarray


def _bias_prior(
    estimate_ned: list[float | None], unit: float, turn_on: float, floor: float, C_bn: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(body estimate, body covariance, NED variances) of a triad's bias from the
    alignment's N-frame estimates (``None``: not observed, prior = turn-on sigma)."""
    b_ned = np.array([0.0 if b is None else float(b) * unit for b in estimate_ned])
    var_ned = np.array([turn_on**2 if b is None else min(turn_on, floor) ** 2 for b in estimate_ned])
    return C_bn @ b_ned, C_bn @ np.diag(var_ned) @ C_bn.T, var_ned


def initial_state(
    solution: Solution,
    profile: SensorProfile,
    latitude_rad: float,
    velocity_sigma_mps: float,
    position_sigma_m: float,
    correlate: bool = True,
    current_sigma_mps: float = 0.0,
) -> InitialState:
    """P0 and bias compensation from an alignment :class:`~gyroservice.aligners.base.Solution`
    and the sensor profile.

    Attitude: tilt and heading sigmas of the solution. Velocity and position: the given
    sigmas (aligned at rest, at the configured site); water current ``current_sigma_mps``
    per axis. Biases: the solution's N-frame
    estimates where it has them (sigma: the profile's bias instability, or the white
    noise averaged over the alignment when larger, never above the turn-on sigma), the
    turn-on sigma where it has none. Gyro scale factor: the profile's sigma (0 if none).

    ``correlate``: a still-base gyrocompass balances the unknown biases against the
    attitude (heading error = -b_E / (W cos L), north tilt = -b_aE / g, east tilt =
    b_aN / g), so those errors start correlated; the correlations are set (capped at 0.95)
    so that turning, which changes which bias feeds which error, is predicted right.
    """
    C_bn = np.asarray(solution.C_bn, dtype=float)
    T = max(float(solution.duration_s), 1.0)
    g = normal_gravity_mps2(latitude_rad, 0.0)
    sg_turn_on = float(np.hypot(profile.gyro_bias_sigma_rad_s, profile.gyro_bias_instability_rad_s))
    sa_turn_on = float(np.hypot(profile.accel_bias_sigma_mps2, profile.accel_bias_instability_mps2))
    sg_floor = max(profile.gyro_bias_instability_rad_s, profile.gyro_arw_rad_sqrt_s / np.sqrt(T))
    sa_floor = max(profile.accel_bias_instability_mps2, profile.accel_vrw_mps_sqrt_s / np.sqrt(T))
    bg, Pbg, var_bg_ned = _bias_prior(solution.gyro_bias_ned_dph, RAD_S_PER_DPH, sg_turn_on, sg_floor, C_bn)
    ba, Pba, var_ba_ned = _bias_prior(solution.accel_bias_ned_ug, MPS2_PER_UG, sa_turn_on, sa_floor, C_bn)
    P = np.zeros((N_STATES, N_STATES))
    tilt_var = (solution.tilt_sigma_deg / DEG_PER_RAD) ** 2
    head_var = (solution.heading_sigma_deg / DEG_PER_RAD) ** 2
    P[PHI, PHI] = np.diag([tilt_var, tilt_var, head_var])
    P[VEL, VEL] = np.eye(3) * velocity_sigma_mps**2
    P[POS, POS] = np.eye(3) * position_sigma_m**2
    P[BG, BG] = Pbg
    P[BA, BA] = Pba
    P[SG, SG] = np.eye(3) * ((profile.gyro_scale_factor_sigma_ppm or 0.0) * 1e-6) ** 2
    P[CURRENT, CURRENT] = np.eye(2) * current_sigma_mps**2
    if correlate:
        w_h = OMEGA_IE_RAD_S * np.cos(latitude_rad)
        # covariances with the NED bias components, then to the body bias states
        c_ned = np.zeros((3, 3))  # rows phi (N, E, D), columns bias (N, E, D)
        c_ned[2, 1] = _capped(-var_bg_ned[1] / w_h, head_var, var_bg_ned[1])
        P[PHI, BG] = c_ned @ C_bn.T
        c_ned = np.zeros((3, 3))
        c_ned[0, 1] = _capped(-var_ba_ned[1] / g, tilt_var, var_ba_ned[1])
        c_ned[1, 0] = _capped(var_ba_ned[0] / g, tilt_var, var_ba_ned[0])
        P[PHI, BA] = c_ned @ C_bn.T
        P[BG, PHI] = P[PHI, BG].T
        P[BA, PHI] = P[PHI, BA].T
    return InitialState(P, bg, ba)


def _capped(c: float, var_a: float, var_b: float) -> float:
    lim = 0.95 * np.sqrt(var_a * var_b)
    return float(np.clip(c, -lim, lim))
