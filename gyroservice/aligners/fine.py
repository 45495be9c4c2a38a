"""Fine alignment: the optimal static estimator of attitude and sensor errors, in the
information form of a Kalman filter with constant states, in the observable basis.

On a fixed base the gyro measures the Earth rate and the accelerometers gravity, both in
the body frame. Resolved with an attitude estimate whose error is the rotation vector
phi (NED), the mean outputs leave the residuals

    r_g = C_nb w - w_ie = phi x w_ie + eps + n_g
    r_f = C_nb f - f_n  = phi x f_n  + nab + n_a       (f_n = [0, 0, -g])

with N-frame sensor errors eps (gyro, rad/s) and nab (accelerometer, m/s^2). Three
combinations can never be observed from one position: eps_E, nab_N, nab_E. The filter
therefore runs on the *apparent* errors (Britting's classical change of variables):

    phi'_N = phi_N + nab_E/g      phi'_E = phi_E - nab_N/g
    phi'_D = phi_D + (eps_E + w_d nab_E/g)/w_n
    eps'_N = eps_N + w_d nab_N/g  eps'_D = eps_D - w_n nab_N/g

in which the six residuals see six apparent states exactly (``H_OBSERVABLE``); eps_E,
nab_N and nab_E keep their prior, and mapping back to the true attitude error

    phi_D = phi'_D - eps_E/(W cos L) - w_d nab_E/(g W cos L)

gives the honest sigma (bias floor included). State x = [phi' (3, rad), eps'_N, eps_E,
eps'_D (rad/s), nab_N, nab_E, nab_D (m/s^2)], 9 states.

Why constant states, and why not the zero-velocity INS filter this method used to be:
an INS error-state filter drives its attitude with the gyro and sees heading only
through the tilt its integration builds up against the accelerometer level. That throws
away the gyro's direct measurement of the Earth rate in the body frame, and it measured
1.5-3.5x the noise bound ARW/(W cos L sqrt T) for FOG-class gyros with MEMS-class
accelerometers (docs/reports/fine-bound.md). With constant sensor errors and white noise the
means of the outputs are sufficient statistics: a Kalman filter with constant states
updated on every sample ends exactly where one information update with the means ends,
so that is what is computed (memory O(1), cost independent of the window). The bias
instability enters as a constant floor in the bias priors over the window (what one
position cannot tell from a turn-on bias), exactly as for the analytic methods; a random
walk model would make the filter forget its early data and pay in noise without making
the unobservable drift any more visible.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..quat import exp_so3
from ..constants import MPS2_PER_UG, RAD_S_PER_DPH
from ..earth import Site
from ..samples import ImuBlock
from .base import (
    Aligner,
    AlignerOptions,
    MeanAccumulator,
    MeanEstimate,
    Solution,
    bias_floor_variances,
    check_stationary_means,
)
from .coarse import consistency_check, triad_bn

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile

# Prior on the observable bias states when no sensor profile is given (wide).
DEFAULT_GYRO_BIAS_SIGMA_RAD_S = 1.0 * RAD_S_PER_DPH
DEFAULT_ACCEL_BIAS_SIGMA_MPS2 = 1000.0 * MPS2_PER_UG

# Floors of the variance of the means, so noise-free (simulated) data stays solvable;
# far below any real sensor (1e-15 rad/s = 2e-10 deg/h, 1e-12 m/s^2 = 1e-7 ug).
MIN_GYRO_MEAN_VAR = 1e-15**2
MIN_ACCEL_MEAN_VAR = 1e-12**2

#: Indices of the observable apparent states in x (phi'_N, phi'_E, phi'_D, eps'_N, eps'_D, nab_D)
#: and of the unobservable ones (eps_E, nab_N, nab_E), which keep their prior.
OBSERVABLE = [0, 1, 2, 3, 5, 8]
UNOBSERVABLE = [4, 6, 7]


def observable_measurement_matrix(w_ie_ned: np.ndarray, g_mps2: float) -> np.ndarray:
    """d[r_g (3), r_f (3)] / d[phi'_N, phi'_E, phi'_D, eps'_N, eps'_D, nab_D]: square and
    invertible anywhere off the poles (module docstring)."""
    wn, wd = float(w_ie_ned[0]), float(w_ie_ned[2])
    g = float(g_mps2)
    return np.array([
        [0.0, wd, 0.0, 1.0, 0.0, 0.0],    # r_g,N = w_d phi'_E + eps'_N
        [-wd, 0.0, wn, 0.0, 0.0, 0.0],    # r_g,E = w_n phi'_D - w_d phi'_N
        [0.0, -wn, 0.0, 0.0, 1.0, 0.0],   # r_g,D = -w_n phi'_E + eps'_D
        [0.0, -g, 0.0, 0.0, 0.0, 0.0],    # r_f,N = -g phi'_E
        [g, 0.0, 0.0, 0.0, 0.0, 0.0],     # r_f,E = g phi'_N
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],   # r_f,D = nab_D
    ])


def apparent_to_true_attitude(w_ie_ned: np.ndarray, g_mps2: float) -> np.ndarray:
    """T (3x9): true attitude error phi = T @ x, rows N, E, D (the inverse of Britting's map)."""
    wn, wd = float(w_ie_ned[0]), float(w_ie_ned[2])
    g = float(g_mps2)
    T = np.zeros((3, 9))
    T[:, 0:3] = np.eye(3)
    T[0, 7] = -1.0 / g          # phi_N = phi'_N - nab_E/g
    T[1, 6] = 1.0 / g           # phi_E = phi'_E + nab_N/g
    T[2, 4] = -1.0 / wn         # phi_D = phi'_D - eps_E/w_n - w_d nab_E/(g w_n)
    T[2, 7] = -wd / (wn * g)
    return T


class FineAligner(Aligner):
    name = "fine"

    def __init__(self, site: Site, profile: SensorProfile | None = None, options: AlignerOptions | None = None) -> None:
        super().__init__(site, profile, options)
        self.w_ie = site.earth_rate_ned_rad_s
        self.g_mps2 = site.gravity_mps2
        self.H = observable_measurement_matrix(self.w_ie, self.g_mps2)
        self.T_true = apparent_to_true_attitude(self.w_ie, self.g_mps2)

    def reset(self) -> None:
        self.acc = MeanAccumulator()

    @property
    def samples(self) -> int:
        return self.acc.n

    def update(self, block: ImuBlock) -> None:
        self.acc.add(block)

    def _priors(self) -> tuple[np.ndarray, str]:
        """Prior variances of the 9 states (phi' uninformative: 0 here, handled as no information)."""
        if self.profile is not None:
            var_bg, var_ba = bias_floor_variances(self.profile, self.site)
            obs_g, obs_a = var_bg[0], var_ba[0]
            basis = "information filter: measured noise + sensor-profile bias priors"
        else:
            var_bg = var_ba = np.zeros(3)  # unobservable floor unknown: sigma is noise-only, as for coarse
            obs_g, obs_a = DEFAULT_GYRO_BIAS_SIGMA_RAD_S**2, DEFAULT_ACCEL_BIAS_SIGMA_MPS2**2
            basis = "information filter: measured noise only (no sensor profile)"
        prior = np.array([0.0, 0.0, 0.0, obs_g, var_bg[1], obs_g, var_ba[0], var_ba[1], obs_a])
        return prior, basis

    @staticmethod
    def _mean_noise_covariance(est: MeanEstimate, C_nb: np.ndarray) -> np.ndarray:
        """6x6 covariance of the residuals' noise in NED: the measured noise of the robust
        means (``MeanAccumulator.estimate``: batch means, drift), resolved with the attitude
        estimate, each axis floored at the numerical minimum."""
        cov = est.cov.copy()
        idx = np.arange(6)
        cov[idx, idx] = np.maximum(np.diag(cov), np.repeat([MIN_GYRO_MEAN_VAR, MIN_ACCEL_MEAN_VAR], 3))
        rot = np.zeros((6, 6))
        rot[0:3, 0:3] = rot[3:6, 3:6] = C_nb
        return rot @ cov @ rot.T

    def solution(self) -> Solution:
        acc = self.acc
        check_stationary_means(acc, self.site)
        est = acc.estimate()
        w, f = est.gyro_rad_s.copy(), est.accel_mps2.copy()
        # Linearise at TRIAD on the means: it zeroes r_f,N, r_f,E and r_g,E exactly, so the
        # information update below moves the attitude only by what the bias priors add
        # (second order in that shift is < 1e-12 rad for any sane prior).
        C_nb = triad_bn(w, f).T
        r = np.concatenate([C_nb @ w - self.w_ie, C_nb @ f - np.array([0.0, 0.0, -self.g_mps2])])
        R = self._mean_noise_covariance(est, C_nb)
        prior, basis = self._priors()
        basis = basis.replace("measured noise", "measured noise (" + est.basis + ")")
        info_prior = np.zeros(6)
        info_prior[3:] = 1.0 / np.maximum(prior[[3, 5, 8]], [MIN_GYRO_MEAN_VAR, MIN_GYRO_MEAN_VAR, MIN_ACCEL_MEAN_VAR])
        H = self.H
        Rinv_H = np.linalg.solve(R, H)
        Lam = H.T @ Rinv_H + np.diag(info_prior)
        P_obs = np.linalg.inv(Lam)
        P_obs = 0.5 * (P_obs + P_obs.T)
        x_obs = P_obs @ (Rinv_H.T @ r)
        P = np.zeros((9, 9))
        P[np.ix_(OBSERVABLE, OBSERVABLE)] = P_obs
        P[UNOBSERVABLE, UNOBSERVABLE] = prior[UNOBSERVABLE]
        # the unobservable errors are estimated as their prior mean (0): phi_true = phi'
        C_nb = exp_so3(-x_obs[0:3]) @ C_nb
        Pt = self.T_true @ P @ self.T_true.T
        eps_dph = x_obs[[3, 4]] / RAD_S_PER_DPH
        nab_d_ug = x_obs[5] / MPS2_PER_UG
        sig = np.sqrt(np.diag(P_obs))
        cov_in = est.cov  # mean-output covariance (body) for the site consistency check
        return Solution(
            method=self.name,
            C_bn=C_nb.T,
            heading_sigma_deg=float(np.degrees(np.sqrt(Pt[2, 2]))),
            tilt_sigma_deg=float(np.degrees(np.sqrt(Pt[0, 0] + Pt[1, 1]))),
            gyro_bias_ned_dph=[float(eps_dph[0]), None, float(eps_dph[1])],
            accel_bias_ned_ug=[None, None, float(nab_d_ug)],
            samples=acc.n,
            duration_s=acc.duration_s,
            sigma_basis=basis,
            details={"state": "solved", "states": 9,
                     "attitude_covariance_rad2": Pt,
                     "gyro_bias_sigma_ned_dph": [float(sig[3]) / RAD_S_PER_DPH, None, float(sig[4]) / RAD_S_PER_DPH],
                     "accel_bias_sigma_ned_ug": [None, None, float(sig[5]) / MPS2_PER_UG],
                     "means": est.details,
                     "consistency": consistency_check(C_nb.T, w, f, self.site, cov_in)},
        )
