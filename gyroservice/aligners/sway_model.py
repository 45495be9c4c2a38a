"""The inertial-frame model of a swaying-base alignment (docs/alignment.md, "Swaying base").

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

import numpy as np

from ..earth import OMEGA_IE_RAD_S, Site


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
        g2 = (np.outer(one_m_cos / W**2, self.g_n) + np.outer((t - s_w) / W, self.uxg)
              + np.outer(0.5 * t * t - one_m_cos / W**2, self.uug))
        return g1, g2

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """G1(t), G2(t) (3,) at one time: the same arithmetic as ``__call__`` without its
        (n, 3) arrays (per epoch)."""
        W = OMEGA_IE_RAD_S
        th = W * float(t_s)
        one_m_cos = 2.0 * np.sin(0.5 * th) ** 2
        s_w = np.sin(th) / W
        g1 = s_w * self.g_n + one_m_cos / W * self.uxg + (t_s - s_w) * self.uug
        g2 = one_m_cos / W**2 * self.g_n + (t_s - s_w) / W * self.uxg + (0.5 * t_s * t_s - one_m_cos / W**2) * self.uug
        return g1, g2


def c_n0_n(site: Site, t_s: float) -> np.ndarray:
    """C_n^n0(t) = Exp(w_ie_n t): n(t) -> n0."""
    from ..attitude import exp_so3

    return exp_so3(site.earth_rate_ned_rad_s * float(t_s))


_LEVI_CIVITA = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA[_i, _j, _k], _LEVI_CIVITA[_i, _k, _j] = 1.0, -1.0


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
        U, S, Vt = np.linalg.svd(B)
        d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
        C = U @ np.diag([1.0, 1.0, d]) @ Vt
        # sum of (C a~ - b~)(C a~ - b~)^T, diagonal: per-axis residual energy
        res = np.maximum(np.diag(C @ aa @ C.T + bb - C @ B.T - B @ C.T), 0.0) / self.n
        # residual variance per axis (dof-corrected), then the weighted normal matrix
        # sum [a x]^T W [a x], written with the Levi-Civita symbol on the second moments
        var = np.maximum(res * self.n / max(self.n - 3, 1), 1e-30)
        var[:2] = var[:2].max()  # a heading error shows in both horizontal axes: the worse one counts
        info = np.einsum("i,imj,inl,mn->jl", 1.0 / var, _LEVI_CIVITA, _LEVI_CIVITA, C @ aa @ C.T)
        return C, np.sqrt(res), np.linalg.inv(info)


def swaying_base_bound_rad(gyro_arw_rad_sqrt_s: float, accel_vrw_mps_sqrt_s: float, site: Site,
                           duration_s: float) -> float:
    """Heading 1-sigma lower bound (rad) on a base whose attitude to the Earth is
    not known to be fixed, from white gyro and accelerometer noise only (no biases).

    Gravity's apparent rotation in the inertial frame is all the heading there is:
    the north component of the specific force resolved in n0 is
    z(t) = g psi_E + g W cos(L) psi_D t + g phi_E(t) + n_a(t), a line whose slope
    carries the heading, in the gyros' attitude random walk (intensity
    q = (g ARW)^2) and the accelerometers' white noise (intensity r = VRW^2). The
    Cramer-Rao bound of that slope with the intercept free is, exactly,
    var = q / (T - 2 tau tanh(T / (2 tau))), tau = sqrt(r / q) (docs/alignment.md,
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
