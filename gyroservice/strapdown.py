"""Strapdown integration relative to the start body frame, vectorised per block.

From the increments of each sample (delta angle ``dth`` rad, delta velocity ``dv``
m/s, body FRD) it keeps, at every sample end t_k:

- ``q``: the attitude of the body relative to the start body frame b0 (frozen in
  inertial space), a unit quaternion (scalar first) for C_b^b0;
- ``vel_b0``: alpha(t) = int_0^t C_b^b0 f_b dt (m/s, in b0), the velocity integral;
- ``pos_b0``: A(t) = int_0^t alpha dt (m, in b0), the position integral.

Corrections (Savage, "Strapdown Analytics", ch. 7; two-sample forms using the
previous sample): the rotation vector of a sample is
``phi_k = dth_k + (1/12) dth_{k-1} x dth_k`` (coning), and its velocity increment in
the body frame at the interval's start is
``dv_k + 1/2 dth_k x dv_k + (1/12)(dth_{k-1} x dv_k + dv_{k-1} x dth_k)``
(rotation and sculling). The product of the per-sample quaternions is an inclusive
parallel-prefix scan (log2(n) vectorised quaternion products), so there is no Python
loop over samples even at 1 kHz. The cross-block state is the last quaternion, the
last increments and the two integrals: memory is O(1) in the number of samples.

Written by hand: scipy's Rotation has no prefix product, and no library carries the
coning/sculling terms.
"""

from __future__ import annotations

import numpy as np


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q of (..., 4) scalar-first quaternions."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], -1)


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions of (n, 3) rotation vectors (rad); series for small angles."""
    th2 = np.einsum("ij,ij->i", phi, phi)
    th = np.sqrt(th2)
    small = th2 < 1e-8
    half = np.where(small, 0.5 - th2 / 48.0, np.sin(0.5 * th) / np.where(small, 1.0, th))
    w = np.where(small, 1.0 - th2 / 8.0 + th2 * th2 / 384.0, np.cos(0.5 * th))
    return np.column_stack([w, phi * half[:, None]])


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices C (frame of q -> reference) of (n, 4) unit quaternions."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def quat_prefix_product(q: np.ndarray) -> np.ndarray:
    """Inclusive scan out[k] = q[0] * q[1] * ... * q[k] (Hillis-Steele, log2(n) passes)."""
    out = q.copy()
    s = 1
    n = len(out)
    while s < n:
        out[s:] = quat_mul(out[:-s], out[s:])
        s *= 2
    return out


def rotate(C: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n, 3): C[k] @ v[k]."""
    return np.einsum("nij,nj->ni", C, v)


class BodyFrameIntegrator:
    """Attitude, velocity integral and position integral in the start body frame b0."""

    def __init__(self) -> None:
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.prev_dth = np.zeros(3)
        self.prev_dv = np.zeros(3)
        self.vel_b0 = np.zeros(3)
        self.pos_b0 = np.zeros(3)
        self.samples = 0

    def integrate(self, dth: np.ndarray, dv: np.ndarray, dt_s: np.ndarray) -> dict[str, np.ndarray]:
        """Advance over (n, 3) increments with (n,) intervals; returns per-sample
        ``q`` (n, 4), ``C`` (n, 3, 3) = C_b^b0 at each sample's end, ``vel_b0``,
        ``pos_b0`` (n, 3) and ``dv_b0`` (n, 3), the velocity increment in b0."""
        n = len(dth)
        prev_th = np.vstack([self.prev_dth[None, :], dth[:-1]])
        prev_v = np.vstack([self.prev_dv[None, :], dv[:-1]])
        if self.samples == 0:  # no sample before the first: no correction terms from it
            prev_th[0] = 0.0
            prev_v[0] = 0.0
        phi = dth + np.cross(prev_th, dth) / 12.0
        dv_b = dv + 0.5 * np.cross(dth, dv) + (np.cross(prev_th, dv) + np.cross(prev_v, dth)) / 12.0
        q_steps = quat_prefix_product(quat_from_rotvec(phi))
        q = quat_mul(np.broadcast_to(self.q, (n, 4)), q_steps)
        q /= np.linalg.norm(q, axis=1)[:, None]
        C = quat_to_dcm(q)
        C_start = np.concatenate([quat_to_dcm(self.q[None, :]), C[:-1]])
        dv_b0 = rotate(C_start, dv_b)
        vel = self.vel_b0 + np.cumsum(dv_b0, axis=0)
        vel_start = np.vstack([self.vel_b0[None, :], vel[:-1]])
        pos = self.pos_b0 + np.cumsum((vel_start + 0.5 * dv_b0) * dt_s[:, None], axis=0)
        self.q = q[-1].copy()
        self.prev_dth = dth[-1].copy()
        self.prev_dv = dv[-1].copy()
        self.vel_b0 = vel[-1].copy()
        self.pos_b0 = pos[-1].copy()
        self.samples += n
        return {"q": q, "C": C, "vel_b0": vel, "pos_b0": pos, "dv_b0": dv_b0}
