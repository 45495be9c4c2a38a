"""The inertial-frame model of a swaying-base alignment (docs/design/alignment.md, "Swaying base").

Frames: n0 is the NED frame at the start, frozen in inertial space; b0 the body frame
at the start, frozen likewise. n(t) turns away from n0 with the Earth,
C_n^n0(t) = Exp(w_ie_n t). With u the Earth-relative velocity resolved in n0,

    du/dt = C_b0^n0 C_b^b0 f_b - w_ie x u + C_n^n0 g_n,

so, integrated once and twice from the start (u(0) = u0, position p(0) = 0):

    u(t) - u0        = C_b0^n0 alpha(t) + G1(t) - int w_ie x u
    p(t) - u0 t      = C_b0^n0 A(t)     + G2(t) - (its integral)

alpha and A are the velocity and position integrals of the specific force in b0 (from
the data, :mod:`gyroservice.strapdown`); G1, G2 those of gravity in n0 (here, closed
form). A moored hull's p(t) is a bounded oscillation plus an unknown offset, u0 is
unknown: the coarse solve fits C_b0^n0 with both removed (:class:`WahbaSums`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..earth import OMEGA_IE_RAD_S, Site
from ..quat import LEVI_CIVITA, exp_so3


class GravityIntegrals:
    """G1(t) = int_0^t C_n^n0 g_n ds and G2(t) = int_0^t G1 (n0, m/s and m), closed form:
    with u = w_ie / |w_ie| and theta = W t, C_n^n0 g = g cos(theta) + sin(theta) u x g
    + (1 - cos(theta)) u (u . g)."""

    def __init__(self, site: Site) -> None:
        self.g_n = np.array([0.0, 0.0, site.gravity_mps2])
        w = site.earth_rate_ned_rad_s
        self.u = w / np.linalg.norm(w)
        self.uxg = np.cross(self.u, self.g_n)
        self.uug = self.u * float(self.u @ self.g_n)

    def __call__(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        W = OMEGA_IE_RAD_S
        th = W * t
        one_m_cos = 2.0 * np.sin(0.5 * th) ** 2
        s_w = np.sin(th) / W
        g1 = np.outer(s_w, self.g_n) + np.outer(one_m_cos / W, self.uxg) + np.outer(t - s_w, self.uug)
        g2 = (
            np.outer(one_m_cos / W**2, self.g_n)
            + np.outer((t - s_w) / W, self.uxg)
            + np.outer(0.5 * t * t - one_m_cos / W**2, self.uug)
        )
        return g1, g2

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """G1(t), G2(t) (3,) at one time: the same arithmetic as ``__call__`` without its
        (n, 3) arrays (per epoch)."""
        W = OMEGA_IE_RAD_S
        th = W * float(t_s)
        one_m_cos = 2.0 * np.sin(0.5 * th) ** 2
        s_w = np.sin(th) / W
        g1 = s_w * self.g_n + one_m_cos / W * self.uxg + (t_s - s_w) * self.uug
        g2 = (
            one_m_cos / W**2 * self.g_n
            + (t_s - s_w) / W * self.uxg
            + (0.5 * t_s * t_s - one_m_cos / W**2) * self.uug
        )
        return g1, g2


def c_n0_n(site: Site, t_s: float) -> np.ndarray:
    """C_n^n0(t) = Exp(w_ie_n t): n(t) -> n0."""
    return exp_so3(site.earth_rate_ned_rad_s * float(t_s))


class WahbaSums:
    """Running sums for min over C (rotation), v0, c of sum_k |C a_k - b_k + v0 t_k + c|^2.

    For fixed C the nuisance (v0, c) is linear: it is projected out of both sequences,
    leaving Wahba's problem on the detrended vectors, max tr(C^T B) with
    B = sum b~ a~^T = S_ba - [S_b S_tb] G^-1 [S_a S_ta]^T, G the 2x2 Gram matrix of
    (1, t). Memory: a handful of 3-vectors and one 3x3 matrix."""

    def __init__(self) -> None:
        self.n = 0
        self.s_t = self.s_tt = 0.0
        self.s_a = np.zeros(3)
        self.s_b = np.zeros(3)
        self.s_ta = np.zeros(3)
        self.s_tb = np.zeros(3)
        self.s_ba = np.zeros((3, 3))
        self.s_aa = np.zeros((3, 3))
        self.s_bb = np.zeros((3, 3))

    def add(self, t: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """Add (m,) times and (m, 3) vectors a (b0) and b (n0)."""
        self.n += len(t)
        self.s_t += float(t.sum())
        self.s_tt += float(t @ t)
        self.s_a += a.sum(0)
        self.s_b += b.sum(0)
        self.s_ta += t @ a
        self.s_tb += t @ b
        self.s_ba += b.T @ a
        self.s_aa += a.T @ a
        self.s_bb += b.T @ b

    def add_one(self, t: float, a: np.ndarray, b: np.ndarray) -> None:
        """Add one time and its (3,) vectors (``add`` without the (m, 3) arrays)."""
        self.n += 1
        self.s_t += t
        self.s_tt += t * t
        self.s_a += a
        self.s_b += b
        self.s_ta += t * a
        self.s_tb += t * b
        self.s_ba += np.outer(b, a)
        self.s_aa += np.outer(a, a)
        self.s_bb += np.outer(b, b)

    def _projected(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        G = np.array([[self.n, self.s_t], [self.s_t, self.s_tt]])
        Gi = np.linalg.inv(G)
        Pa = np.vstack([self.s_a, self.s_ta])
        Pb = np.vstack([self.s_b, self.s_tb])
        B = self.s_ba - Pb.T @ Gi @ Pa
        aa = self.s_aa - Pa.T @ Gi @ Pa
        bb = self.s_bb - Pb.T @ Gi @ Pb
        return B, aa, bb

    def solve(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C_b0^n0, RMS residual per n0 axis in m: the hull's displacement about its
        mooring as far as the fit can tell it from its own errors, and the 3x3
        covariance of the attitude (small rotation in n0, rad^2) if the residuals
        were white: residual variance times the inverse of sum [a x]^T [a x] over the
        rotated, detrended a~)."""
        if self.n < 4:
            raise ValueError("need at least 4 epochs")
        B, aa, bb = self._projected()
        U, _S, Vt = np.linalg.svd(B)
        d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
        C = U @ np.diag([1.0, 1.0, d]) @ Vt
        # sum of (C a~ - b~)(C a~ - b~)^T, diagonal: per-axis residual energy
        res = np.maximum(np.diag(C @ aa @ C.T + bb - C @ B.T - B @ C.T), 0.0) / self.n
        # residual variance per axis (dof-corrected), then the weighted normal matrix
        # sum [a x]^T W [a x], written with the Levi-Civita symbol on the second moments
        var = np.maximum(res * self.n / max(self.n - 3, 1), 1e-30)
        var[:2] = var[:2].max()  # a heading error shows in both horizontal axes: the worse one counts
        info = np.einsum("i,imj,inl,mn->jl", 1.0 / var, LEVI_CIVITA, LEVI_CIVITA, C @ aa @ C.T)
        return C, np.sqrt(res), np.linalg.inv(info)


