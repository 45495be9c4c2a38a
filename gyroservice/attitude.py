"""Attitude conventions: 3-2-1 Euler angles, direction cosine matrices, attitude error
(the rotation kernels they use: :mod:`gyroservice.quat`).

- ``C_bn`` is the paper's [T]^{BN} (eq. 5): it takes NED coordinates to body (FRD)
  coordinates. ``C_nb = C_bn.T``.
- Euler angles are roll (phi), pitch (theta), yaw/heading (psi), rotation order
  z-y-x from NED to body: C_nb = Rz(psi) Ry(theta) Rx(phi).
- The attitude error is the small rotation vector ``phi_ned`` (rad) that carries the
  true body frame onto the estimated one, resolved in NED:
  ``C_nb_est = Exp(phi_ned) @ C_nb_true``. Its down component is the heading error
  about the local vertical, defined at any pitch (Euler differences are not: they
  blow up at +-90 deg pitch). The paper's eq. (1)-(4) perturbation vector is the
  rotation of the estimated navigation frame relative to the true one, which is
  ``-phi_ned`` to first order.
"""

from __future__ import annotations

import numpy as np

from .quat import log_so3


def dcm_bn_from_euler(
    roll_rad: float | np.ndarray, pitch_rad: float | np.ndarray, yaw_rad: float | np.ndarray
) -> np.ndarray:
    """[T]^{BN} of the paper's eq. (5): NED -> body FRD; (3, 3), or (..., 3, 3) for arrays
    of angles (elementwise: the same bits either way)."""
    cf, sf = np.cos(roll_rad), np.sin(roll_rad)
    ct, st = np.cos(pitch_rad), np.sin(pitch_rad)
    cp, sp = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.stack(
        [
            np.stack([cp * ct, sp * ct, -st], -1),
            np.stack([cp * st * sf - sp * cf, sp * st * sf + cp * cf, ct * sf], -1),
            np.stack([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf], -1),
        ],
        -2,
    )


def euler_from_dcm_bn(C_bn: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad from [T]^{BN}; yaw in [0, 2 pi)."""
    pitch = -np.arcsin(np.clip(C_bn[0, 2], -1.0, 1.0))
    roll = np.arctan2(C_bn[1, 2], C_bn[2, 2])
    yaw = np.arctan2(C_bn[0, 1], C_bn[0, 0]) % (2.0 * np.pi)
    return float(roll), float(pitch), float(yaw)


def attitude_error_ned(C_bn_est: np.ndarray, C_bn_true: np.ndarray) -> np.ndarray:
    """Rotation vector in NED (rad) with C_nb_est = Exp(phi) C_nb_true."""
    return log_so3(C_bn_est.T @ C_bn_true)


def orthonormalize(C: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix in the Frobenius norm (polar decomposition)."""
    u, _, vt = np.linalg.svd(C)
    R = u @ vt
    if np.linalg.det(R) < 0:  # reflection: flip the weakest axis
        u[:, -1] *= -1
        R = u @ vt
    return R
