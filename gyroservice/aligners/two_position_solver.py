"""Two-position alignment, the estimator: from the means of two stationary positions and
the rotation the gyros integrated through the turn between them, the attitude of the
second position, all gyro and accelerometer biases and their covariance (model and
derivation in :mod:`gyroservice.aligners.two_position` and docs/design/two-position.md).

:class:`_Turn` integrates the turn, :class:`_Position` freezes one position's means;
:func:`solve_two_position` is Gauss-Newton from TRIAD on position 2, weighted by the
measured noise of each position's means (plus the profile's terms that change between
the positions); the posterior covariance gives the sigmas, and what lies in the null
space of the whitened Jacobian is reported as None.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..attitude import euler_from_dcm_bn
from ..quat import exp_so3, exp_so3_n, log_so3
from ..constants import MPS2_PER_UG, RAD_PER_ARCSEC, RAD_S_PER_DPH
from ..earth import Site
from ..errors import AlignmentError
from .base import MeanAccumulator, Solution
from .coarse import triad_bn

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile

ARCSEC = RAD_PER_ARCSEC


class _Turn:
    """Running rotation R (body now -> body at the start), S = sum R_i dt, time T."""

    def __init__(self) -> None:
        self.R = np.eye(3)
        self.S = np.zeros((3, 3))
        self.T = 0.0
        self.n = 0
        self.invalid = 0
        self.last_rate = None

    def add(self, gyro: np.ndarray, dt: np.ndarray, valid: np.ndarray) -> None:
        if len(dt) == 0:
            return
        g = gyro.copy()
        if not valid.all():  # hold the last valid rate over an invalid sample
            self.invalid += int((~valid).sum())
            for i in np.flatnonzero(~valid):
                g[i] = g[i - 1] if i > 0 else (self.last_rate if self.last_rate is not None else np.zeros(3))
        E = exp_so3_n(g * dt[:, None])
        R, S = self.R, self.S
        for k in range(len(dt)):
            R = R @ E[k]
            S = S + R * dt[k]
        self.R, self.S = R, S
        self.T += float(dt.sum())
        self.n += len(dt)
        self.last_rate = g[-1]

    def then(self, other: "_Turn") -> "_Turn":
        """This rotation followed by ``other`` (in place)."""
        self.S = self.S + self.R @ other.S
        self.R = self.R @ other.R
        self.T += other.T
        self.n += other.n
        self.invalid += other.invalid
        return self

    def add_static(self, mean_rate: np.ndarray, T: float) -> None:
        """A short stationary stretch, integrated from its mean rate (exact for a constant rate)."""
        E = exp_so3(mean_rate * T)
        self.S = self.S + self.R * T  # first order: the stretch is a tiny rotation
        self.R = self.R @ E
        self.T += T


class _Position:
    """Frozen record of one stationary position."""

    def __init__(self, acc: MeanAccumulator, t_before: float | None = None) -> None:
        self.acc = acc
        # time span from the last sample before the position to its last sample
        self.span_s = (acc.t_last - t_before) if (t_before is not None and acc.t_last is not None) else acc.duration_s
        self.n = acc.n
        est = acc.estimate()  # robust means; their variance as n x (variance of the mean)
        self.w = est.gyro_rad_s.copy()
        self.f = est.accel_mps2.copy()
        self.var_w = est.var_gyro * self.n
        self.var_f = est.var_accel * self.n
        self.means = est.details
        self.duration_s = acc.duration_s

# ---------------------------------------------------------------- the solver
def _model(p: np.ndarray, C0: np.ndarray, R: np.ndarray, M_b: np.ndarray, E_T: np.ndarray, w_ie: np.ndarray,
           f_n: np.ndarray) -> np.ndarray:
    C_nb2 = exp_so3(p[0:3]) @ C0
    bg, ba = p[3:6], p[6:9]
    R_true = R @ exp_so3(p[9:12] - M_b @ bg)
    C_nb1 = E_T @ C_nb2 @ R_true.T
    return np.concatenate([C_nb1.T @ w_ie + bg, C_nb1.T @ f_n + ba, C_nb2.T @ w_ie + bg, C_nb2.T @ f_n + ba])


_STEPS = np.array([1e-6] * 3 + [1e-9] * 3 + [1e-6] * 3 + [1e-6] * 3)


def _jacobian(p: np.ndarray, args: tuple[np.ndarray, ...]) -> np.ndarray:
    J = np.zeros((12, 12))
    for i in range(12):
        d = np.zeros(12)
        d[i] = _STEPS[i]
        J[:, i] = (_model(p + d, *args) - _model(p - d, *args)) / (2 * _STEPS[i])
    return J


def _posterior(A: np.ndarray, rel_tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Covariance (pseudo-inverse) of the whitened LS and the null-space basis (in parameter units)."""
    D = np.linalg.norm(A, axis=0)
    D[D == 0] = 1.0
    U, s, Vt = np.linalg.svd(A / D, full_matrices=False)
    keep = s > rel_tol * s[0]
    Vk = Vt[keep] / s[keep][:, None]
    P = (Vk.T @ Vk) / np.outer(D, D)
    return P, Vt[~keep], D  # null rows are in the scaled parameters p_s = D p


