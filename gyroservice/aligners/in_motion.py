"""Alignment under way: the attitude from IMU data and the aiding velocity while the base
moves, by the optimisation-based (inertial-frame) velocity-integration method.

The method family: Wu & Pan, "Velocity/position integration formula, part I: application
to in-flight coarse alignment", IEEE Trans. Aerospace and Electronic Systems 49(2), 2013
(and Wu, Pan, "Optimization-based alignment for inertial navigation systems: theory and
algorithm", Aerospace Science and Technology 2011). The attitude is split as

    C_b^n(t) = C_n(t)^n(a) . R . C_b(t)^b(0)

with n(a) the navigation frame at the first velocity record ``t_a``, frozen in inertial
space, b(0) the body frame at the first IMU sample, frozen likewise, and R = C_b(0)^n(a) the
one constant unknown. C_b(t)^b(0) comes from the gyro alone (it measures the body's rate
relative to inertial space); C_n(t)^n(a) from the positions and the Earth's rotation. The
velocity equation v' = C_b^n f + g - (2 w_ie + w_en) x v, moved to n(a), gives for every
aiding epoch t_k

    R . alpha(t_k) = beta(t_k),
    alpha(t) = int_a^t C_b(tau)^b(0) f(tau) dtau                     (body, the IMU)
    beta(t)  = C_n(t)^n(a) v(t) - v(t_a) + int_a^t C_n(tau)^n(a) (w_ie x v - g) dtau   (aiding)

and, integrated once more (the *velocity integration* form: the aiding velocity's white
noise and the heave velocity it does not see are integrated into a bounded displacement),
one pair of vectors (int alpha, int beta) per aiding epoch. R is the Wahba problem's
solution over all pairs so far (Davenport's q-method: :meth:`scipy.spatial.transform.Rotation.align_vectors`),
then refined by Gauss-Newton steps that also estimate the first record's velocity error
(common to every pair) and, with a prior of the turn-on sigma, the accelerometer bias in body
axes (constant in the body, it turns with the hull in b(0): unmodelled, a turn makes it read
as a heading error on the next straight leg). Solved again as records arrive (the pairs are
kept: at most ``max_duration_s`` of them).

What makes the heading observable: a change of velocity (a turn, a speed change: the pair's
horizontal part is the velocity change itself), and, on a straight leg at constant speed,
only the Earth's rotation turning gravity in the inertial frame (a gyrocompass: the heading
enters as g W cos L t^3 / 6 in the integrated pair, so its sigma falls as T^-2.5 for a white
velocity noise; docs/reports/start-at-sea.md derives the bound).

Input: IMU blocks (:class:`~gyroservice.samples.ImuBlock`, body FRD), speed and course over
ground (:class:`~gyroservice.aiding.records.SpeedCourse`: 129026, RMC, VTG) and position
fixes (:class:`~gyroservice.aiding.records.Position`: 129025, 129029, GGA), all on the IMU's
data clock. Speed through water (:class:`~gyroservice.aiding.records.WaterSpeed`: 128259,
VHW) is used only while no SOG/COG comes: as a velocity along the heading the fit itself
gives (fore axis), with the water current's sigma added to its noise (a weaker velocity).

Output (:meth:`InMotionAligner.estimate`): the attitude at the last IMU sample, its heading
and tilt 1-sigma from the linearised fit with the noise model below, the velocity (NED m/s)
and position at that sample. The sigma propagates, exactly to first order, the aiding
velocity's white noise (integrated: a random walk, correlated over the pairs), a heave floor,
the accelerometer bias's prior and the gyro turn-on bias (common to the pairs);
:attr:`InMotionEstimate.residual_rms_m` is the fit's residual for a check.

Pure numpy / scipy: no asyncio, no daemon, no config.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..aiding.records import AidingRecord, Position, SpeedCourse, WaterSpeed
from ..attitude import euler_from_dcm_bn
from ..constants import OMEGA_IE_RAD_S, RAD_PER_DEG
from ..earth import Site, normal_gravity_mps2, radii_m
from ..quat import cross, exp_so3, quat_from_rotvec, quat_mul, quat_prefix_product, quat_to_dcm, skew_n
from ..samples import ImuBlock
from .base import Solution
from .sway_model import accel_flicker_heading_var_rad2

METHOD = "in-motion"
#: the body-side integrals per sample: specific force (3), the bias regressor (9), the
#: bias ramp's regressor (9)
N_BODY = 21
#: Gauss-Newton steps of the joint fit (attitude and first velocity) from the Wahba solution
GAUSS_NEWTON_STEPS = 3


@dataclass(frozen=True)
class InMotionOptions:
    """The aligner's noise model and limits (units in the names).

    ``sog_sigma_mps`` / ``cog_sigma_deg``: the SOG/COG record's 1-sigma (the velocity
    vector's noise is the larger of the SOG sigma and SOG x COG sigma); ``stw_sigma_mps``
    and ``current_sigma_mps``: the speed log's and the unknown water current's (a log
    velocity's noise is their hypot); ``heave_sigma_m``: a floor on every integrated pair
    (the vertical displacement nothing measures: a ship's heave); ``max_gap_s``: a longer
    gap between velocity records restarts the fit; ``max_duration_s``: the pairs kept (the
    oldest beyond it are dropped); ``history_s``: the IMU data kept to meet a late record."""

    sog_sigma_mps: float = 0.05
    cog_sigma_deg: float = 0.3
    stw_sigma_mps: float = 0.1
    current_sigma_mps: float = 0.5
    heave_sigma_m: float = 0.3
    max_gap_s: float = 5.0
    max_duration_s: float = 900.0
    history_s: float = 3.0


@dataclass(frozen=True)
class InMotionEstimate:
    """The fit at IMU time ``t_s``: ``C_bn`` (NED -> body FRD), its heading and tilt
    1-sigma (rad), ``velocity_ned_mps`` and the position (``latitude_rad``,
    ``longitude_rad``, ``height_m``) at ``t_s``, the aiding time the fit spans
    (``duration_s``), the pairs in it, the residual rms of the integrated pairs (m), the
    velocity source (``"speed_course"`` or ``"water_speed"``) and the part of the heading
    1-sigma the accelerometers' bias instability makes (rad: on a straight leg the same
    content makes the swaying-base gyrocompass's, a common error)."""

    t_s: float
    C_bn: np.ndarray
    heading_sigma_rad: float
    tilt_sigma_rad: float
    velocity_ned_mps: np.ndarray
    latitude_rad: float
    longitude_rad: float
    height_m: float
    duration_s: float
    pairs: int
    residual_rms_m: float
    velocity_source: str
    heading_drift_sigma_rad: float = 0.0

    @property
    def heading_rad(self) -> float:
        return euler_from_dcm_bn(self.C_bn)[2] % (2.0 * math.pi)

    def solution(self) -> Solution:
        """As an alignment :class:`~gyroservice.aligners.base.Solution` (no bias estimates:
        none is observed in a coarse fit)."""
        return Solution(
            METHOD,
            self.C_bn,
            math.degrees(self.heading_sigma_rad),
            math.degrees(self.tilt_sigma_rad),
            duration_s=self.duration_s,
            sigma_basis=(
                "in-motion fit: aiding velocity noise, first velocity, heave, turn-on biases, "
                "accelerometer bias instability"
            ),
            details={"pairs": self.pairs, "velocity_source": self.velocity_source},
        )


def c_ne(latitude_rad: float, longitude_rad: float) -> np.ndarray:
    """C_n^e: NED -> ECEF at the given geodetic position (rad)."""
    sl, cl = math.sin(latitude_rad), math.cos(latitude_rad)
    so, co = math.sin(longitude_rad), math.cos(longitude_rad)
    return np.array([[-sl * co, -so, -cl * co], [-sl * so, co, -cl * so], [cl, 0.0, -sl]])


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class _Velocity:
    """One velocity epoch the fit uses (NED m/s at ``t_s``, its 1-sigma, where from)."""

    t_s: float
    v_ned_mps: np.ndarray
    sigma_mps: float
    source: str


@dataclass
class _Fit:
    """The running sums of one fit from its first velocity epoch ``t_a``."""

    t_a: float
    v_a: np.ndarray
    C_en_a: np.ndarray  # C_e^n at t_a (n(a) <- e(a) = inertial)
    A_a: np.ndarray  # body-side integrals at t_a: alpha and its integral (b0)
    B_a: np.ndarray
    last: _Velocity
    last_c: np.ndarray  # C_n(t)^n(a) at the last epoch
    last_h: np.ndarray  # integrand C (w_ie x v - g) there
    last_cv: np.ndarray  # C v there
    int_h: np.ndarray = field(default_factory=lambda: np.zeros(3))  # int C(w x v - g)
    int_int_h: np.ndarray = field(default_factory=lambda: np.zeros(3))
    int_cv: np.ndarray = field(default_factory=lambda: np.zeros(3))  # int C v
    pairs_a: list[np.ndarray] = field(default_factory=list)  # body: int alpha (b0)
    pairs_b: list[np.ndarray] = field(default_factory=list)  # aiding: int beta (n(a))
    dt_s: list[float] = field(default_factory=list)  # t_k - t_a
    step_s: list[float] = field(default_factory=list)  # t_k - t_(k-1)
    sigma_v: list[float] = field(default_factory=list)  # the epoch's velocity sigma


class InMotionAligner:
    """The velocity-integration alignment (module docstring), streaming.

    ``rate_hz``: the IMU's nominal rate; ``latitude_rad`` / ``longitude_rad`` / ``height_m``:
    where the unit is believed to be until a position fix says (the configured site);
    ``gyro_bias_sigma_rad_s`` / ``accel_bias_sigma_mps2``: the turn-on biases the sigma
    allows for; ``options``: :class:`InMotionOptions`."""

    def __init__(
        self,
        rate_hz: float,
        latitude_rad: float,
        longitude_rad: float,
        height_m: float = 0.0,
        *,
        gyro_bias_sigma_rad_s: float = 0.0,
        accel_bias_sigma_mps2: float = 0.0,
        accel_bias_instability_mps2: float = 0.0,
        options: InMotionOptions | None = None,
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.options = options or InMotionOptions()
        self.site = (float(latitude_rad), float(longitude_rad), float(height_m))
        self.gyro_bias_sigma_rad_s = float(gyro_bias_sigma_rad_s)
        self.accel_bias_sigma_mps2 = float(accel_bias_sigma_mps2)
        self.accel_bias_instability_mps2 = float(accel_bias_instability_mps2)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next block is b(0), the next velocity record t_a."""
        self._q = np.array([1.0, 0.0, 0.0, 0.0])  # C_b(t)^b(0) at the last sample
        # int_0^t C_b^b0 f dt (b0), int_0^t C_b^b0 dt and int_0^t C_b^b0 tau dt (flattened):
        # the latter two carry a body-frame accelerometer bias and a bias ramp into the pairs;
        # B: their integrals over time
        self._A = np.zeros(N_BODY)
        self._B = np.zeros(N_BODY)
        self._tau_s = 0.0  # time since b(0) at the last sample
        self._t_last: float | None = None
        # the recent samples' (t, A, B) to meet a record at its own time
        self._hist: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._queue: list[AidingRecord] = []
        self._fit: _Fit | None = None
        self._fix: Position | None = None  # the latest position fix
        self._pos = self.site  # the position at the last velocity epoch (lat, lon, h)
        self._pos_t_s: float | None = None
        self.dropped = 0  # records that came too late for the IMU data kept
        self.restarts = 0  # fits restarted by a gap in the velocity records

    # ---------------------------------------------------------------- inputs
    @property
    def t_s(self) -> float | None:
        """The time of the last IMU sample taken (None: none yet)."""
        return self._t_last

    @property
    def duration_s(self) -> float:
        """The aiding time the fit spans (0 before its second velocity epoch)."""
        f = self._fit
        return 0.0 if f is None or not f.dt_s else f.dt_s[-1]

    def update(self, block: ImuBlock) -> None:
        """IMU samples (rates over each interval, stamped at its end): the body integrals,
        then the aiding records the data has reached."""
        n = len(block)
        if n == 0:
            return
        t = np.asarray(block.t_s, dtype=float)
        dt = np.empty(n)
        dt[1:] = np.diff(t)
        dt[0] = t[0] - self._t_last if self._t_last is not None else 1.0 / self.rate_hz
        nominal = 1.0 / self.rate_hz
        dt = np.where((dt > 0.0) & (dt < 10.0 * nominal), dt, nominal)
        dth = np.asarray(block.gyro_rad_s, dtype=float) * dt[:, None]
        dv = np.asarray(block.accel_mps2, dtype=float) * dt[:, None]
        q = np.vstack([self._q[None, :], quat_from_rotvec(dth)])
        q = quat_prefix_product(q, quat_mul)
        q /= np.linalg.norm(q, axis=1)[:, None]
        C_prev = quat_to_dcm(q[:-1])  # C_b(k-1)^b0 for sample k
        dv_b0 = np.einsum("nij,nj->ni", C_prev, dv + 0.5 * cross(dth, dv))
        tau = self._tau_s + np.cumsum(dt) - 0.5 * dt  # each interval's middle, since b(0)
        C_dt = C_prev * dt[:, None, None]
        inc = np.hstack([dv_b0, C_dt.reshape(n, 9), (C_dt * tau[:, None, None]).reshape(n, 9)])
        A = self._A + np.cumsum(inc, axis=0)
        A_prev = np.vstack([self._A[None, :], A[:-1]])
        B = self._B + np.cumsum(0.5 * (A + A_prev) * dt[:, None], axis=0)
        t0 = t[0] - dt[0]
        if self._t_last is None:  # the frame b(0) at the first sample's interval start
            self._hist.append((np.array([t0]), np.zeros((1, N_BODY)), np.zeros((1, N_BODY))))
        self._hist.append((t, A, B))
        while len(self._hist) > 1 and self._hist[1][0][-1] < t[-1] - self.options.history_s:
            self._hist.popleft()
        self._q, self._A, self._B, self._t_last = q[-1], A[-1], B[-1], float(t[-1])
        self._tau_s += float(np.sum(dt))
        self._drain()

    def aid(self, record: AidingRecord) -> None:
        """An aiding record (IMU clock): used when the IMU data has reached its time."""
        self._queue.append(record)
        if self._t_last is not None:
            self._drain()

    def _drain(self) -> None:
        assert self._t_last is not None
        now = self._t_last
        ready = sorted((r for r in self._queue if r.t_s <= now), key=lambda r: r.t_s)
        self._queue = [r for r in self._queue if r.t_s > now]
        for r in ready:
            self._take(r)

    def _body_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(alpha, int alpha) at ``t_s`` (each with the bias columns) interpolated in the kept
        samples, None if too old."""
        if not self._hist or t_s < self._hist[0][0][0]:
            return None
        t = np.concatenate([h[0] for h in self._hist])
        A = np.concatenate([h[1] for h in self._hist])
        B = np.concatenate([h[2] for h in self._hist])
        return (
            np.array([np.interp(t_s, t, A[:, i]) for i in range(N_BODY)]),
            np.array([np.interp(t_s, t, B[:, i]) for i in range(N_BODY)]),
        )

    def _take(self, r: AidingRecord) -> None:
        o = self.options
        if isinstance(r, Position):
            self._fix = r
            return
        if isinstance(r, SpeedCourse):
            v = np.array([r.sog_mps * math.cos(r.cog_rad), r.sog_mps * math.sin(r.cog_rad), 0.0])
            sigma = max(o.sog_sigma_mps, r.sog_mps * o.cog_sigma_deg * RAD_PER_DEG)
            epoch = _Velocity(r.t_s, v, sigma, "speed_course")
        elif isinstance(r, WaterSpeed):
            f = self._fit
            if f is not None and f.last.source == "speed_course" and r.t_s - f.last.t_s < o.max_gap_s:
                return  # SOG/COG comes: the log is not needed
            est = self.estimate()
            if est is None:
                return  # the log's velocity needs a heading: none yet
            fore = est.C_bn.T[:, 0]
            fore_h = np.array([fore[0], fore[1], 0.0])
            nrm = float(np.linalg.norm(fore_h))
            if nrm < 0.5:
                return
            v = r.stw_mps * fore_h / nrm
            sigma = math.hypot(o.stw_sigma_mps, o.current_sigma_mps)
            epoch = _Velocity(r.t_s, v, sigma, "water_speed")
        else:  # pragma: no cover - the records are a closed union
            return
        body = self._body_at(epoch.t_s)
        if body is None:
            self.dropped += 1
            return
        self._epoch(epoch, *body)

    def _position_at(self, t_s: float, v_ned_mps: np.ndarray) -> tuple[float, float, float]:
        """Where the unit is at ``t_s``: the latest fix carried with the velocity, else the
        last epoch's position carried with it (the site before any)."""
        fx = self._fix
        if fx is not None and (self._pos_t_s is None or fx.t_s >= self._pos_t_s):
            lat, lon = fx.latitude_rad, fx.longitude_rad
            h = fx.height_m if fx.height_m is not None else self.site[2]
            t0 = fx.t_s
        else:
            lat, lon, h = self._pos
            t0 = self._pos_t_s if self._pos_t_s is not None else t_s
        dt = t_s - t0
        rm, rn = radii_m(lat)
        lat2 = lat + v_ned_mps[0] * dt / (rm + h)
        lon2 = lon + v_ned_mps[1] * dt / ((rn + h) * math.cos(lat))
        return lat2, lon2, h

    def _epoch(self, e: _Velocity, A: np.ndarray, B: np.ndarray) -> None:
        o = self.options
        f = self._fit
        if f is not None and (e.t_s <= f.last.t_s or e.t_s - f.last.t_s > o.max_gap_s):
            if e.t_s <= f.last.t_s:
                return  # a repeat or out of order: the first one counts
            self.restarts += 1
            f = self._fit = None
        pos = self._position_at(e.t_s, e.v_ned_mps if f is None else 0.5 * (e.v_ned_mps + f.last.v_ned_mps))
        self._pos, self._pos_t_s = pos, e.t_s
        lat, lon, h = pos
        C_en = c_ne(lat, lon).T
        C = np.eye(3) if f is None else f.C_en_a @ _rot_z(OMEGA_IE_RAD_S * (e.t_s - f.t_a)) @ C_en.T
        w_ie = OMEGA_IE_RAD_S * np.array([math.cos(lat), 0.0, -math.sin(lat)])
        g_n = np.array([0.0, 0.0, normal_gravity_mps2(lat, h)])
        hk = C @ (cross(w_ie, e.v_ned_mps) - g_n)
        Cv = C @ e.v_ned_mps
        if f is None:
            self._fit = _Fit(e.t_s, e.v_ned_mps.copy(), C_en, A, B, e, C, hk, Cv)
            return
        step = e.t_s - f.last.t_s
        int_h_new = f.int_h + 0.5 * (f.last_h + hk) * step
        f.int_int_h = f.int_int_h + 0.5 * (f.int_h + int_h_new) * step
        f.int_h = int_h_new
        f.int_cv = f.int_cv + 0.5 * (f.last_cv + Cv) * step
        dt_a = e.t_s - f.t_a
        f.last, f.last_c, f.last_h, f.last_cv = e, C, hk, Cv
        f.pairs_a.append(B - f.B_a - f.A_a * dt_a)
        f.pairs_b.append(f.int_cv - f.v_a * dt_a + f.int_int_h)
        f.dt_s.append(dt_a)
        f.step_s.append(step)
        f.sigma_v.append(e.sigma_mps)
        if dt_a > o.max_duration_s:  # keep the newest pairs
            for lst in (f.pairs_a, f.pairs_b, f.dt_s, f.step_s, f.sigma_v):
                del lst[0]

    # ---------------------------------------------------------------- the fit
    def estimate(self) -> InMotionEstimate | None:
        """The attitude at the last IMU sample and its sigmas, or None before two pairs
        (or when their vectors are parallel to rounding)."""
        f = self._fit
        if f is None or len(f.pairs_a) < 2 or self._t_last is None:
            return None
        a = np.asarray(f.pairs_b)  # n(a)
        pa = np.asarray(f.pairs_a)
        b = pa[:, :3]  # b(0)
        G = pa[:, 3:12].reshape(-1, 3, 3)  # the accelerometer bias's regressor (b(0) <- body)
        G_ramp = pa[:, 12:].reshape(-1, 3, 3)  # a bias ramp's (per s)
        dt = np.asarray(f.dt_s)
        steps = np.asarray(f.step_s)
        sv = np.asarray(f.sigma_v)
        o = self.options
        var_k = (sv**2) * steps * dt + o.heave_sigma_m**2  # the pair's own noise (m^2)
        w = 1.0 / var_k
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            rot, _ = Rotation.align_vectors(a, b, weights=w)
        R = rot.as_matrix()  # b(0) -> n(a)
        # Gauss-Newton from the Wahba solution, with the first record's velocity error (common
        # to every pair, x dt_k) and, with a prior of the turn-on sigma, the accelerometer
        # bias in body axes (a turn carries it to another b(0) direction: unmodelled, it
        # reads as a heading error on the next straight leg)
        sb = self.accel_bias_sigma_mps2
        n_p = 9 if sb > 0.0 else 6
        prior = np.zeros((n_p, n_p))
        if sb > 0.0:
            prior[6:, 6:] = np.eye(3) / sb**2
        dva = np.zeros(3)
        ba = np.zeros(3)
        H = np.zeros((len(dt), 3, n_p))
        H[:, :, 3:6] = dt[:, None, None] * np.eye(3)
        for _ in range(GAUSS_NEWTON_STEPS):
            u = (b - np.einsum("nij,j->ni", G, ba)) @ R.T
            H[:, :, :3] = -skew_n(u)
            if sb > 0.0:
                H[:, :, 6:] = -np.einsum("ij,njk->nik", R, G)
            r = a - dt[:, None] * dva - u
            N = np.einsum("n,nki,nkj->ij", w, H, H) + prior
            rhs = np.einsum("n,nki,nk->i", w, H, r)
            if sb > 0.0:
                rhs[6:] -= ba / sb**2
            try:
                p = np.linalg.solve(N, rhs)
            except np.linalg.LinAlgError:
                return None
            R = exp_so3(p[:3]) @ R
            dva = dva + p[3:6]
            if sb > 0.0:
                ba = ba + p[6:]
        u = (b - np.einsum("nij,j->ni", G, ba)) @ R.T
        H[:, :, :3] = -skew_n(u)
        if sb > 0.0:
            H[:, :, 6:] = -np.einsum("ij,njk->nik", R, G)
        cov = self._covariance(H, w, dt, steps, sv, prior)
        if cov is None:
            return None
        drift = self._drift_covariance(H, w, prior, np.einsum("ij,njk->nik", R, G_ramp), float(dt[-1]))
        cov = cov + drift
        a = a - dt[:, None] * dva
        resid = a - u
        rms = float(np.sqrt(np.mean(np.sum(resid**2, axis=1))))
        # the attitude now: C_b(t)^n(t) = C_n(a)^n(t) R C_b(t)^b0, the frame carried to t
        lat, lon, h = self._pos
        t = self._t_last
        C_an = (f.C_en_a @ _rot_z(OMEGA_IE_RAD_S * (t - f.t_a)) @ c_ne(lat, lon)).T  # n(a) -> n(t)
        C_b_b0 = quat_to_dcm(self._q[None, :])[0]
        C_nb = C_an @ R @ C_b_b0
        # the velocity now: the last record's, carried by the specific force and gravity
        A_last = self._body_at(f.last.t_s)
        v = f.last.v_ned_mps.copy()
        if A_last is not None:
            g_n = np.array([0.0, 0.0, normal_gravity_mps2(lat, h)])
            v = v + C_an @ R @ (self._A[:3] - A_last[0][:3]) + g_n * (t - f.last.t_s)
        pos = self._position_at(t, v)
        heading_var = float(cov[2, 2])
        drift_var = float(drift[2, 2])
        tilt_var = float(max(cov[0, 0], cov[1, 1]))
        return InMotionEstimate(
            t,
            C_nb.T,
            math.sqrt(max(heading_var, 0.0)),
            math.sqrt(max(tilt_var, 0.0)),
            v,
            pos[0],
            pos[1],
            pos[2],
            float(dt[-1]),
            len(dt),
            rms,
            f.last.source,
            math.sqrt(max(drift_var, 0.0)),
        )

    def _drift_covariance(
        self, H: np.ndarray, w: np.ndarray, prior: np.ndarray, RG_ramp: np.ndarray, span_s: float
    ) -> np.ndarray:
        """The rotation error's covariance (n(a), rad^2) from the accelerometers' bias
        instability over the fit's span (``span_s``), to first order: a flicker (1/f) drift
        of Allan floor B is, for the t^3 content that a heading error makes of the pairs, a
        ramp of 1-sigma 6 kappa B / T per body axis (kappa^2: the flicker's t^3 variance per
        unit floor, gyroservice.aligners.sway_model.accel_flicker_heading_var_rad2, where the
        same content reads as the swaying-base gyrocompass's heading), not estimated: its
        pairs' error R G_ramp_k r (``RG_ramp``: n(a) <- body, per m/s^3) through the fit's
        gain. Zero without an instability."""
        B = self.accel_bias_instability_mps2
        if not B > 0.0 or not span_s > 0.0:
            return np.zeros((3, 3))
        lat, _lon, h = self._pos
        # the ramp's variance from the flicker's heading variance: r t^3 / 6 against
        # g W cos L psi t^3 / 6
        gw = normal_gravity_mps2(lat, h) * OMEGA_IE_RAD_S * max(abs(math.cos(lat)), 1e-12)
        site = Site(lat, 0.0, h)
        var_ramp = accel_flicker_heading_var_rad2(B, 0.0, site, span_s) * gw**2
        N = np.einsum("n,nki,nkj->ij", w, H, H) + prior
        M = np.linalg.solve(N, np.einsum("n,nki,nkj->ij", w, H, RG_ramp))[:3]
        return var_ramp * (M @ M.T)

    def _covariance(
        self,
        H: np.ndarray,
        w: np.ndarray,
        dt: np.ndarray,
        steps: np.ndarray,
        sv: np.ndarray,
        prior: np.ndarray,
    ) -> np.ndarray | None:
        """The rotation error's covariance (n(a), rad^2) to first order. The fit solves
        H p = e in weighted least squares with a prior on the accelerometer bias, p =
        (rotation error, first-velocity error[, bias]), H_k = [-[u_k x], dt_k I[, -R G_k]]:
        p = N^-1 (sum_k w_k H_k^T e_k + P^-1 e_prior), N = sum_k w_k H_k^T H_k + P^-1.
        e_k: the heave floor (independent), the velocity noise integrated (a random walk:
        step j's noise enters every later pair), the gyro bias (the body frame turning:
        common, -dt_k / 3 [u_k x]); the prior's error: the bias's turn-on sigma."""
        N = np.einsum("n,nki,nkj->ij", w, H, H) + prior
        if not np.all(np.isfinite(N)) or np.linalg.cond(N) > 1e14:
            return None
        Ni = np.linalg.inv(N)
        WH = w[:, None, None] * np.transpose(H, (0, 2, 1))  # (n, p, 3): w_k H_k^T
        o = self.options
        cov = Ni @ np.einsum("n,nki,nkj->ij", w * w * o.heave_sigma_m**2, H, H) @ Ni
        suffix = np.cumsum(WH[::-1], axis=0)[::-1]
        S = np.einsum("ij,njk->nik", Ni, suffix) * (steps * sv)[:, None, None]
        cov += np.einsum("nij,nkj->ik", S, S)
        cov += Ni @ prior @ Ni
        if self.gyro_bias_sigma_rad_s > 0.0:
            M = Ni @ np.einsum("nij,njk->ik", WH, H[:, :, :3] * (dt / 3.0)[:, None, None])
            cov += self.gyro_bias_sigma_rad_s**2 * (M @ M.T)
        return cov[:3, :3]
