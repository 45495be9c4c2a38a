"""A stationary-base strapdown INS free run, as the paper's differential calibration
needs it: NED mechanisation with Earth rate, transport rate and Coriolis, constant
inputs, fixed position (the run lasts a fraction of a second)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .earth import Site, radii_m
from .quat import exp_so3, skew


@dataclass
class FreeRun:
    """Result of a free run of duration ``t_s`` from zero velocity.

    ``v_ned_mps``: velocity at t; ``int_v_ned_m``: its time integral;
    ``eps_ned_rad``: the paper's attitude perturbation at t (rotation of the
    computed navigation frame relative to the initial one, = -phi); ``int_eps_ned_rad_s``
    its time integral.
    """

    t_s: float
    v_ned_mps: np.ndarray
    int_v_ned_m: np.ndarray
    eps_ned_rad: np.ndarray
    int_eps_ned_rad_s: np.ndarray
    C_bn_end: np.ndarray


def free_run(
    C_bn0: np.ndarray, gyro_b_rad_s: np.ndarray, accel_b_mps2: np.ndarray, site: Site, dt_s: float, steps: int
) -> FreeRun:
    """Integrate the INS for ``steps`` steps of ``dt_s`` with constant body inputs."""
    # Scalar arithmetic on Python floats below: for 3-vectors it is several times faster
    # than numpy's per-call overhead, and the daemon runs this 7 times per solution.
    wn, we, wd = (float(x) for x in site.earth_rate_ned_rad_s)
    g = site.gravity_mps2
    rm, rn = radii_m(site.latitude_rad)
    kn, ke, kd = (
        1.0 / (rm + site.height_m),
        1.0 / (rn + site.height_m),
        np.tan(site.latitude_rad) / (rn + site.height_m),
    )
    C_nb0 = C_bn0.T
    C_nb = C_nb0.copy()
    dC_body = exp_so3(gyro_b_rad_s * dt_s)
    dC_earth = exp_so3(-site.earth_rate_ned_rad_s * dt_s)
    eye = np.eye(3)
    v = [0.0, 0.0, 0.0]
    iv = [0.0, 0.0, 0.0]
    e = [0.0, 0.0, 0.0]
    ie = [0.0, 0.0, 0.0]
    h = 0.5 * dt_s
    for _ in range(steps):
        vn, ve, vd = v
        rho_n, rho_e, rho_d = ve * ke, -vn * kn, -ve * kd  # transport rate
        fn, fe, fd = (C_nb @ accel_b_mps2).tolist()
        cx, cy, cz = 2 * wn + rho_n, 2 * we + rho_e, 2 * wd + rho_d  # (2 w_ie + rho) x v
        a = (fn - (cy * vd - cz * ve), fe - (cz * vn - cx * vd), fd + g - (cx * ve - cy * vn))
        # transport rate: |rho dt| < 1e-12 rad over a sub-second run, so its first-order
        # rotation is exact in float64
        C_nb = (eye - skew(np.array([rho_n, rho_e, rho_d]) * dt_s)) @ dC_earth @ C_nb @ dC_body
        v_new = [v[i] + a[i] * dt_s for i in range(3)]
        # the paper's small angles (eq. 2): the run drifts by < 1e-6 rad, where the
        # skew part of the relative rotation is its rotation vector to ~1e-19 rad
        D = (C_nb @ C_nb0.T).tolist()
        e_new = [-0.5 * (D[2][1] - D[1][2]), -0.5 * (D[0][2] - D[2][0]), -0.5 * (D[1][0] - D[0][1])]
        for i in range(3):
            iv[i] += h * (v[i] + v_new[i])
            ie[i] += h * (e[i] + e_new[i])
        v, e = v_new, e_new
    return FreeRun(steps * dt_s, np.array(v), np.array(iv), np.array(e), np.array(ie), C_nb.T)