def _observable(c: np.ndarray, null: np.ndarray, D: np.ndarray) -> bool:
    if len(null) == 0:
        return True
    cs = c / D
    return float(np.linalg.norm(null @ cs)) <= 1e-6 * float(np.linalg.norm(cs))


def _weights(p1: _Position, p2: _Position, turn: _Turn, turn_deg: float,
             profile: SensorProfile | None) -> tuple[np.ndarray, float, str]:
    """1-sigma of the 12 means (rad/s, m/s^2), of the turn link (rad), and what they include:
    the measured noise of the means plus what changes between the positions."""
    var_w = [p1.var_w / p1.n, p2.var_w / p2.n]
    var_f = [p1.var_f / p1.n, p2.var_f / p2.n]
    basis = "measured noise of both windows + turn integration"
    sf_g2 = 0.0
    if profile is not None:
        bi_g = float(profile.gyro_bias_instability_rad_s)
        bi_a = float(profile.accel_bias_instability_mps2)
        sf_g = (profile.gyro_scale_factor_sigma_ppm or 0.0) * 1e-6
        mis_g = (profile.gyro_misalignment_sigma_arcsec or 0.0) * ARCSEC
        sf_a = (profile.accel_scale_factor_sigma_ppm or 0.0) * 1e-6
        mis_a = (profile.accel_misalignment_sigma_arcsec or 0.0) * ARCSEC
        sf_g2 = sf_g**2 + mis_g**2
        # the body-fixed error matrix M acts on the true rate / force, which differ between
        # the positions by (w1 - w2) / (f1 - f2): that part is not a constant bias
        dw2 = float(np.sum((p1.w - p2.w) ** 2)) / 2
        df2 = float(np.sum((p1.f - p2.f) ** 2)) / 2
        for k in range(2):
            var_w[k] = var_w[k] + bi_g**2 + sf_g2 * dw2
            var_f[k] = var_f[k] + bi_a**2 + (sf_a**2 + mis_a**2) * df2
        basis += " + sensor-profile bias instability, scale factor and misalignment"
    else:
        basis += " (no sensor profile: bias instability not included)"
    sig = np.sqrt(np.concatenate([var_w[0], var_f[0], var_w[1], var_f[1]]))
    sig = np.maximum(sig, 1e-15)
    # link prior: ARW over the turn (from the measured per-sample noise), scale factor and misalignment x angle
    dt = turn.T / max(turn.n, 1)
    arw2 = float(np.mean(np.concatenate([p1.var_w, p2.var_w]))) * dt  # (rad/s)^2 * s = rad^2/s
    th = np.radians(turn_deg)
    var_delta = arw2 * turn.T + sf_g2 * th**2 + (1e-9) ** 2
    sig_delta = np.sqrt(var_delta)
    return sig, float(sig_delta), basis


