"""Attitude between solutions: the last solution carried to the latest sample with the gyro.

An aligner that declares ``attitude_at_latest_sample`` (:class:`~gyroservice.aligners.base.Aligner`;
``auto`` when its ``sway`` part answers: :func:`~gyroservice.aligners.base.solved_at_latest_sample`)
solves for the attitude at the last sample it was given, and the daemon solves every
``REFINE_EVERY_S``. In between, heading, roll and pitch must follow the hull:
:class:`AttitudeFollower` carries C_b^n from the last solution (the *anchor*, at sample
count k_A) to any later sample,

    C_b^n(t) = C_n(t_A)^n(t) C_b^n(t_A) C_b(t)^b(t_A),

- C_b(t)^b(t_A): the body rotation from the gyro increments since the anchor, two-rate
  (Savage, "Strapdown Analytics", 7.1.1.1): the samples are summed into minor increments
  dth_l of ``MINOR_S`` (5 ms), over segments of ``segment_s`` the rotation vector is
  phi = alpha + sum_l (1/2 alpha_{l-1} + 1/12 dth_{l-1}) x dth_l (the coning sum of
  :func:`gyroservice.strapdown.minor_sums`), and the segments' quaternions are multiplied
  in order. At a ship's sway this is exact to ~1e-11 rad over minutes;
- C_n(t_A)^n(t) = exp(-[w_in^n x] (t - t_A)): the local NED frame turns with the Earth,
  w_in^n = w_ie^n. The transport rate of a moored or swaying hull (decimetres per
  second: ~3e-8 rad/s) is left out; navigation mode (gyroservice.engine.navigation) carries it in the
  navigator.

Bit-for-bit reproducible however the samples are split into calls (the daemon's
``process`` per read and replay's ``process_stepped`` per chunk must publish the same
bytes): minor increments and segments are cut at multiples of their length in *global*
sample counts and at the anchors; a count inside a minor interval adds the samples
before it as one more increment, by the same formula in every call; the sums along a
segment are sequential (cumsum, reduceat); rotation vectors
become quaternions by a polynomial (below 0.05 rad, i.e. 57 deg/s over a 50 ms
segment); segments compose in order in Python floats; everything vectorised is an
elementwise IEEE operation. Memory: at most one segment of samples.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..quat import cross, quat_from_dcm, quat_from_rotvec_poly, quat_mul, quat_mul_unit_scalar, quat_to_dcm

#: Segment (major interval) of the body-rotation update, s. At a ship's sway (rates of a
#: few deg/s) the dropped third-order coning terms are below 1e-12 rad per segment.
SEGMENT_S = 0.05
#: Minor interval (samples summed before the coning sum), s.
MINOR_S = 0.005


def _cum_phi(dth: np.ndarray, prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, L, 3) each: the rotation vector (coning-corrected) and the plain sum of the
    increments of each of R segments from its start to each of its L increments;
    ``prev`` (R, 3) the increment before each segment."""
    pth = np.concatenate([prev[:, None, :], dth[:, :-1]], axis=1)
    alpha = np.cumsum(dth, axis=1)
    a_prev = np.concatenate([np.zeros_like(prev)[:, None, :], alpha[:, :-1]], axis=1)
    return alpha + np.cumsum(cross(0.5 * a_prev + pth / 12.0, dth), axis=1), alpha