def swaying_base_bound_rad(
    gyro_arw_rad_sqrt_s: float, accel_vrw_mps_sqrt_s: float, site: Site, duration_s: float
) -> float:
    """Heading 1-sigma lower bound (rad) on a base whose attitude to the Earth is
    not known to be fixed, from white gyro and accelerometer noise only (no biases).

    Gravity's apparent rotation in the inertial frame is all the heading there is:
    the north component of the specific force resolved in n0 is
    z(t) = g psi_E + g W cos(L) psi_D t + g phi_E(t) + n_a(t), a line whose slope
    carries the heading, in the gyros' attitude random walk (intensity
    q = (g ARW)^2) and the accelerometers' white noise (intensity r = VRW^2). The
    Cramer-Rao bound of that slope with the intercept free is, exactly,
    var = q / (T - 2 tau tanh(T / (2 tau))), tau = sqrt(r / q) (docs/design/alignment.md,
    "The swaying-base bound"): ARW / (W cos L sqrt(T)) for T >> tau (the still-base
    bound), sqrt(12) VRW / (g W cos L T^1.5) for T << tau."""
    g = site.gravity_mps2
    w_h = OMEGA_IE_RAD_S * np.cos(site.latitude_rad)
    T = float(duration_s)
    q = (g * gyro_arw_rad_sqrt_s) ** 2
    r = accel_vrw_mps_sqrt_s**2
    if q == 0.0:
        return float(np.sqrt(12.0 * r / T**3) / (g * w_h))
    tau = np.sqrt(r / q)
    denom = T - 2.0 * tau * np.tanh(T / (2.0 * tau)) if tau > 0 else T
    if denom <= 1e-9 * T:  # T << tau: the series T^3 / (12 tau^2) avoids the cancellation
        denom = T**3 / (12.0 * tau**2)
    return float(np.sqrt(q / denom) / (g * w_h))


