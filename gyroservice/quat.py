"""Rotation kernels, each written once: cross product, skew matrices, quaternion product
and prefix product, rotation vector <-> quaternion <-> rotation matrix, exp and log on SO(3).

Quaternions are scalar first, (w, x, y, z), Hamilton product; the rotation matrix of q
takes the frame of q to the reference frame (C = C_frame^reference). Angles in rad.

Where a hot path needs a different arithmetic, the variant is named after what it is
for and says how its rounding differs:

- ``*_rows``: (n, 4) arrays through a 4 x 4 matrix product (fewer numpy calls per block,
  equal to the component form to rounding, not to the bit: the body-frame integrator);
- ``*_outer``: a rotation matrix from the quaternion's outer product and one matrix
  product (the navigation mechanisation);
- ``*_poly``: elementwise polynomials, so the result does not depend on how samples are
  split into calls (the attitude follower's bit-for-bit reproducibility);
- ``*_scalar``: on Python floats, for one quaternion at a time (numpy's per-call cost
  dominates there).

Written here rather than taken from scipy.spatial.transform: importing that module costs
0.4-0.7 s, a third of the 2 s budget of ``gyroservice align``, and it has no prefix
product; tests/test_quat.py checks every kernel against scipy. Core floor: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
QuatTuple = tuple[float, float, float, float]


# ---------------------------------------------------------------- vectors
def cross(a: Array, b: Array) -> Array:
    """a x b over the last axis (length 3), broadcast: component formulas (np.cross spends
    most of its time on argument handling for the small arrays of a block)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


#: (3, 3, 3): the Levi-Civita symbol eps[i, j, k], (a x b)_k = sum_ij eps[i, j, k] a_i b_j;
#: ``LEVI_CIVITA.reshape(9, 3)`` takes the cross product from an outer product:
#: (a b^T).ravel() @ LEVI_CIVITA.reshape(9, 3) = a x b
LEVI_CIVITA = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    LEVI_CIVITA[_i, _j, _k], LEVI_CIVITA[_j, _i, _k] = 1.0, -1.0


def skew(v: Array) -> Array:
    """(3, 3) cross-product matrix [v x] of a 3-vector: skew(v) @ u = v x u."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def skew_n(v: Array) -> Array:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors (the batched :func:`skew`)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def rotate(C: Array, v: Array) -> Array:
    """(n, 3): C[k] @ v[k] (einsum)."""
    return np.einsum("nij,nj->ni", C, v)


def rotate_matmul(C: Array, v: Array) -> Array:
    """(n, 3): C[k] @ v[k] as a stacked matrix product (the mechanisation's rounding)."""
    return (C @ v[:, :, None])[:, :, 0]


# ---------------------------------------------------------------- products
def quat_mul(p: Array, q: Array) -> Array:
    """Hamilton product p * q of (..., 4) quaternions (broadcast), component formulas."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def quat_mul_unit_scalar(p: tuple[float, ...], q: tuple[float, ...]) -> QuatTuple:
    """:func:`quat_mul` of two quaternions on Python floats, normalised (one product at a
    time: a chain of segments, a filter correction)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    r = (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )
    n = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3])
    return (r[0] / n, r[1] / n, r[2] / n, r[3] / n)


#: p * q = L(p) q with L(p) = p[_QL_INDEX] * _QL_SIGN (the left-multiplication matrix)
_QL_INDEX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_QL_SIGN = np.array(
    [[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, -1.0, 1.0], [1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 1.0]]
)


def quat_left(q: Array) -> Array:
    """(..., 4, 4) left-multiplication matrices L(q) of (..., 4) quaternions: q * p = L(q) p;
    the product of two such matrices is the matrix of the product."""
    return q[..., _QL_INDEX] * _QL_SIGN


def quat_mul_rows(p: Array, q: Array) -> Array:
    """:func:`quat_mul` for equal-shaped (n, 4) arrays as L(p) q: three numpy operations
    instead of ~30 (what a block's few dozen intervals cost). Equal to quat_mul to
    rounding, not to the bit (the matrix product's summation may depend on the shapes), so
    it is used only where no split-exactness is asked (the body-frame integrator)."""
    return (quat_left(p) @ q[..., None])[..., 0]