def _gauss_newton(z: np.ndarray, sig: np.ndarray, sig_delta: float, C0: np.ndarray, R: np.ndarray, M_b: np.ndarray,
                  E_T: np.ndarray, w_ie: np.ndarray, f_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Gauss-Newton from ``C0``: the attitude of position 2 (NED from body) and the
    parameter vector (its attitude part folded into the attitude, so zero)."""
    p = np.zeros(12)
    Cc = C0
    for _ in range(6):
        args = (Cc, R, M_b, E_T, w_ie, f_n)
        r = (z - _model(p, *args)) / sig
        J = _jacobian(p, args) / sig[:, None]
        A = np.vstack([J, np.eye(12)[9:12] / sig_delta])
        b = np.concatenate([r, -p[9:12] / sig_delta])
        D = np.linalg.norm(A, axis=0)
        D[D == 0] = 1.0
        step = np.linalg.lstsq(A / D, b, rcond=1e-12)[0] / D
        # fold the attitude step into the reference, keep the others additive
        Cc = exp_so3(p[0:3] + step[0:3]) @ Cc
        p = p + step
        p[0:3] = 0.0
        if np.linalg.norm(step[0:3]) < 1e-10:
            break
    return Cc, p


def _geometry_penalty(p: np.ndarray, Cc: np.ndarray, R: np.ndarray, M_b: np.ndarray, E_T: np.ndarray, w_ie: np.ndarray,
                      f_n: np.ndarray, turn_T: float, sig: np.ndarray, sig_delta: float,
                      Pphi: np.ndarray) -> tuple[float, np.ndarray]:
    """Heading sigma over that of the ideal case with the same noise (the same first
    position, then 180 deg about the local vertical), and C_nb1 of the solution."""
    C_nb1 = E_T @ Cc @ (R @ exp_so3(p[9:12] - M_b @ p[3:6])).T
    C_nb2_ideal = exp_so3(np.array([0.0, 0.0, np.pi])) @ C_nb1
    R180 = C_nb1.T @ E_T @ C_nb2_ideal
    args180 = (C_nb2_ideal, R180, R180.T @ (R180 * turn_T), E_T, w_ie, f_n)
    A180 = np.vstack([_jacobian(p, args180) / sig[:, None], np.eye(12)[9:12] / sig_delta])
    P180, _, _ = _posterior(A180)
    penalty = float(np.sqrt(Pphi[2, 2] / P180[2, 2]))
    return penalty, C_nb1


def solve_two_position(site: Site, p1: _Position, p2: _Position, turn: _Turn, profile: SensorProfile | None = None,
                       min_turn_deg: float = 20.0, method: str = "two-position") -> Solution:
    """Attitude of position 2, biases and their covariance from the two positions and the turn."""
    R = turn.R
    w_ie = site.earth_rate_ned_rad_s
    f_n = np.array([0.0, 0.0, -site.gravity_mps2])
    C0 = triad_bn(p2.w, p2.f).T  # body -> NED, start of the iteration
    C_nb1_0 = exp_so3(w_ie * turn.T) @ C0 @ R.T
    # the turn relative to the Earth (R less the Earth's rotation over T): C_nb1^T C_nb2
    turn_vec = log_so3(C_nb1_0.T @ C0)
    turn_deg = float(np.degrees(np.linalg.norm(turn_vec)))
    axis_b1 = turn_vec / max(float(np.linalg.norm(turn_vec)), 1e-30)
    axis_ned = C_nb1_0 @ axis_b1
    axis_tilt_deg = float(np.degrees(np.arccos(min(1.0, abs(axis_ned[2])))))
    if turn_deg < min_turn_deg:
        raise AlignmentError(f"two-position: the turn between the positions is {turn_deg:.1f} deg; "
                             f"at least {min_turn_deg:.0f} deg is needed (180 deg is best): the east gyro bias "
                             "cannot be separated from the heading with a smaller turn")

    sig, sig_delta, basis = _weights(p1, p2, turn, turn_deg, profile)

    z = np.concatenate([p1.w, p1.f, p2.w, p2.f])
    E_T = exp_so3(w_ie * turn.T)
    M_b = R.T @ turn.S
    Cc, p = _gauss_newton(z, sig, sig_delta, C0, R, M_b, E_T, w_ie, f_n)
    args = (Cc, R, M_b, E_T, w_ie, f_n)
    r = (z - _model(p, *args)) / sig
    J = _jacobian(p, args) / sig[:, None]
    A = np.vstack([J, np.eye(12)[9:12] / sig_delta])
    P, null, D = _posterior(A)
    chi2 = float(r @ r + np.sum((p[9:12] / sig_delta) ** 2))

    e = np.eye(12)
    if not _observable(e[2], null, D):
        raise AlignmentError(f"two-position: heading unobservable with this turn (axis {axis_tilt_deg:.0f} deg from the vertical)")
    C_nb2 = Cc
    C_bn2 = C_nb2.T
    gb, ab = [], []
    for j in range(3):
        cg = np.zeros(12)
        cg[3:6] = C_nb2[j]
        ca = np.zeros(12)
        ca[6:9] = C_nb2[j]
        gb.append(float(C_nb2[j] @ p[3:6] / RAD_S_PER_DPH) if _observable(cg, null, D) else None)
        ab.append(float(C_nb2[j] @ p[6:9] / MPS2_PER_UG) if _observable(ca, null, D) else None)
    Pphi = P[0:3, 0:3]
    # NED bias covariance of the final position
    Pg = C_nb2 @ P[3:6, 3:6] @ C_nb2.T / RAD_S_PER_DPH**2
    Pa = C_nb2 @ P[6:9, 6:9] @ C_nb2.T / MPS2_PER_UG**2

    penalty, C_nb1 = _geometry_penalty(p, Cc, R, M_b, E_T, w_ie, f_n, turn.T, sig, sig_delta, Pphi)
    _, _, yaw1 = euler_from_dcm_bn(C_nb1.T)
    return Solution(
        method=method,
        C_bn=C_bn2,
        heading_sigma_deg=float(np.degrees(np.sqrt(Pphi[2, 2]))),
        tilt_sigma_deg=float(np.degrees(np.sqrt(Pphi[0, 0] + Pphi[1, 1]))),
        gyro_bias_ned_dph=gb,
        accel_bias_ned_ug=ab,
        samples=p1.n + p2.n,
        duration_s=p1.duration_s + turn.T + p2.duration_s,
        sigma_basis=basis,
        details={
            "attitude_covariance_rad2": Pphi,
            "gyro_bias_ned_sigma_dph": np.sqrt(np.diag(Pg)),
            "accel_bias_ned_sigma_ug": np.sqrt(np.diag(Pa)),
            "turn_deg": turn_deg,
            "turn_s": turn.T,
            "turn_axis_from_vertical_deg": axis_tilt_deg,
            "geometry_penalty": penalty,
            "geometry_penalty_formula": float(1.0 / abs(np.sin(np.radians(turn_deg) / 2))),
            "first_window_s": p1.duration_s,
            "second_window_s": p2.duration_s,
            "means": {"first": p1.means, "second": p2.means},
            "first_position_heading_deg": float(np.degrees(yaw1)),
            "turn_link_sigma_rad": float(sig_delta),
            "residual_chi2": chi2,
            "residual_dof": 3,
            "solution_for": "final position (second window)",
        },
    )