class AttitudeFollower:
    """C_b^n from an anchor carried forward with gyro increments. Sample counts are
    global (the pipeline's ``samples_in`` after a sample): :meth:`anchor` at count k
    means "this is the attitude after sample k"; :meth:`advance` then takes the
    following samples and returns the attitude after any of them."""

    def __init__(self, w_in_ned_rad_s: np.ndarray, rate_hz: float, segment_s: float = SEGMENT_S) -> None:
        self.w_in = np.asarray(w_in_ned_rad_s, dtype=float)
        self.dt_s = 1.0 / float(rate_hz)
        self.G = max(1, int(round(segment_s * rate_hz)))
        # samples summed into one minor increment (on a grid of global counts): coning at
        # ~200 Hz is exact to ~1e-12 rad for a hull's motion, and 5x less work at 1 kHz
        limit = max(1, int(MINOR_S * rate_hz + 1e-9))
        self.k = max(d for d in range(1, min(limit, self.G) + 1) if self.G % d == 0)
        self.anchored = False
        self.count = 0

    def anchor(self, C_nb: np.ndarray, count: int) -> None:
        """The attitude C_b^n (body FRD -> NED) after sample ``count``."""
        self.q_A = np.array(quat_from_dcm(C_nb))
        self.k_A = self.count = self.seg_start = int(count)
        self.Q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # C_b(seg_start)^b(anchor)
        self.open = np.zeros((0, 3))  # increments after seg_start (less than one segment)
        self.prev = np.zeros(3)  # the increment before seg_start (none at the anchor)
        self.anchored = True

    def drop(self) -> None:
        """No anchor (the published attitude no longer comes from it)."""
        self.anchored = False

    def advance(self, dth: np.ndarray, evals: list[int] | tuple[int, ...] = ()) -> dict[int, np.ndarray]:
        """Take ``dth`` (n, 3) body increments (rad) of the samples after ``count``.
        Returns {count: q_nb (4,)} for each count of ``evals`` in (count, count + n] and
        for the last sample (also with n = 0: the attitude at ``count``)."""
        assert self.anchored
        if not len(dth) and self.count == self.k_A:  # the attitude at the anchor itself
            return {self.count: np.array(self.q_A)}
        G, k, s0, c_last = self.G, self.k, self.seg_start, self.count + len(dth)
        X = np.concatenate([self.open, dth]) if len(self.open) else np.asarray(dth, dtype=float)
        # minor increments: sums of the samples between group edges (multiples of k, and s0)
        g_edges = np.concatenate([[s0], np.arange((s0 // k + 1) * k, c_last + 1, k)]).astype(np.int64)
        c_full = int(g_edges[-1])  # the end of the last whole minor increment
        D = np.add.reduceat(X[: c_full - s0], g_edges[:-1] - s0, axis=0) if c_full > s0 else np.zeros((0, 3))
        edges = [s0] + list(range((s0 // G + 1) * G, c_full + 1, G))
        if c_full > edges[-1]:
            edges.append(c_full)  # the open segment
        rows = list(itertools.pairwise(edges))  # (start, end] in counts
        gi = np.searchsorted(g_edges, np.asarray(edges, dtype=np.int64))  # row edges as minor indices
        # per minor increment: rotation vector and plain sum from its segment's start
        phi_g = np.empty((len(D), 3))
        alpha_g = np.empty((len(D), 3))
        prev = self.prev
        i = 0
        while i < len(rows):
            j = i
            while j < len(rows) and rows[j][1] - rows[j][0] == G:
                j += 1
            a = gi[i]
            if j > i:  # rows i..j-1 are whole segments: one batch
                seg = D[a : gi[j]].reshape(j - i, G // k, 3)
                ph, al = _cum_phi(seg, np.concatenate([prev[None, :], seg[:-1, -1]]))
                phi_g[a : gi[j]], alpha_g[a : gi[j]] = ph.reshape(-1, 3), al.reshape(-1, 3)
                i = j
            else:
                seg = D[a : gi[i + 1]][None]
                ph, al = _cum_phi(seg, prev[None, :])
                phi_g[a : gi[i + 1]], alpha_g[a : gi[i + 1]] = ph[0], al[0]
                i += 1
            prev = seg[-1, -1]
        closed = len(rows) - (1 if rows and rows[-1][1] % G else 0)
        # evaluate: the rotation from c's segment start to the last whole minor increment
        # before c, then the samples after it entered as one more increment (the same
        # formula whatever the call: the result does not depend on how samples were split)
        want = np.array(sorted({c for c in evals if self.count < c <= c_last} | {c_last}), dtype=np.int64)
        r = np.searchsorted(np.asarray(edges[1:], dtype=np.int64), want, side="left")
        if closed < len(rows):  # the last segment is open: counts past it are in it
            r = np.minimum(r, closed)
        row_start = np.asarray(edges, dtype=np.int64)[r]
        g_last = np.searchsorted(g_edges, want, side="right") - 1  # the minor edge at or before c
        safe = np.maximum(g_last - 1, 0)
        in_row = (g_edges[g_last] > row_start)[:, None]
        phi = np.where(in_row, phi_g[safe], 0.0) if len(D) else np.zeros((len(want), 3))
        alpha = np.where(in_row, alpha_g[safe], 0.0) if len(D) else np.zeros((len(want), 3))
        last_inc = (
            np.where((g_last >= 1)[:, None], D[safe], self.prev)
            if len(D)
            else np.tile(self.prev, (len(want), 1))
        )
        for n_i in np.nonzero(want > g_edges[g_last])[0].tolist():
            a0, b0 = int(g_edges[g_last[n_i]]) - s0, int(want[n_i]) - s0
            p = np.add.reduceat(X[a0:b0], [0], axis=0)
            phi[n_i] = (phi[n_i] + p[0] + cross((0.5 * alpha[n_i] + last_inc[n_i] / 12.0)[None], p))[0]
        el = (want - self.k_A) * self.dt_s
        # one elementwise call for the closed segments' rotations, the partial ones to each
        # count and the navigation frame's rotation since the anchor
        q3 = quat_from_rotvec_poly(
            np.concatenate([phi_g[gi[1 : closed + 1] - 1], phi, -el[:, None] * self.w_in[None, :]])
        )
        Qs = [self.Q]
        for e in q3[:closed].tolist():
            Qs.append(quat_mul_unit_scalar(Qs[-1], tuple(e)))
        nw = len(want)
        q_body = quat_mul(np.array(Qs)[r], q3[closed : closed + nw])
        out = dict(zip(want.tolist(), quat_mul(quat_mul(q3[closed + nw :], self.q_A), q_body), strict=True))
        # carry
        new_start = edges[closed]
        self.Q = Qs[closed]
        if closed:
            self.prev = D[gi[closed] - 1].copy()
        self.open = X[new_start - s0 :].copy()
        self.seg_start, self.count = new_start, c_last
        return out


def angles(q_nb: np.ndarray) -> list[tuple[float, float, float, np.ndarray]]:
    """Per row of (k, 4) q_nb (C_b^n) quaternions: (roll, pitch, yaw in [0, 2 pi), C_nb
    (3, 3)), rad; the conventions of :func:`gyroservice.attitude.euler_from_dcm_bn`. The
    matrix elements are elementwise products; the angles come from ``math`` per row (the
    same function whatever k)."""
    C = quat_to_dcm(q_nb)
    out = []
    asin, atan2, two_pi = math.asin, math.atan2, 2.0 * math.pi
    for k, (c00, c10, c20, c21, c22) in enumerate(C[:, [0, 1, 2, 2, 2], [0, 0, 0, 1, 2]].tolist()):
        out.append((atan2(c21, c22), -asin(max(-1.0, min(1.0, c20))), atan2(c10, c00) % two_pi, C[k]))
    return out