def quat_prefix_product(q: Array, mul: Callable[[Array, Array], Array] = quat_mul) -> Array:
    """Inclusive scan out[k] = q[0] * q[1] * ... * q[k] (Hillis-Steele, log2(n) passes) with
    the product ``mul``: :func:`quat_mul` or :func:`quat_mul_rows` on (n, 4) quaternions, or
    ``np.matmul`` on (n, 4, 4) :func:`quat_left` matrices (whose first columns are then the
    quaternions of the products)."""
    out = q.copy()
    s = 1
    n = len(out)
    while s < n:
        out[s:] = mul(out[:-s], out[s:])
        s *= 2
    return out


# ---------------------------------------------------------------- rotation vector -> quaternion
def quat_from_rotvec(phi: Array) -> Array:
    """(n, 4) unit quaternions of (n, 3) rotation vectors (rad); series below 1e-4 rad."""
    th2 = np.einsum("ij,ij->i", phi, phi)
    th = np.sqrt(th2)
    small = th2 < 1e-8
    half = np.where(small, 0.5 - th2 / 48.0, np.sin(0.5 * th) / np.where(small, 1.0, th))
    w = np.where(small, 1.0 - th2 / 8.0 + th2 * th2 / 384.0, np.cos(0.5 * th))
    return np.column_stack([w, phi * half[:, None]])


def quat_from_rotvec_scalar(px: float, py: float, pz: float) -> QuatTuple:
    """:func:`quat_from_rotvec` of one rotation vector on Python floats (same series)."""
    th2 = px * px + py * py + pz * pz
    if th2 < 1e-8:
        pw, half = 1.0 - th2 / 8.0 + th2 * th2 / 384.0, 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        pw, half = math.cos(0.5 * th), math.sin(0.5 * th) / th
    return (pw, px * half, py * half, pz * half)


#: Below this squared angle (rad^2) :func:`quat_from_rotvec_poly` is a polynomial (its next
#: term is below 1e-17).
POLY_TH2 = 0.0025


def quat_from_rotvec_poly(phi: Array) -> Array:
    """(k, 4) quaternions of (k, 3) rotation vectors (rad), elementwise: a polynomial below
    0.05 rad (:data:`POLY_TH2`), library sin/cos above, so that a row's result does not
    depend on the other rows (split-exact)."""
    th2 = phi[:, 0] * phi[:, 0] + phi[:, 1] * phi[:, 1] + phi[:, 2] * phi[:, 2]
    w = 1.0 - th2 * (1.0 / 8.0 - th2 * (1.0 / 384.0 - th2 / 46080.0))
    half = 0.5 - th2 * (1.0 / 48.0 - th2 * (1.0 / 3840.0 - th2 / 645120.0))
    big = th2 > POLY_TH2
    if big.any():  # fast turns only: library sin/cos
        th = np.sqrt(th2[big])
        w[big] = np.cos(0.5 * th)
        half[big] = np.sin(0.5 * th) / th
    return np.column_stack([w, phi * half[:, None]])