@lru_cache(maxsize=1)
def _ramp_gains() -> tuple[float, float]:
    """(kappa^2, lambda^2): the variance of the t^3 coefficient (window T = 1) of the double
    integral of an accelerometer bias drift, once the offset, rate and t^2 terms are fitted,
    per unit of a flicker (1/f) drift of Allan-deviation floor 1 (one-sided PSD 1 / (2 ln 2 f))
    and per unit intensity of a random walk (one-sided PSD 1 / (2 pi^2 f^2)). A drift
    b = e^(i w t) integrates twice to -e^(i w t) / w^2 plus terms the fit takes, so the
    coefficient's transfer is H(f) = sum_k w_k e^(i w t_k) / w^2 with w_k the t^3 row of the
    fit's pseudo-inverse. Scale: for a window T the flicker's variance is kappa^2 B^2 / T^2
    (scale-free), the random walk's lambda^2 q / T."""
    u = np.linspace(0.0, 1.0, 241)
    w3 = np.linalg.pinv(np.vander(u, 4, increasing=True))[3]
    f = np.logspace(-4.0, np.log10(50.0), 3000)
    h2 = np.abs(np.exp(2j * np.pi * np.outer(f, u)) @ w3) ** 2 / (2.0 * np.pi * f) ** 4
    kappa2 = float(np.trapezoid(h2 / (2.0 * np.log(2.0) * f), f))
    lambda2 = float(np.trapezoid(h2 / (2.0 * np.pi**2 * f**2), f))
    return kappa2, lambda2


def accel_flicker_heading_var_rad2(
    accel_bias_instability_mps2: float, accel_drift_mps2_sqrt_s: float, site: Site, duration_s: float
) -> float:
    """Heading variance (rad^2) that an accelerometer bias instability of Allan-deviation floor
    ``accel_bias_instability_mps2``, a flicker (1/f) drift as a datasheet's figure means it,
    adds over a window of ``duration_s`` beyond what a random-walk drift of intensity
    ``accel_drift_mps2_sqrt_s`` (the swaying-base filter's model of it) already carries;
    clipped at 0.

    A north accelerometer drift that ramps by r over the window moves the north position by
    r t^3 / 6, which is exactly what a heading error psi_D does through gravity's apparent
    rotation (g W cos(L) psi_D t^3 / 6): on a window of minutes the two cannot be told apart,
    so the heading takes the drift's t^3 content whole, 36 var(c3) / (g W cos L)^2
    (:func:`_ramp_gains`). A flicker's t^3 content falls as 1 / T, a random walk's as
    1 / sqrt(T): a walk matched at 120 s carries half the flicker's sigma at 120 s and
    nearly all of it at 300 s (10 ug at 45 deg: 0.32 / 0.17 deg at 120 s, 0.13 / 0.11 at 300 s)."""
    T = float(duration_s)
    if not T > 0.0 or accel_bias_instability_mps2 <= 0.0:
        return 0.0
    kappa2, lambda2 = _ramp_gains()
    var_c3 = kappa2 * accel_bias_instability_mps2**2 / T**2 - lambda2 * accel_drift_mps2_sqrt_s**2 / T
    w_h = max(OMEGA_IE_RAD_S * abs(np.cos(site.latitude_rad)), 1e-12)
    return float(max(var_c3, 0.0) * 36.0 / (site.gravity_mps2 * w_h) ** 2)
