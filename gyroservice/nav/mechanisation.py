"""Strapdown mechanisation in WGS84, navigation frame NED, vectorised per block.

From the IMU's mean rates over each sample interval (``ImuBlock``: increment / dt, body
FRD) it keeps the attitude C_nb (a unit quaternion, scalar first), the velocity
``v_ned_mps`` and the geodetic position (latitude, longitude rad, height m).

Two rates (Savage, "Strapdown Analytics", ch. 7):

- high rate (every sample, up to kHz): per *major interval* of ``group_n`` samples the
  coning sum and the sculling sum, with Savage's recursive two-sample forms
  ``beta = 1/2 sum (alpha_{l-1} + dth_{l-1}/6) x dth_l`` and
  ``dv_scul = 1/2 sum [(alpha_{l-1} + dth_{l-1}/6) x dv_l + (nu_{l-1} + dv_{l-1}/6) x dth_l]``
  (alpha, nu: angle and velocity summed since the interval's start; dth_{l-1}, dv_{l-1}
  the previous sample's, across interval boundaries). Rotation vector of the interval
  ``phi = alpha + beta``; body velocity increment ``nu + 1/2 alpha x nu + dv_scul``.
- major rate (``major_rate_hz``, 100 Hz by default): attitude, velocity, position.
  ``C_nb(m) = Exp(-zeta_m) C_nb(m-1) Exp(phi_m)`` with the navigation frame's rotation
  ``zeta = (w_ie + w_en) T`` (Earth rate and transport rate); velocity
  ``v(m) = v(m-1) + (I - [zeta/2 x]) C_nb(m-1) dv_b + (g_n - (2 w_ie + w_en) x v) T``
  with WGS84 normal gravity; position by the trapezoid rule on the radii of curvature.

Vectorised: within one pass (at most one second, or up to the caller's next epoch) the
navigation-frame rates are held at the pass's start (they change by < 1e-8 rad/s in a
second for a ship), so the body rotations are a quaternion prefix product
(a blocked scan of left-multiplication matrices, :func:`_prefix_product`) and the navigation-frame
rotation is one rotation about a fixed axis; the Coriolis term is evaluated on a first pass's
velocities (it is linear in v and 1e-4 of it per second). No Python loop over samples.

The mechanisation also sums what the error-state filter's propagation needs between
epochs (:class:`PropagationSums`) and keeps a short ring of past velocity and position
(:class:`History`) so that an aiding record stamped in the past is compared with the
state at its own time. Memory is O(1): the partial major interval (< group_n samples),
the ring, the sums.

Written by hand: no maintained Python library does a WGS84 strapdown mechanisation with
coning/sculling from a stream (pyins integrates whole arrays and is the test's truth).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from ..attitude import euler_from_dcm_bn
from ..earth import OMEGA_IE_RAD_S, earth_rate_ned_rad_s, normal_gravity_mps2, radii_m, radii_m_scalar
from ..quat import (
    LEVI_CIVITA,
    cross,
    quat_from_dcm,
    quat_from_rotvec,
    quat_from_rotvec_scalar,
    quat_left,
    quat_mul_unit_scalar,
    quat_to_dcm_outer,
    quat_to_dcm_scalar,
    rotate_matmul,
)

#: Longest vectorised pass, in major intervals per second of data: bounds how long the
#: navigation-frame rates are held constant.
MAX_PASS_S = 1.0
#: the cross product from an outer product: (a b^T).ravel() @ _CROSS_FROM_OUTER = a x b
_CROSS_FROM_OUTER = LEVI_CIVITA.reshape(9, 3)


def transport_rate_ned_rad_s(v_ned_mps: np.ndarray, latitude_rad: float, height_m: float) -> np.ndarray:
    """w_en in NED, rad/s: [vE/(RN+h), -vN/(RM+h), -vE tan L/(RN+h)]."""
    rm, rn = radii_m(latitude_rad)
    return np.array(
        [
            v_ned_mps[1] / (rn + height_m),
            -v_ned_mps[0] / (rm + height_m),
            -v_ned_mps[1] * np.tan(latitude_rad) / (rn + height_m),
        ]
    )


def _rotvec_quat(phi: np.ndarray) -> np.ndarray:
    """:func:`gyroservice.quat.quat_from_rotvec`, its series alone when every angle is below
    its 1e-4 rad (the Earth's and a still base's rotations per interval and per second):
    the same numbers without the sines and cosines it would compute and discard."""
    th2 = np.einsum("ij,ij->i", phi, phi)
    if th2.max() < 1e-8:
        return np.column_stack([1.0 - th2 / 8.0 + th2 * th2 / 384.0, phi * (0.5 - th2 / 48.0)[:, None]])
    return quat_from_rotvec(phi)


def _prefix_product(L: np.ndarray) -> np.ndarray:
    """Inclusive prefix products L[0] @ L[1] @ ... @ L[k] of (n, 4, 4) matrices, in blocks of
    b = ceil(sqrt(n)): the products within every block at once (b - 1 stacked products of n / b
    matrices), then each block times the last product of the one before (n / b - 1 products).
    About 2 sqrt(n) numpy calls and n products each, where the log-depth scan makes log2(n)
    passes of n products (a 10 s still pass: 1001 intervals, 0.35 instead of 0.8 ms)."""
    n = len(L)
    b = math.isqrt(n - 1) + 1 if n > 1 else 1
    rows = -(-n // b)
    P = np.empty((rows * b, 4, 4))
    P[:n] = L
    P[n:] = np.eye(4)
    B = P.reshape(rows, b, 4, 4)
    for j in range(1, b):
        B[:, j] = B[:, j - 1] @ B[:, j]
    for r in range(1, rows):
        B[r] = B[r - 1, -1] @ B[r]
    return P[:n]


@dataclass
class PropagationSums:
    """Integrals since the filter's last propagation: ``dt_s``; ``C_nb_dt`` = int C_nb dt;
    ``C_nb_w_dt`` = int C_nb diag(w_ib_b) dt (rad: the scale-factor column); ``dv_ned_mps``
    = int C_nb f_b dt (the specific-force velocity increment in NED)."""

    dt_s: float = 0.0
    C_nb_dt: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    C_nb_w_dt: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    dv_ned_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class SplitPass:
    """One pass's filter sums per epoch (leading axis: epochs; the fields of
    :class:`PropagationSums`) and the state at each epoch's end: NED velocity (m/s),
    (lat, lon rad, height m)."""

    dt_s: np.ndarray
    C_nb_dt: np.ndarray
    C_nb_w_dt: np.ndarray
    dv_ned_mps: np.ndarray
    v_ned_mps: np.ndarray
    pos: np.ndarray

    def sums(self, k: int) -> PropagationSums:
        return PropagationSums(float(self.dt_s[k]), self.C_nb_dt[k], self.C_nb_w_dt[k], self.dv_ned_mps[k])


class History:
    """The last ``size`` major epochs: time (s), NED velocity (m/s), position (lat, lon
    rad, height m), in a fixed ring; :meth:`at` interpolates linearly.

    A filter correction (:meth:`shift`) applies to every epoch stored so far. It is summed
    on floats and subtracted from the ring only when the ring is next written or read as a
    whole (:meth:`settle`: once per pass instead of once per update, where rewriting the
    ring was a tenth of an aiding record's cost); :meth:`state` subtracts it from the two
    epochs it reads. The same numbers as subtracting each correction at once, to rounding
    (x - (d1 + d2) instead of (x - d1) - d2)."""

    def __init__(self, size: int) -> None:
        self.size = max(2, int(size))
        self.t_s = np.full(self.size, -np.inf)
        self._t = self.t_s.tolist()  # the same times as floats (the lookup's bisection)
        self._v = np.zeros((self.size, 3))
        self._pos = np.zeros((self.size, 3))
        self._next = 0
        self._count = 0  # epochs written, at most size
        self._dv = [0.0, 0.0, 0.0]  # corrections not yet subtracted from the ring
        self._dpos = [0.0, 0.0, 0.0]
        self._pending = False

    @property
    def v_ned_mps(self) -> np.ndarray:
        """The stored NED velocities (m/s), corrections applied (ring order)."""
        self.settle()
        return self._v

    @property
    def pos(self) -> np.ndarray:
        """The stored positions (lat, lon rad, height m), corrections applied (ring order)."""
        self.settle()
        return self._pos

    def settle(self) -> None:
        """Subtract the corrections summed since the last write from the whole ring."""
        if self._pending:
            self._v -= self._dv
            self._pos -= self._dpos
            self._dv = [0.0, 0.0, 0.0]
            self._dpos = [0.0, 0.0, 0.0]
            self._pending = False

    def add(self, t_s: np.ndarray, v: np.ndarray, pos: np.ndarray) -> None:
        self.settle()  # the epochs stored so far take the corrections made before these
        n = min(len(t_s), self.size)
        a, src = self._next, len(t_s) - n
        head = min(n, self.size - a)  # up to the ring's end, then the rest from its start
        for ring, x in ((self.t_s, t_s), (self._v, v), (self._pos, pos)):
            ring[a : a + head] = x[src : src + head]
            ring[: n - head] = x[src + head : src + n]
        self._next = (a + n) % self.size
        self._count = min(self.size, self._count + n)
        self._t = self.t_s.tolist()

    def shift(self, dv_ned_mps: np.ndarray | list[float], dpos: np.ndarray | list[float]) -> None:
        """Apply a filter correction to every stored epoch (subtracted): NED velocity
        (m/s) and (lat, lon rad, height m)."""
        (a, b, c), (d, e, f) = (
            dv_ned_mps if isinstance(dv_ned_mps, list) else dv_ned_mps.tolist(),
            dpos if isinstance(dpos, list) else dpos.tolist(),
        )
        dv, dp = self._dv, self._dpos
        dv[0] += a
        dv[1] += b
        dv[2] += c
        dp[0] += d
        dp[1] += e
        dp[2] += f
        self._pending = True

    def state(self, slot: int) -> tuple[list[float], list[float]]:
        """(velocity, position) stored in ring ``slot``, corrections applied, as floats."""
        (a, b, c), (d, e, f) = self._v[slot].tolist(), self._pos[slot].tolist()
        if not self._pending:
            return [a, b, c], [d, e, f]
        dv, dp = self._dv, self._dpos
        return [a - dv[0], b - dv[1], c - dv[2]], [d - dp[0], e - dp[1], f - dp[2]]

    def lookup(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`at` to the bit (linear between the two stored epochs around ``t_s``, in
        np.interp's order of operations; None outside the ring), on floats: a bisection of
        the ring's two time-ordered runs (written in time order: the older from the slot
        after the newest epoch to the end, the newer from the start) and the two epochs'
        states, instead of a sort and six interpolations (most of the cost of an aiding
        record met with the state at its own time)."""
        t, n, count, j = self._t, self.size, self._count, self._next
        if count < 2:
            return None
        oldest = j if count == n else 0  # ring slot of the oldest epoch
        if not (t[oldest] <= t_s <= t[(j - 1) % n]):
            return None
        # k: how many stored epochs are at or before t_s (a position in time order)
        if oldest and t_s >= t[0]:
            k = (n - oldest) + bisect.bisect_right(t, t_s, 0, j)
        else:
            k = bisect.bisect_right(t, t_s, oldest, n if oldest else count) - oldest
        if k >= count:  # at the newest epoch
            v, p = self.state((j - 1) % n)
            return np.array(v), np.array(p)
        s0, s1 = (oldest + k - 1) % n, (oldest + k) % n
        x0 = t[s0]
        step, dx = t[s1] - x0, t_s - x0
        (v0, p0), (v1, p1) = self.state(s0), self.state(s1)
        return (
            np.array([(b - a) / step * dx + a for a, b in zip(v0, v1, strict=True)]),
            np.array([(b - a) / step * dx + a for a, b in zip(p0, p1, strict=True)]),
        )

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(velocity, position) at ``t_s``; None when it is outside the ring."""
        order = np.argsort(self.t_s)
        t = self.t_s[order]
        ok = np.isfinite(t)
        t = t[ok]
        if len(t) < 2 or not (t[0] <= t_s <= t[-1]):
            return None
        o = order[ok]
        v = np.array([np.interp(t_s, t, self.v_ned_mps[o, i]) for i in range(3)])
        p = np.array([np.interp(t_s, t, self.pos[o, i]) for i in range(3)])
        return v, p


class Mechanisation:
    """Attitude, velocity and position from IMU samples (see the module docstring).

    ``C_bn``: initial attitude (NED -> body FRD); position in rad / m; ``v_ned_mps``
    initial velocity; ``rate_hz`` the nominal IMU rate (the interval of the first sample
    and of samples whose time stamps do not advance); ``major_rate_hz`` the attitude /
    velocity / position update rate (rounded to a whole number of samples).

    Sensor compensation (set by the filter): ``gyro_bias_rad_s``, ``accel_bias_mps2``
    (body, subtracted) and ``gyro_scale`` (body, dimensionless: rates divided by 1 + s).
    """

    def __init__(
        self,
        C_bn: np.ndarray,
        latitude_rad: float,
        longitude_rad: float,
        height_m: float,
        rate_hz: float,
        major_rate_hz: float = 100.0,
        v_ned_mps: np.ndarray | None = None,
        t_s: float | None = None,
        history_s: float = 2.0,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0 (got {rate_hz})")
        self.rate_hz = float(rate_hz)
        self.group_n = max(1, int(round(rate_hz / major_rate_hz)))
        self.q_nb = np.array(quat_from_dcm(np.asarray(C_bn, dtype=float).T))
        self._C_nb: np.ndarray | None = quat_to_dcm_outer(self.q_nb[None, :])[0]
        self.v_ned_mps = np.zeros(3) if v_ned_mps is None else np.asarray(v_ned_mps, dtype=float).copy()
        self.latitude_rad, self.longitude_rad, self.height_m = (
            float(latitude_rad),
            float(longitude_rad),
            float(height_m),
        )
        self.t_s = t_s  # time of the last sample taken (the state is at the last major epoch)
        self.t_epoch_s = t_s  # time of the state
        self.gyro_bias_rad_s = np.zeros(3)
        self.accel_bias_mps2 = np.zeros(3)
        self.gyro_scale = np.zeros(3)
        self._pend_inc = np.zeros((0, 6))  # (angle rad, velocity m/s) increments of a partial interval
        self._pend_dt = np.zeros(0)
        self._prev_inc = np.zeros(6)  # the last sample's increments (the coning / sculling sums)
        self._prev_heading_rad: float | None = None
        self.rate_of_turn_rad_s = 0.0
        self.f_ned_mps2 = np.array([0.0, 0.0, -normal_gravity_mps2(self.latitude_rad, self.height_m)])
        self.sums = PropagationSums()
        self.split_out: SplitPass | None = None
        self.epochs = 0  # major intervals done
        self.samples = 0
        self.held_samples = 0  # invalid samples replaced by the last valid rates
        self._last_w = np.zeros(3)
        self._last_f = -self.C_nb.T @ np.array(
            [0.0, 0.0, normal_gravity_mps2(self.latitude_rad, self.height_m)]
        )
        self.history = History(int(round(history_s * self.rate_hz / self.group_n)) + 1)

    # ------------------------------------------------------------------ state
    @property
    def C_nb(self) -> np.ndarray:
        """The attitude body FRD -> NED, the rotation matrix of :attr:`q_nb`."""
        C = self._C_nb
        if C is None:
            C = self._C_nb = np.array(quat_to_dcm_scalar(*self.q_nb.tolist()))
        return C

    @C_nb.setter
    def C_nb(self, C_nb: np.ndarray) -> None:
        self._C_nb = C_nb

    @property
    def C_bn(self) -> np.ndarray:
        return self.C_nb.T

    @property
    def pending(self) -> int:
        """Samples taken but not yet in a complete major interval."""
        return len(self._pend_dt)

    def samples_to_epochs(self, epochs: int) -> int:
        """How many more samples complete ``epochs`` more major intervals."""
        return max(0, epochs * self.group_n - self.pending)

    def take_sums(self) -> PropagationSums:
        s, self.sums = self.sums, PropagationSums()
        return s

    def correct(self, phi_ned_rad: np.ndarray, dv_ned_mps: np.ndarray, dpos_ned_m: np.ndarray) -> None:
        """Remove estimated errors: attitude error phi (C_nb_est = Exp(phi) C_nb_true),
        velocity error and position error (NED, m; estimate minus truth)."""
        # on floats: one quaternion and its matrix, the position, the ring's offset, at every
        # update (numpy's per-call cost on 3- and 4-element arrays would be most of the work)
        px, py, pz = phi_ned_rad.tolist()
        q = quat_mul_unit_scalar(quat_from_rotvec_scalar(-px, -py, -pz), tuple(self.q_nb.tolist()))
        self.q_nb = np.array(q)
        self._C_nb = None  # from q_nb when next read (often one of several updates in a row)
        self.v_ned_mps = self.v_ned_mps - dv_ned_mps
        dpos = self._dpos_floats(dpos_ned_m)
        self.latitude_rad -= dpos[0]
        self.longitude_rad -= dpos[1]
        self.height_m -= dpos[2]
        self.history.shift(dv_ned_mps, dpos)

    def _dpos_floats(self, dpos_ned_m: np.ndarray) -> list[float]:
        dn, de, dd = dpos_ned_m.tolist()
        lat, h = self.latitude_rad, self.height_m
        rm, rn = radii_m_scalar(lat)
        return [dn / (rm + h), de / ((rn + h) * math.cos(lat)), -dd]

    def dpos_rad(self, dpos_ned_m: np.ndarray) -> np.ndarray:
        """A NED position difference (m) as (dlat rad, dlon rad, dheight m) here."""
        return np.array(self._dpos_floats(np.asarray(dpos_ned_m, dtype=float)))

    # ------------------------------------------------------------------ input
    def integrate(
        self,
        t_s: np.ndarray,
        gyro_rad_s: np.ndarray,
        accel_mps2: np.ndarray,
        valid: np.ndarray | None = None,
        max_pass_s: float = MAX_PASS_S,
        split: int = 0,
    ) -> None:
        """Take samples (mean rates over each interval, stamped at its end). Complete
        major intervals are integrated at once, in passes of at most ``max_pass_s`` of
        data (longer only on a still base: the navigation-frame rates are held over a
        pass); the rest waits for the next call.

        ``split`` > 0 (one pass of a whole number of ``split`` major intervals): the
        filter's sums are not accumulated but kept per ``split`` intervals, with the state
        at each one's end, in :attr:`split_out` (:class:`SplitPass`)."""
        n = len(t_s)
        if n == 0:
            return
        g = np.asarray(gyro_rad_s, dtype=float)
        a = np.asarray(accel_mps2, dtype=float)
        if valid is not None and not np.all(valid):
            g, a = g.copy(), a.copy()
            self.held_samples += int(np.count_nonzero(~valid))
            for k in np.flatnonzero(~valid):  # rare: a flagged sample holds the last valid rates
                g[k], a[k] = (g[k - 1], a[k - 1]) if k else (self._last_w, self._last_f)
        self._last_w, self._last_f = g[-1].copy(), a[-1].copy()
        t = np.asarray(t_s, dtype=float)
        dt = np.empty(n)
        dt[0] = t[0] - (t[0] - 1.0 / self.rate_hz if self.t_s is None else self.t_s)
        dt[1:] = t[1:] - t[:-1]
        dt[~(dt > 0)] = 1.0 / self.rate_hz
        if self.t_epoch_s is None:
            self.t_epoch_s = float(t[0] - dt[0])
        self.t_s = float(t[-1])
        self.samples += n
        p = len(self._pend_dt)
        inc = np.empty((p + n, 6))  # (angle, velocity) increments: the pending ones, then these
        inc[:p] = self._pend_inc
        np.multiply((g - self.gyro_bias_rad_s) / (1.0 + self.gyro_scale), dt[:, None], out=inc[p:, :3])
        np.multiply(a - self.accel_bias_mps2, dt[:, None], out=inc[p:, 3:])
        dd = np.concatenate([self._pend_dt, dt]) if p else dt
        per_pass = max(1, int(round(max_pass_s * self.rate_hz / self.group_n))) * self.group_n
        done = 0
        while len(dd) - done >= self.group_n:
            m = min(len(dd) - done, per_pass) // self.group_n * self.group_n
            self._major(inc[done : done + m], dd[done : done + m], split)
            done += m
        self._pend_inc, self._pend_dt = inc[done:].copy(), dd[done:].copy()

    def _major(self, inc: np.ndarray, dt: np.ndarray, split: int = 0) -> None:
        """Integrate whole major intervals: ``inc`` (len a multiple of group_n, 6) the
        samples' angle and velocity increments, ``dt`` their intervals.

        About 60 numpy calls per pass whatever its length (the fixed cost is what a 1 s
        window pays): the coning and sculling sums are one batched outer-product sum, the
        chain of major-interval quaternions one log-depth scan of 4 x 4 products."""
        N = self.group_n
        m = len(dt) // N
        X = inc.reshape(m, N, 6)
        prev = np.empty_like(inc)  # each sample's predecessor (across interval boundaries)
        prev[0] = self._prev_inc
        prev[1:] = inc[:-1]
        csum = np.cumsum(X, axis=1)
        # (alpha_{l-1} + dth_{l-1}/6, nu_{l-1} + dv_{l-1}/6) against (dth_l, dv_l), summed per interval
        S = np.matmul((csum - X + prev.reshape(m, N, 6) / 6.0).transpose(0, 2, 1), X)
        alpha, nu = csum[:, -1, :3], csum[:, -1, 3:]
        beta = 0.5 * (S[:, :3, :3].reshape(m, 9) @ _CROSS_FROM_OUTER)
        scul = 0.5 * ((S[:, :3, 3:] + S[:, 3:, :3]).reshape(m, 9) @ _CROSS_FROM_OUTER)
        T = dt.reshape(m, N).sum(1)
        phi = alpha + beta
        dv_b = nu + 0.5 * cross(alpha, nu) + scul
        self._prev_inc = inc[-1].copy()

        lat, h, v0 = self.latitude_rad, self.height_m, self.v_ned_mps
        rm, rn = radii_m(lat)
        w_ie = earth_rate_ned_rad_s(lat)
        g_n = np.array([0.0, 0.0, normal_gravity_mps2(lat, h)])
        t_cum = np.cumsum(T)
        # q_rel[k] = q_nb * Exp(phi_1) * ... * Exp(phi_k) (q_rel[0] = q_nb)
        q_rel = _prefix_product(quat_left(np.concatenate([self.q_nb[None], _rotvec_quat(phi)])))[
            :, :, 0
        ].copy()
        # pass 1 (the frame's rotation at the pass-start rate, to first order): velocities
        # for the transport rate and the Coriolis term of each interval
        C1 = quat_to_dcm_outer(q_rel[:-1])
        w_en0 = transport_rate_ned_rad_s(v0, lat, h)
        dv1 = rotate_matmul(C1, dv_b)
        dv1 -= cross((w_ie + w_en0)[None, :] * (t_cum - 0.5 * T)[:, None], dv1)
        dv1 += (g_n - cross(2.0 * w_ie + w_en0, v0))[None, :] * T[:, None]
        v1 = v0 + np.cumsum(dv1, axis=0)
        v_mid1 = np.empty_like(v1)
        v_mid1[0] = v0 + v1[0]
        v_mid1[1:] = v1[:-1] + v1[1:]
        v_mid1 *= 0.5
        # latitude at each interval's middle: the Earth rate's change over a pass (1e-10 rad/s) kept
        vT = v_mid1[:, 0] * T
        lat_mid = lat + (np.cumsum(vT) - 0.5 * vT) / (rm + h)
        w_ie_k = np.zeros((m, 3))
        w_ie_k[:, 0] = OMEGA_IE_RAD_S * np.cos(lat_mid)
        w_ie_k[:, 2] = -OMEGA_IE_RAD_S * np.sin(lat_mid)
        w_en = np.empty((m, 3))
        w_en[:, 0] = v_mid1[:, 1] / (rn + h)
        w_en[:, 1] = -v_mid1[:, 0] / (rm + h)
        w_en[:, 2] = -v_mid1[:, 1] * np.tan(lat) / (rn + h)
        zeta = (w_ie_k + w_en) * T[:, None]  # the frame's rotation in each interval
        # attitude: C_nb(k) = Exp(-Z_k) C_nb(0) B(k), Z the frame's rotation since the pass
        # start (its axis turns by < 1e-6 rad in a pass: the rotations commute to 1e-16)
        q = (quat_left(_rotvec_quat(-np.cumsum(zeta, axis=0))) @ q_rel[1:, :, None])[:, :, 0]
        q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
        C = quat_to_dcm_outer(q)
        C_start = np.concatenate([self.C_nb[None], C[:-1]])
        dv_n = rotate_matmul(C_start, dv_b)
        dv_n -= 0.5 * cross(zeta, dv_n)  # half the frame's rotation over the interval
        a_n = dv_n + (g_n[None, :] - cross(2.0 * w_ie_k + w_en, v_mid1)) * T[:, None]
        v = v0 + np.cumsum(a_n, axis=0)
        dp_k = np.empty_like(v)  # trapezoid per interval
        dp_k[0] = v0 + v[0]
        dp_k[1:] = v[:-1] + v[1:]
        dp_k *= 0.5 * T[:, None]
        dp = np.cumsum(dp_k, axis=0)
        pos = np.empty((m, 3))
        pos[:, 0] = lat + dp[:, 0] / (rm + h)
        pos[:, 1] = self.longitude_rad + dp[:, 1] / ((rn + h) * np.cos(lat))
        pos[:, 2] = h - dp[:, 2]
        if split and m % split == 0:  # per epoch of `split` intervals, and the states at their ends
            e = m // split
            self.split_out = SplitPass(
                T.reshape(e, split).sum(1),
                (T[:, None] * C_start.reshape(m, 9)).reshape(e, split, 3, 3).sum(1),
                np.einsum("ekij,ekj->eij", C_start.reshape(e, split, 3, 3), phi.reshape(e, split, 3)),
                dv_n.reshape(e, split, 3).sum(1),
                v[split - 1 :: split].copy(),
                pos[split - 1 :: split].copy(),
            )
        else:  # what the filter's propagation needs
            self.sums.dt_s += float(t_cum[-1])
            self.sums.C_nb_dt += (T @ C_start.reshape(m, 9)).reshape(3, 3)
            self.sums.C_nb_w_dt += np.einsum("kij,kj->ij", C_start, phi)
            self.sums.dv_ned_mps += dv_n.sum(0)
        # rate of turn: the change of heading over the last major interval
        heading_prev = math.atan2(C[-2, 1, 0], C[-2, 0, 0]) if m >= 2 else self._prev_heading_rad
        heading = math.atan2(C[-1, 1, 0], C[-1, 0, 0])
        if heading_prev is not None:
            self.rate_of_turn_rad_s = ((heading - heading_prev + math.pi) % (2 * math.pi) - math.pi) / float(
                T[-1]
            )
        self._prev_heading_rad = heading
        self.f_ned_mps2 = dv_n[-1] / T[-1]
        self.q_nb, self.C_nb, self.v_ned_mps = q[-1].copy(), C[-1].copy(), v[-1].copy()
        self.latitude_rad, self.longitude_rad, self.height_m = (float(x) for x in pos[-1])
        assert self.t_epoch_s is not None
        t_ep = self.t_epoch_s + t_cum
        self.history.add(t_ep, v, pos)
        self.t_epoch_s = float(t_ep[-1])
        self.epochs += m

    # ------------------------------------------------------------------ outputs
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, heading) in rad, heading in [0, 2 pi)."""
        return euler_from_dcm_bn(self.C_nb.T)

    def nav_rate_ned_rad_s(self) -> np.ndarray:
        """w_ie + w_en at the current state, rad/s."""
        return earth_rate_ned_rad_s(self.latitude_rad) + transport_rate_ned_rad_s(
            self.v_ned_mps, self.latitude_rad, self.height_m
        )


__all__ = ["History", "Mechanisation", "PropagationSums", "SplitPass", "transport_rate_ned_rad_s"]