# ---------------------------------------------------------------- quaternion -> rotation matrix
def quat_to_dcm(q: Array) -> Array:
    """(n, 3, 3) rotation matrices C (frame of q -> reference) of (n, 4) unit quaternions,
    component formulas (elementwise: split-exact)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    C = np.empty((len(q), 3, 3))
    C[:, 0, 0], C[:, 0, 1], C[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    C[:, 1, 0], C[:, 1, 1], C[:, 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    C[:, 2, 0], C[:, 2, 1], C[:, 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return C


def quat_to_dcm_rows(q: Array) -> Array:
    """:func:`quat_to_dcm` as C = (w^2 - v.v) I + 2 v v^T + 2 w [v x] (fewer operations; equal
    to rounding, for the body-frame integrator as :func:`quat_mul_rows`)."""
    w, v = q[:, 0], q[:, 1:]
    C = 2.0 * v[:, :, None] * v[:, None, :]
    wv = 2.0 * w[:, None] * v
    d = w * w - np.einsum("ij,ij->i", v, v)
    for i in range(3):
        C[:, i, i] += d
    C[:, 0, 1] -= wv[:, 2]
    C[:, 1, 0] += wv[:, 2]
    C[:, 0, 2] += wv[:, 1]
    C[:, 2, 0] -= wv[:, 1]
    C[:, 1, 2] -= wv[:, 0]
    C[:, 2, 1] += wv[:, 0]
    return C


#: (16, 9) and (9,): the rotation matrix of a unit quaternion from its outer product,
#: C.ravel() = (q q^T).ravel() @ _DCM_QQ + _DCM_ONE (the terms of quat_to_dcm)
_DCM_QQ = np.zeros((16, 9))
for _row, _terms in enumerate(
    (
        ((2, 2, -2), (3, 3, -2)),
        ((1, 2, 2), (0, 3, -2)),
        ((1, 3, 2), (0, 2, 2)),
        ((1, 2, 2), (0, 3, 2)),
        ((1, 1, -2), (3, 3, -2)),
        ((2, 3, 2), (0, 1, -2)),
        ((1, 3, 2), (0, 2, -2)),
        ((2, 3, 2), (0, 1, 2)),
        ((1, 1, -2), (2, 2, -2)),
    )
):
    for _i, _j, _c in _terms:
        _DCM_QQ[4 * _i + _j, _row] = _c
_DCM_ONE = np.eye(3).ravel()


def quat_to_dcm_outer(q: Array) -> Array:
    """:func:`quat_to_dcm` from the outer product q q^T and one matrix product (the
    mechanisation's per-pass rotation matrices; equal to rounding)."""
    return ((q[:, :, None] * q[:, None, :]).reshape(-1, 16) @ _DCM_QQ + _DCM_ONE).reshape(-1, 3, 3)


def quat_to_dcm_scalar(w: float, x: float, y: float, z: float) -> list[list[float]]:
    """:func:`quat_to_dcm` of one unit quaternion on Python floats, as three rows (a filter
    correction: one matrix at a time, where numpy's per-call cost is most of the work)."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]


# ---------------------------------------------------------------- rotation matrix -> quaternion
def quat_from_dcm(C: Array) -> QuatTuple:
    """Unit quaternion (scalar first, w >= 0) of a rotation matrix, Shepperd's method (well
    conditioned for every angle up to pi), on Python floats."""
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = (float(x) for x in np.asarray(C, dtype=float).ravel())
    t = c00 + c11 + c22
    i = max(range(4), key=(t, c00, c11, c22).__getitem__)  # the first of the largest, as argmax
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * s, (c21 - c12) / s, (c02 - c20) / s, (c10 - c01) / s)
    elif i == 1:
        s = 2.0 * math.sqrt(max(1.0 + c00 - c11 - c22, 0.0))
        q = ((c21 - c12) / s, 0.25 * s, (c01 + c10) / s, (c02 + c20) / s)
    elif i == 2:
        s = 2.0 * math.sqrt(max(1.0 + c11 - c00 - c22, 0.0))
        q = ((c02 - c20) / s, (c01 + c10) / s, 0.25 * s, (c12 + c21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + c22 - c00 - c11, 0.0))
        q = ((c10 - c01) / s, (c02 + c20) / s, (c12 + c21) / s, 0.25 * s)
    if q[0] < 0:
        q = (-q[0], -q[1], -q[2], -q[3])
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotvec_from_quat(q: tuple[float, ...]) -> Array:
    """Rotation vector (rad, |angle| <= pi) of a unit quaternion with w >= 0."""
    w, x, y, z = q
    n = math.sqrt(x * x + y * y + z * z)
    v = np.array([x, y, z])
    if n < 1e-15:
        return 2.0 * v  # small angle: sin(a/2) ~ a/2
    return v * (2.0 * math.atan2(n, w) / n)


# ---------------------------------------------------------------- exp and log on SO(3)
def exp_so3(rotvec: Array) -> Array:
    """Rotation matrix of a rotation vector (rad), Rodrigues' formula (no scipy object
    overhead: used in per-step filter loops)."""
    rotvec = np.asarray(rotvec, dtype=float)
    th2 = float(rotvec @ rotvec)
    K = skew(rotvec)
    if th2 < 1e-12:  # series to 4th order: exact in float64 for these angles
        return np.eye(3) + K * (1 - th2 / 6) + K @ K * (0.5 - th2 / 24)
    th = np.sqrt(th2)
    return np.eye(3) + K * (np.sin(th) / th) + K @ K * ((1 - np.cos(th)) / th2)


def exp_so3_n(v: Array) -> Array:
    """(n, 3, 3) rotation matrices of (n, 3) rotation vectors (the batched :func:`exp_so3`)."""
    th2 = np.einsum("ij,ij->i", v, v)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    a = np.where(small, 1 - th2 / 6, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5 - th2 / 24, (1 - np.cos(th)) / np.where(small, 1.0, th2))
    K = skew_n(v)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def log_so3(C: Array) -> Array:
    """Rotation vector (rad) of a rotation matrix, through its quaternion
    (:func:`quat_from_dcm`)."""
    return rotvec_from_quat(quat_from_dcm(C))
