"""Analytic (coarse) alignment from the mean gyro and accelerometer outputs.

Two formulations:

- ``triad``  (method ``coarse``): gravity-primary TRIAD. Down is the measured
  specific force reversed; east is down x rate; north completes the triad. The
  result is orthogonal by construction and uses no Earth model at all.
- ``direct`` (method ``coarse-direct``): the classical analytic solution
  C_bn = [f_b, w_b, f_b x w_b] [f_n, w_n, f_n x w_n]^-1 with the WGS84 gravity
  and Earth rate, non-orthogonal when the data carry errors, then projected onto
  the nearest rotation (polar decomposition).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..attitude import attitude_error_ned, orthonormalize
from ..earth import G0_MPS2, OMEGA_IE_RAD_S, Site
from ..errors import AlignmentError
from ..quat import cross
from ..samples import ImuBlock
from .base import (
    Aligner,
    MeanAccumulator,
    MeanEstimate,
    Solution,
    bias_floor_variances,
    check_stationary_means,
)


def triad_bn(gyro_b_rad_s: np.ndarray, accel_b_mps2: np.ndarray) -> np.ndarray:
    """Gravity-primary TRIAD: C_bn from mean rate and specific force (body FRD)."""
    d = -accel_b_mps2 / np.linalg.norm(accel_b_mps2)
    e = cross(d, gyro_b_rad_s)
    ne = np.linalg.norm(e)
    if not ne > 0:
        raise AlignmentError("Earth rate has no horizontal component (pole, or no rate signal)")
    e = e / ne
    n = cross(e, d)
    return np.column_stack([n, e, d])


def direct_bn(gyro_b_rad_s: np.ndarray, accel_b_mps2: np.ndarray, site: Site) -> np.ndarray:
    """Classical [g, w, g x w] analytic alignment, orthonormalised by polar decomposition."""
    f_n = np.array([0.0, 0.0, -site.gravity_mps2])
    w_n = site.earth_rate_ned_rad_s
    v_b = np.column_stack([accel_b_mps2, gyro_b_rad_s, cross(accel_b_mps2, gyro_b_rad_s)])
    v_n = np.column_stack([f_n, w_n, cross(f_n, w_n)])
    return orthonormalize(v_b @ np.linalg.inv(v_n))


COARSE_FORMULATIONS: dict[str, Callable[[np.ndarray, np.ndarray, Site], np.ndarray]] = {
    "triad": lambda w, f, site: triad_bn(w, f),
    "direct": direct_bn,
}


def attitude_jacobian(
    fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
    w: np.ndarray,
    f: np.ndarray,
    C0: np.ndarray | None = None,
) -> np.ndarray:
    """d(attitude error in NED)/d[mean gyro (3), mean accel (3)], forward differences.

    Used to turn the measured noise of the means and the profile's bias floor into
    attitude sigmas for any attitude (pitch near 90 deg included) and any
    formulation, without a hand-derived error model per method. The steps are ~1e-5
    of the inputs, where every formulation is linear to ~1e-5 relative: forward
    differences cost 6 evaluations instead of 12 at no visible loss."""
    C0 = fn(w, f) if C0 is None else C0
    J = np.zeros((3, 6))
    steps = [1e-9] * 3 + [1e-5] * 3  # rad/s, m/s^2
    for i in range(6):
        dp = np.zeros(6)
        dp[i] = steps[i]
        J[:, i] = attitude_error_ned(fn(w + dp[:3], f + dp[3:]), C0) / steps[i]
    return J


#: The sigma's Jacobian is reused while the means stay within this fraction of the horizontal
#: Earth rate (gyro) and of gravity (accel) of where it was taken (see StaticAligner._jacobian).
JACOBIAN_REUSE_REL = 1e-3


class StaticAligner(Aligner):
    """An aligner whose answer is a function of the six mean outputs only."""

    def reset(self) -> None:
        self.acc = MeanAccumulator()
        self._jacobian_at: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.jacobian_evaluations = 0

    def _jacobian(self, w: np.ndarray, f: np.ndarray, C_bn: np.ndarray) -> np.ndarray:
        """``attitude_jacobian`` at (w, f), or the last one while (w, f) moved by less than
        JACOBIAN_REUSE_REL of the horizontal Earth rate and of gravity since it was taken.
        The attitude is smooth in the means: the Jacobian's entries scale as 1 / (Earth
        rate x cos L) and 1 / g, so they (and the sigma) move by about that fraction too,
        far below the sigma's own uncertainty. A refined solution (the daemon re-solves
        every 10 s of data) then costs one attitude evaluation instead of seven; the
        attitude itself is always computed afresh."""
        tol_w = JACOBIAN_REUSE_REL * OMEGA_IE_RAD_S * abs(np.cos(self.site.latitude_rad))
        tol_f = JACOBIAN_REUSE_REL * G0_MPS2
        c = self._jacobian_at
        if c is not None and np.max(np.abs(w - c[0])) < tol_w and np.max(np.abs(f - c[1])) < tol_f:
            return c[2]
        J = attitude_jacobian(self.attitude, w, f, C_bn)
        self.jacobian_evaluations += 1
        self._jacobian_at = (w.copy(), f.copy(), J)
        return J

    def update(self, block: ImuBlock) -> None:
        self.acc.add(block)

    @property
    def samples(self) -> int:
        return self.acc.n

    def attitude(self, w: np.ndarray, f: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def extras(self, w: np.ndarray, f: np.ndarray) -> dict[str, Any]:
        return {}

    def input_covariance(self, est: MeanEstimate | None = None) -> tuple[np.ndarray, str]:
        """6x6 covariance of the error of the mean outputs: the measured noise of the means
        (``MeanAccumulator.estimate``: batch means, drift) plus the profile floor."""
        est = self.acc.estimate() if est is None else est
        fw, ff = bias_floor_variances(self.profile, self.site)
        basis = (
            "measured noise: "
            + est.basis
            + (" + sensor-profile bias floor" if self.profile is not None else " only (no sensor profile)")
        )
        return est.cov + np.diag(np.concatenate([fw, ff])), basis

    def solution(self) -> Solution:
        check_stationary_means(self.acc, self.site)
        est = self.acc.estimate()
        w, f = est.gyro_rad_s.copy(), est.accel_mps2.copy()
        C_bn = self.attitude(w, f)
        ex = self.extras(w, f)  # before the Jacobian: methods may cache their work on (w, f)
        J = self._jacobian(w, f, C_bn)
        cov, basis = self.input_covariance(est)
        P = J @ cov @ J.T
        ex["consistency"] = consistency_check(C_bn, w, f, self.site, cov)
        return Solution(
            method=self.name,
            C_bn=C_bn,
            heading_sigma_deg=float(np.degrees(np.sqrt(P[2, 2]))),
            tilt_sigma_deg=float(np.degrees(np.sqrt(P[0, 0] + P[1, 1]))),
            gyro_bias_ned_dph=ex.pop("gyro_bias_ned_dph", [None, None, None]),
            accel_bias_ned_ug=ex.pop("accel_bias_ned_ug", [None, None, None]),
            samples=self.acc.n,
            duration_s=self.acc.duration_s,
            sigma_basis=basis,
            details={"attitude_covariance_rad2": P, "means": est.details, **ex},
        )


class CoarseAligner(StaticAligner):
    """Gravity-primary TRIAD on the mean outputs."""

    name = "coarse"

    def attitude(self, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        return triad_bn(w, f)


class CoarseDirectAligner(StaticAligner):
    """Classical analytic [g, w, g x w] alignment, orthonormalised."""

    name = "coarse-direct"

    def attitude(self, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        return direct_bn(w, f, self.site)


def consistency_check(
    C_bn: np.ndarray, w: np.ndarray, f: np.ndarray, site: Site, cov: np.ndarray
) -> dict[str, Any]:
    """Does the data agree with the site the user gave? The Earth rate's elevation in
    the aligned frame gives the latitude; the specific force magnitude gives gravity.
    A mismatch far beyond the sigmas means a wrong --lat/--height (or a moving base):
    the heading would then be silently wrong, so the CLI warns."""
    w_n = C_bn.T @ w
    lat_implied = float(np.arctan2(-w_n[2], w_n[0]))
    # sigma of the implied latitude from the rate covariance (isotropic part) over |w|
    sw = float(np.sqrt(np.trace(cov[:3, :3]) / 3.0))
    lat_sigma = sw / float(np.linalg.norm(w))
    sf = float(np.sqrt(np.trace(cov[3:, 3:]) / 3.0))
    g_meas, g_model = float(np.linalg.norm(f)), site.gravity_mps2
    lat_ok = abs(lat_implied - site.latitude_rad) <= 5 * lat_sigma + np.radians(0.5)
    g_ok = abs(g_meas - g_model) <= 5 * sf + 2e-3 * 9.80665  # 2 mg: beyond any sane bias, ~6 km of height
    return {
        "latitude_implied_deg": float(np.degrees(lat_implied)),
        "latitude_sigma_deg": float(np.degrees(lat_sigma)),
        "gravity_measured_mps2": g_meas,
        "gravity_model_mps2": g_model,
        "latitude_consistent": bool(lat_ok),
        "gravity_consistent": bool(g_ok),
    }
