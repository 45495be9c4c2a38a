"""Attitude conventions: 3-2-1 Euler angles, direction cosine matrices, attitude error.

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


def dcm_bn_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """[T]^{BN} of the paper's eq. (5): NED -> body FRD."""
    cf, sf = np.cos(roll_rad), np.sin(roll_rad)
    ct, st = np.cos(pitch_rad), np.sin(pitch_rad)
    cp, sp = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [
            [cp * ct, sp * ct, -st],
            [cp * st * sf - sp * cf, sp * st * sf + cp * cf, ct * sf],
            [cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf],
        ]
    )


def euler_from_dcm_bn(C_bn: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad from [T]^{BN}; yaw in [0, 2 pi)."""
    pitch = -np.arcsin(np.clip(C_bn[0, 2], -1.0, 1.0))
    roll = np.arctan2(C_bn[1, 2], C_bn[2, 2])
    yaw = np.arctan2(C_bn[0, 1], C_bn[0, 0]) % (2.0 * np.pi)
    return float(roll), float(pitch), float(yaw)


# exp/log are written here rather than taken from scipy.spatial.transform: importing
# that module costs 0.4-0.7 s, a third of the 2 s budget of `gyroservice align`.
# tests/test_static_alignment.py checks both against scipy.


def exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (rad)."""
    return rodrigues(np.asarray(rotvec, dtype=float))


def rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector by Rodrigues' formula (no scipy object
    overhead; used in per-step filter loops)."""
    th2 = float(rotvec @ rotvec)
    K = skew(rotvec)
    if th2 < 1e-12:  # series to 4th order: exact in float64 for these angles
        return np.eye(3) + K * (1 - th2 / 6) + K @ K * (0.5 - th2 / 24)
    th = np.sqrt(th2)
    return np.eye(3) + K * (np.sin(th) / th) + K @ K * ((1 - np.cos(th)) / th2)


def log_so3(C: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix, via the quaternion (Shepperd's
    method: well conditioned for every angle up to pi)."""
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    k = int(np.argmax([tr, C[0, 0], C[1, 1], C[2, 2]]))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + tr)
        v = np.array([C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]]) / (4 * w)
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        vi = 0.5 * np.sqrt(max(1.0 + C[i, i] - C[j, j] - C[m, m], 0.0))
        w = (C[m, j] - C[j, m]) / (4 * vi)
        v = np.zeros(3)
        v[i] = vi
        v[j] = (C[j, i] + C[i, j]) / (4 * vi)
        v[m] = (C[m, i] + C[i, m]) / (4 * vi)
    if w < 0:
        w, v = -w, -v
    n = float(np.linalg.norm(v))
    if n < 1e-15:
        return 2.0 * v  # small angle: sin(a/2) ~ a/2
    return v * (2.0 * np.arctan2(n, w) / n)


def attitude_error_ned(C_bn_est: np.ndarray, C_bn_true: np.ndarray) -> np.ndarray:
    """Rotation vector in NED (rad) with C_nb_est = Exp(phi) C_nb_true."""
    return log_so3(C_bn_est.T @ C_bn_true)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors. np.cross costs ~100 us a call in argument handling; the
    aligners call it in per-step loops and in Jacobians, so it is spelled out here."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def orthonormalize(C: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix in the Frobenius norm (polar decomposition)."""
    u, _, vt = np.linalg.svd(C)
    R = u @ vt
    if np.linalg.det(R) < 0:  # reflection: flip the weakest axis
        u[:, -1] *= -1
        R = u @ vt
    return R
