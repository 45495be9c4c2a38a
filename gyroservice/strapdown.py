"""Strapdown integration relative to the start body frame b0, vectorised per block.

From the increments of each sample (delta angle ``dth`` rad, delta velocity ``dv``
m/s, body FRD) it keeps:

- ``q``: the attitude of the body relative to the start body frame b0 (frozen in
  inertial space), a unit quaternion (scalar first) for C_b^b0;
- ``vel_b0``: alpha(t) = int_0^t C_b^b0 f_b dt (m/s, in b0), the velocity integral;
- ``pos_b0``: A(t) = int_0^t alpha dt (m, in b0), the position integral.

Two rates (Savage, "Strapdown Analytics", ch. 7): at the IMU rate only vector sums are
taken (:func:`minor_sums`: the coning, rotation and sculling terms in two-sample form,
``phi = alpha + sum (1/2 alpha_{l-1} + 1/12 dth_{l-1}) x dth_l`` for the rotation and the
per-sample velocity increments rotated into the major interval's start frame); once per
major interval of ``minor_per_major`` samples (:data:`MAJOR_INTERVAL_S`) the quaternion,
its rotation matrix and the b0 integrals are updated. The product of the per-interval
quaternions is an inclusive parallel-prefix scan (log2(K) vectorised quaternion
products), so there is no Python loop over samples or intervals. The cross-block state
is the last quaternion, the last increments, the two integrals and the samples of an
unfinished interval: memory is O(1) in the number of samples. With one sample per major
interval it is the single-rate integration (per-sample quaternion updates).

Written by hand: no library carries the coning/sculling terms; the rotation kernels are
:mod:`gyroservice.quat`'s.
"""

from __future__ import annotations

import numpy as np

from .quat import (
    cross,
    quat_from_rotvec,
    quat_mul,
    quat_mul_rows,
    quat_prefix_product,
    quat_to_dcm_rows,
    rotate,
    skew_n,
)


def _shifted(x: np.ndarray, first: np.ndarray) -> np.ndarray:
    """(n, 3): the previous row of each row of ``x``, ``first`` before the first."""
    out = np.empty_like(x)
    out[0] = first
    out[1:] = x[:-1]
    return out


def minor_sums(
    dth: np.ndarray, dv: np.ndarray, dt_s: np.ndarray, prev_dth: np.ndarray, prev_dv: np.ndarray
) -> dict[str, np.ndarray]:
    """The minor-rate (IMU-rate) sums over K major intervals of m samples each.

    ``dth``, ``dv`` (K, m, 3) and ``dt_s`` (K, m) are the samples of consecutive
    intervals; ``prev_dth``, ``prev_dv`` (3,) the sample before the first (zeros at the
    start of the stream). With alpha_l, upsilon_l the increments summed from the
    interval's start to sample l (in the body frame at its start, b_s) and
    Delta_l the sample's own, per interval (Savage, "Strapdown Analytics", 7.1.1.1
    and 7.2.2.2, the two-sample forms):

    - ``phi`` = alpha_m + sum_l (1/2 alpha_{l-1} + 1/12 Delta alpha_{l-1}) x Delta alpha_l,
      the rotation vector of b_end relative to b_s (coning);
    - ``du`` per sample: the body-frame increment of the sample (rotation and sculling
      within it, as the single-rate form), rotated into b_s by exp(alpha_{l-1}) to
      second order; ``u`` = its sum (the velocity increment in b_s), ``S`` =
      sum_l (u_{l-1} + du_l / 2) dt_l (the position increment in b_s, beyond the start
      velocity);
    - ``A`` = sum_l alpha_l (the first-order term of the sum of the sample attitudes).

    Third-order terms are dropped: with |alpha| over an interval, the attitude error
    per interval is below |alpha|^2 |Delta alpha| / 6 and the velocity error below
    |alpha|^3 / 6 of the interval's velocity increment.
    """
    K, m, _ = dth.shape
    flat_th, flat_v = dth.reshape(-1, 3), dv.reshape(-1, 3)
    pth = _shifted(flat_th, prev_dth).reshape(K, m, 3)
    pv = _shifted(flat_v, prev_dv).reshape(K, m, 3)
    alpha = np.cumsum(dth, axis=1)
    a_prev = alpha - dth
    # einsum for the sums over an interval: several times faster than .sum(axis=1) on (K, m, 3)
    phi = alpha[:, -1] + np.einsum("kmi->ki", cross(0.5 * a_prev + pth / 12.0, dth))
    dv_b = dv + cross(0.5 * dth + pth / 12.0, dv) + cross(pv, dth) / 12.0
    r = cross(a_prev, dv_b)
    du = dv_b + r + 0.5 * cross(a_prev, r)
    u = np.cumsum(du, axis=1)
    S = np.einsum("kmi,km->ki", u - 0.5 * du, dt_s)
    return {"phi": phi, "u": u[:, -1], "S": S, "A": np.einsum("kmi->ki", alpha), "T": dt_s.sum(axis=1)}


class BodyFrameIntegrator:
    """Attitude, velocity integral and position integral in the start body frame b0.

    Two rates (Savage's structure): the coning, rotation and sculling sums are taken at
    the IMU rate (:func:`minor_sums`, a few vector operations per sample), the
    quaternion, its rotation matrix and the b0-frame integrals are updated once per
    major interval of ``minor_per_major`` samples. 1 is the single-rate integration
    (every sample a major interval). :meth:`integrate` returns one row per major
    interval completed; the samples of an unfinished one are carried to the next call,
    and ``q`` is always the attitude at the latest sample."""

    def __init__(self, minor_per_major: int = 1) -> None:
        if int(minor_per_major) < 1:
            raise ValueError("minor_per_major must be >= 1")
        self.m = int(minor_per_major)
        self.q_major = np.array([1.0, 0.0, 0.0, 0.0])  # C_b^b0 at the last major interval's end
        self.q = self.q_major.copy()  # C_b^b0 at the latest sample
        self.prev_dth = np.zeros(3)  # the sample before the open interval (zeros before the first)
        self.prev_dv = np.zeros(3)
        self.vel_b0 = np.zeros(3)  # at the last major interval's end
        self.pos_b0 = np.zeros(3)
        self.samples = 0
        self._open: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # samples of the open interval

    def integrate(self, dth: np.ndarray, dv: np.ndarray, dt_s: np.ndarray) -> dict[str, np.ndarray]:
        """Advance over (n, 3) increments (rad, m/s, body FRD) with (n,) intervals (s).
        Returns, for the K major intervals completed here: ``end`` (K,) the index (in
        this call's samples) of each one's last sample; at that sample ``q`` (K, 4) and
        ``C`` (K, 3, 3) = C_b^b0, ``vel_b0`` and ``pos_b0`` (K, 3); ``dv_b0`` (K, 3) the
        interval's velocity increment in b0; ``C_sum`` (K, 3, 3) the sum of C_b^b0 at its
        samples' ends (first order in the interval's rotation)."""
        n_new = len(dth)
        if self._open is not None:
            o_th, o_v, o_dt = self._open
            dth, dv, dt_s = (
                np.concatenate([o_th, dth]),
                np.concatenate([o_v, dv]),
                np.concatenate([o_dt, dt_s]),
            )
        n_open = len(dth) - n_new
        m = self.m
        K = len(dth) // m
        full = K * m
        if K:
            out = self._major(
                minor_sums(
                    dth[:full].reshape(K, m, 3),
                    dv[:full].reshape(K, m, 3),
                    dt_s[:full].reshape(K, m),
                    self.prev_dth,
                    self.prev_dv,
                )
            )
            self.prev_dth, self.prev_dv = dth[full - 1].copy(), dv[full - 1].copy()
        else:
            out = {
                "q": np.zeros((0, 4)),
                "C": np.zeros((0, 3, 3)),
                "vel_b0": np.zeros((0, 3)),
                "pos_b0": np.zeros((0, 3)),
                "dv_b0": np.zeros((0, 3)),
                "C_sum": np.zeros((0, 3, 3)),
            }
        self.q = self.q_major
        self._open = None
        if full < len(dth):
            self._open = (dth[full:].copy(), dv[full:].copy(), dt_s[full:].copy())
            r = len(dth) - full
            phi = minor_sums(
                self._open[0][None], self._open[1][None], self._open[2][None], self.prev_dth, self.prev_dv
            )["phi"]
            q = quat_mul(self.q_major, quat_from_rotvec(phi)[0])
            self.q = q / np.linalg.norm(q)
            assert r < m
        self.samples += n_new
        out["end"] = np.arange(1, K + 1) * m - 1 - n_open
        return out

    def _major(self, s: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The major-rate update over K intervals from their minor sums ``s``."""
        K = len(s["phi"])
        q = quat_mul(
            np.broadcast_to(self.q_major, (K, 4)),
            quat_prefix_product(quat_from_rotvec(s["phi"]), quat_mul_rows),
        )
        q /= np.linalg.norm(q, axis=1)[:, None]
        C = quat_to_dcm_rows(np.vstack([self.q_major[None, :], q]))
        C_start, C = C[:-1], C[1:]
        dv_b0 = rotate(C_start, s["u"])
        vel = self.vel_b0 + np.cumsum(dv_b0, axis=0)
        vel_start = np.vstack([self.vel_b0[None, :], vel[:-1]])
        pos = self.pos_b0 + np.cumsum(vel_start * s["T"][:, None] + rotate(C_start, s["S"]), axis=0)
        C_sum = self.m * C_start + C_start @ skew_n(s["A"])
        self.q_major = q[-1].copy()
        self.vel_b0 = vel[-1].copy()
        self.pos_b0 = pos[-1].copy()
        return {"q": q, "C": C, "vel_b0": vel, "pos_b0": pos, "dv_b0": dv_b0, "C_sum": C_sum}


#: The major interval's target length, s: short enough that the dropped third-order
#: terms stay far below a FOG's noise under a ship's sway (docs/reports/perf.md), long enough that
#: the per-interval quaternion work is a small part of the cost at 1 kHz.
MAJOR_INTERVAL_S = 0.02


def major_interval(epoch_samples: int, dt_s: float, major_s: float = MAJOR_INTERVAL_S) -> int:
    """Samples per major interval: the largest divisor of ``epoch_samples`` (so that
    epochs end on major intervals) not longer than ``major_s``; at least 1."""
    limit = max(1, int(major_s / dt_s + 1e-9))
    return max(d for d in range(1, min(limit, epoch_samples) + 1) if epoch_samples % d == 0)
