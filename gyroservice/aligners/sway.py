"""Method ``sway``: north finding on a swaying base (moored ship, idling vehicle, mast).

1. Strapdown integration at the IMU rate in the start body frame b0, from the
   increments (block rates times the sample interval), coning- and
   sculling-corrected (:mod:`gyroservice.strapdown`).
2. Coarse, in the inertial frame n0 (PSINS ``aligni0``; Wu & Pan 2013): once per
   epoch (1 s) the position integral A(t_k) (b0) and gravity's G2(t_k) (n0) enter
   running sums; C_b0^n0 solves Wahba's problem on them with the unknown initial
   velocity and position projected out (:mod:`.sway_model`).
3. Fine: once the coarse heading is good enough to linearise about, an error-state
   Kalman filter on the n0 mechanisation with the hull's position as the measurement
   and its displacement, per local axis, as a band-pass process at the period and
   RMS the coarse residuals show (:mod:`.sway_filter`). The epochs before the start
   (at most ``max_coarse_s``) are kept and replayed through the filter when it
   starts, so it sees the whole window. Until it starts, ``solution()`` answers from
   the filter over those epochs re-linearised about its own result (``_iterated_start``)
   when that settles, else from the coarse fit.
4. The solution is the attitude at the latest sample: C_b^n(t) = C_n0^n(t) C_b0^n0
   C_b^b0(t); heading, roll and pitch follow the sway.

Memory is O(1) in the number of samples: the integrator's state, the running sums,
the filter and at most ``coarse_s / epoch_s`` epoch records.

Rates in the block are taken as the mean over the sample interval (a delta-mode
driver's increment divided by dt: exact). With ``sampling="rate"`` they are read as
instantaneous rates at the sample times, and the increments come from the trapezoid
rule.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated, Any, Literal, TYPE_CHECKING

import numpy as np
from pydantic import model_validator

from ..ranges import Bounded
from ..constants import MPS2_PER_UG, RAD_S_PER_DPH
from ..earth import Site
from ..samples import ImuBlock
from ..errors import AlignmentError
from .base import SWAYING_OK, Aligner, AlignerOptions, Solution
from .sway_filter import DISP, EPS, NAB, PSI, FilterNoise, SwayFilter
from .sway_model import GravityIntegrals, WahbaSums, accel_flicker_heading_var_rad2, c_n0_n
from ..quat import log_so3, quat_to_dcm
from ..strapdown import BodyFrameIntegrator, major_interval

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile

#: Used when no sensor profile is given (FOG class; the sigma basis says so).
DEFAULT_NOISE = {"gyro_arw_dpsh": 0.001, "accel_vrw_ug_sqrt_hz": 10.0,
                 "gyro_bias_dph": 0.02, "accel_bias_ug": 50.0,
                 "gyro_bias_instability_dph": 0.005, "accel_bias_instability_ug": 10.0}
#: The bias-instability drift as a random walk with var(b(t+T) - b(t)) = 2 B^2 at T = 120 s (the
#: reference the 12-state fine filter used before it became a constant-state filter).
BIAS_DRIFT_REF_S = 120.0
#: The coarse fit's residuals (the hull's sway) are correlated over many epochs: its
#: white-residual heading sigma is multiplied by this before it is believed.
COARSE_SIGMA_INFLATION = 3.0
#: The filter starts when the coarse heading moved by less than this times ``start_sigma_deg``
#: since half the window: its linearisation holds for a few degrees of initial error, not for
#: the tens a short fit pulled by a surge can have (a start at 30 s regardless diverged).
START_DRIFT_FACTOR = 4.0
#: The displacement model's period is measured from the coarse residuals, within these (s).
DISPLACEMENT_PERIOD_RANGE_S = (2.0, 120.0)
#: Fourth differences of white noise have 70 times its variance; of a sway of period P
#: only (2 pi dt / P)^4 of the motion's: the white noise is measured under sway.
_D4_GAIN = 70.0
#: Before the coarse gate passes, solution() answers from the filter over the window, re-linearised
#: about its own heading up to this many times (a few for a coarse fit a surge pulled degrees off)
ITERATIONS = 10
#: ... if its normalised innovations stay below this on every axis (a displacement model measured
#: over too few of its periods diverges: NIS of 5-60 on a 40 s surge at 60 s)
PROVISIONAL_NIS_MAX = 3.0
#: The white noise measured at the sample rate (4th differences) is the sensor's only if nothing
#: else is there at high frequency; on a real base it also holds engine vibration, rocking faster
#: than an epoch and count quantisation, none of which accumulates into the 1 s epochs the
#: filter sees. A bank of filters runs with the measured excess over the floor (profile or
#: default) scaled by 1, 1/NOISE_SCALE_STEP, 1/NOISE_SCALE_STEP^2, ... down to the floor, and
#: the answer is the first (the noisiest) whose innovations are not far smaller than it predicts
#: (the largest per-axis NIS mean at least NIS_CONSISTENT): the white noise in the band of the
#: epochs, as the innovations measure it (docs/design/alignment.md, "Sigma").
NOISE_SCALE_STEP = 2.0
NIS_CONSISTENT = 0.5
#: The position innovations see the accelerometers' white noise but hardly the gyros' (a
#: measured ARW 90x the default moved their NIS by 25 %), so the gyro's measured noise is
#: scaled with the bank only when it is not white itself: D2 / D1, its squared density at twice
#: the sample interval over that at the interval, outside [WHITE_RATIO_MIN, WHITE_RATIO_MAX]
#: (white noise: 1 +- 0.05 over a minute at 100 Hz; vibration above a quarter of the sample
#: rate and carried counts, whose integral does not grow, 1/2 or less; lines or motion below it
#: more than 1; the laser-gyro recording 0.42, engine lines at 13-46 Hz 0.67, at 15-46 Hz with
#: rocking 4.9, a gyro 10x the default's white noise with counts 0.77). A gyro whose noise is
#: white keeps its measured ARW (never below the floor).
WHITE_RATIO_MIN = 0.7
WHITE_RATIO_MAX = 1.4
#: ... at most this many hypotheses (the smallest scale is then the floor itself)
NOISE_BANK_MAX = 12
#: ... and, after this many filter epochs, only the chosen one and its two neighbours run on
NOISE_BANK_PRUNE_EPOCHS = 60


#: Sub-epoch displacement: the positions at the integrator's major intervals are cut into
#: chunks of one epoch, a cubic in time (gravity's integral, the initial velocity and the
#: Earth's turn of gravity over an epoch) is fitted to each, and the residuals' covariance is
#: the displacement faster than the epochs (a vehicle's 1-3 Hz rocking heave), which the
#: epochs' ends sample as white noise. A sway of period P leaves (2 pi epoch / P)^4 / 2000 of
#: its size in the residual (8 s heave of 0.3 m: 20 um), below the filter's 0.1 mm. The part the
#: accelerometers' white noise leaves there is taken out (the filter has it), and the rest is
#: used only where it is larger than that 0.1 mm allowance.
_SUB_EPOCH_POLY = 4  # coefficients of the cubic


class _SubEpochDisplacement:
    """Running covariance (b0, m^2) of the position's residuals about a cubic over each
    chunk of ``w`` major intervals (O(w) memory)."""

    def __init__(self, w: int, chunk_s: float) -> None:
        self.w = w
        self.buf = np.zeros((0, 3))
        self.S = np.zeros((3, 3))
        self.dof = 0
        self.white_gain_s3 = 0.0
        if w > _SUB_EPOCH_POLY:
            x = np.linspace(-1.0, 1.0, w)
            V = np.vander(x, _SUB_EPOCH_POLY)
            self.proj: np.ndarray | None = np.eye(w) - V @ np.linalg.pinv(V)
            # what the accelerometers' white noise (density 1) leaves in the residuals: the
            # position is its double integral, cov(p(s), p(t)) = s^2 (3 t - s) / 6 for s <= t
            t = (np.arange(w) + 1.0) * chunk_s / w
            lo, hi = np.minimum.outer(t, t), np.maximum.outer(t, t)
            K = lo**2 * (3.0 * hi - lo) / 6.0
            self.white_gain_s3 = float(np.trace(self.proj @ K @ self.proj.T)) / (w - _SUB_EPOCH_POLY)
        else:
            self.proj = None

    def add(self, pos_b0: np.ndarray) -> None:
        if self.proj is None or not len(pos_b0):
            return
        buf = np.vstack([self.buf, pos_b0])
        k = len(buf) // self.w
        if k:
            chunks = buf[:k * self.w].reshape(k, self.w, 3)
            chunks = chunks - chunks[:, :1, :]  # the chunk's own origin: small numbers for the fit
            r = np.einsum("ij,kjc->kic", self.proj, chunks)
            self.S += np.einsum("kia,kib->ab", r, r)
            self.dof += k * (self.w - _SUB_EPOCH_POLY)
        self.buf = buf[k * self.w:].copy()

    @property
    def cov_b0_m2(self) -> np.ndarray:
        return self.S / self.dof if self.dof else np.zeros((3, 3))


def _triple(x: Any) -> tuple[float, float, float]:
    a, b, c = (float(v) for v in x)
    return a, b, c


class _Epochs:
    """Cuts the per-sample integrals into epochs of ``m`` samples (O(1) carry)."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.count = 0  # samples in the open epoch
        self.c_sum = np.zeros((3, 3))

    def cut(self, t_end: np.ndarray, out: dict[str, Any], minor_per_major: int) -> list[dict[str, Any]]:
        """``out``: the integrator's rows (major intervals of ``minor_per_major`` samples,
        a divisor of ``m``) completed over samples ending at ``t_end``."""
        n = len(out["end"])
        pos = self.count + minor_per_major * np.arange(1, n + 1)
        ends = np.nonzero(pos % self.m == 0)[0]
        c_cum = np.cumsum(out["C_sum"], axis=0) + self.c_sum
        epochs = []
        prev = None
        for i in ends:
            c_tot = c_cum[i] - (c_cum[prev] if prev is not None else 0.0)
            epochs.append({"t": float(t_end[out["end"][i]]), "vel": out["vel_b0"][i].copy(),
                           "pos": out["pos_b0"][i].copy(), "C_mean": c_tot / self.m})
            prev = i
        if len(ends):
            self.c_sum = c_cum[-1] - c_cum[ends[-1]]
        elif n:
            self.c_sum = c_cum[-1]
        self.count = int((self.count + minor_per_major * n) % self.m)
        return epochs


class SwayOptions(AlignerOptions):
    """``[alignment.sway]``."""

    #: epoch of the coarse sums and of the filter's measurements, s
    epoch_s: Annotated[float, Bounded(0.01, 60, "s")] = 1.0
    #: coarse stage length before the Kalman filter starts, s (at least 4 epochs)
    coarse_s: Annotated[float, Bounded(0.04, 86_400, "s")] = 20.0
    #: the coarse sums stop growing after this, s
    max_coarse_s: Annotated[float, Bounded(1, 86_400, "s")] = 600.0
    #: the filter starts once the coarse heading sigma is below this (and the coarse heading
    #: moved by less than START_DRIFT_FACTOR times it since half the window), deg
    start_sigma_deg: Annotated[float, Bounded(1e-3, 90, "deg")] = 2.0
    #: "increment": rates are means over the sample interval; "rate": instantaneous
    sampling: Literal["increment", "rate"] = "increment"
    #: damping ratio of the filter's displacement model (a band-pass resonator at the
    #: displacement's measured period; docs/design/alignment.md, "Fine")
    displacement_damping: Annotated[float, Bounded(0.01, 1.0)] = 0.15

    @model_validator(mode="after")
    def _coarse_epochs(self) -> SwayOptions:
        if self.coarse_s < 4 * self.epoch_s:
            raise ValueError(f"coarse_s: must be at least 4 epochs (4 x epoch_s = {4 * self.epoch_s:g} s), "
                             f"got {self.coarse_s:g}")
        return self


class SwayAligner(Aligner):
    """Inertial-frame coarse alignment plus a zero-displacement Kalman filter."""

    name = "sway"
    Options = SwayOptions
    needs = SWAYING_OK
    attitude_at_latest_sample = True

    def __init__(self, site: Site, profile: SensorProfile | None = None, options: SwayOptions | None = None) -> None:
        o: SwayOptions = self.checked_options(options)
        self.epoch_s, self.coarse_s, self.sampling = float(o.epoch_s), float(o.coarse_s), o.sampling
        self.max_coarse_s, self.start_sigma_rad = float(o.max_coarse_s), np.radians(o.start_sigma_deg)
        self.displacement_damping = float(o.displacement_damping)
        super().__init__(site, profile, o)

    def reset(self) -> None:
        self.integ = BodyFrameIntegrator()
        self.grav = GravityIntegrals(self.site)
        self.sums = WahbaSums()
        self.filter: SwayFilter | None = None  # the bank's first (measured-noise) filter
        self.bank: list[SwayFilter] = []  # the noise hypotheses, noisiest first (NOISE_SCALE_STEP)
        self.pending: list[dict[str, Any]] = []  # epochs before the filter starts (bounded by coarse_s)
        self._provisional: tuple[int, SwayFilter | None] | None = None  # (sums.n, filter) of the last iterated start
        self.epochs: _Epochs | None = None
        self.t_start: float | None = None
        self.t_prev: float | None = None
        self.last_rates: np.ndarray | None = None  # (2, 3) gyro, accel of the previous sample
        self.displacement_model: dict[str, Any] = {}  # set when the filter starts
        self.tail: np.ndarray | None = None  # last 4 samples for the 4th differences
        self.sub_epoch: _SubEpochDisplacement | None = None
        self.d4 = np.zeros(2)
        self.d4_n = 0
        # the same at twice the sample interval (means of sample pairs): white noise has the same
        # density there, noise that does not accumulate (vibration, counts) half of it or less
        self.pair_left: np.ndarray | None = None  # a sample waiting for its pair
        self.tail2: np.ndarray | None = None
        self.d4_2 = np.zeros(2)
        self.d4_2_n = 0
        self.n = 0
        self.invalid = 0
        self.C_last = np.eye(3)
        self.t_last = 0.0

    @property
    def samples(self) -> int:
        return self.n

    # ---------------------------------------------------------------- input
    def update(self, block: ImuBlock) -> None:
        if len(block) == 0:
            return
        if self.t_prev is None and len(block) < 2:
            raise AlignmentError("sway: the first block needs at least 2 samples (to know the sample interval)")
        g, a = block.gyro_rad_s.copy(), block.accel_mps2.copy()
        bad = ~block.valid
        if bad.any():  # hold the last valid sample across a flagged one
            self.invalid += int(bad.sum())
            for arr, k in ((g, 0), (a, 1)):
                idx = np.where(bad, 0, np.arange(len(arr)))
                np.maximum.accumulate(idx, out=idx)
                held = arr[idx]
                if self.last_rates is not None:
                    first_good = np.argmax(~bad) if (~bad).any() else len(arr)
                    held[:first_good] = self.last_rates[k]
                arr[:] = held
        t = block.t_s
        if self.t_prev is None:
            dt0 = float(np.median(np.diff(t[: min(len(t), 1000)])))
            self.t_prev = float(t[0]) - dt0
            self.t_start = self.t_prev
            self.epochs = _Epochs(max(1, int(round(self.epoch_s / dt0))))
            self.integ = BodyFrameIntegrator(major_interval(self.epochs.m, dt0))
            self.sub_epoch = _SubEpochDisplacement(self.epochs.m // self.integ.m, self.epochs.m * dt0)
        dt = np.diff(np.concatenate([[self.t_prev], t]))
        if not (dt > 0).all():
            raise AlignmentError("sway: sample times must increase")
        self._noise_moments(g, a)
        if self.sampling == "rate":
            pg = self.last_rates[0] if self.last_rates is not None else g[0]
            pa = self.last_rates[1] if self.last_rates is not None else a[0]
            dth = 0.5 * (g + np.vstack([pg, g[:-1]])) * dt[:, None]
            dv = 0.5 * (a + np.vstack([pa, a[:-1]])) * dt[:, None]
        else:
            dth, dv = g * dt[:, None], a * dt[:, None]
        out = self.integ.integrate(dth, dv, dt)
        assert self.sub_epoch is not None  # made with the integrator
        self.sub_epoch.add(out["pos_b0"])
        self.last_rates = np.vstack([g[-1], a[-1]])
        self.t_prev = float(t[-1])
        self.n += len(t)
        assert self.t_start is not None and self.epochs is not None  # set with t_prev above
        self.t_last = float(t[-1]) - self.t_start
        self.C_last = quat_to_dcm(self.integ.q[None, :])[0]
        for ep in self.epochs.cut(t - self.t_start, out, self.integ.m):
            self._epoch(ep)

    def _noise_moments(self, g: np.ndarray, a: np.ndarray) -> None:
        k = 0 if self.tail is None else len(self.tail)
        x = np.empty((k + len(g), 6))
        if k:
            x[:k] = self.tail
        x[k:, :3], x[k:, 3:] = g, a
        if len(x) >= 5:
            d4 = np.diff(x, 4, axis=0)
            ss = np.einsum("ij,ij->j", d4, d4)
            self.d4 += np.array([ss[:3].sum(), ss[3:].sum()]) / 3.0
            self.d4_n += len(d4)
        self.tail = x[-4:].copy()
        # pairs
        y = x[k:] if self.pair_left is None else np.vstack([self.pair_left, x[k:]])
        npair = len(y) // 2
        self.pair_left = y[2 * npair:].copy() if len(y) % 2 else None
        if npair:
            pm = 0.5 * (y[0:2 * npair:2] + y[1:2 * npair:2])
            z = pm if self.tail2 is None else np.vstack([self.tail2, pm])
            if len(z) >= 5:
                d4b = np.diff(z, 4, axis=0)
                ss2 = np.einsum("ij,ij->j", d4b, d4b)
                self.d4_2 += np.array([ss2[:3].sum(), ss2[3:].sum()]) / 3.0
                self.d4_2_n += len(d4b)
            self.tail2 = z[-4:].copy()

    def _epoch(self, ep: dict[str, Any]) -> None:
        g1, g2 = self.grav.at(ep["t"])
        ep["g1"], ep["g2"] = g1, g2  # for the filter step (it starts from this epoch)
        self.sums.add_one(ep["t"], ep["pos"], -g2)
        if self.filter is not None:
            for kf in self.bank:
                assert kf.prev_epoch is not None  # _start_bank sets it
                kf.prev_epoch = self._filter_step(kf, kf.prev_epoch, ep)
            self._prune_bank()
        else:
            self.pending.append(ep)
            if ep["t"] >= self.coarse_s and (self._coarse_converged(ep) or ep["t"] >= self.max_coarse_s):
                self.bank = self._start_bank()
                self.filter = self.bank[0]
                self.pending = []

    # ---------------------------------------------------------------- stages
    def white_noise(self) -> tuple[float, float]:
        """Measured white noise densities (gyro rad/sqrt(s), accel m/s/sqrt(s)) from
        the 4th differences of the rates, or 0 before there are any."""
        if self.d4_n == 0 or self.n < 2:
            return 0.0, 0.0
        dt = self.t_last / self.n
        var = self.d4 / (self.d4_n * _D4_GAIN)
        return float(np.sqrt(var[0] * dt)), float(np.sqrt(var[1] * dt))

    def density_ratio(self) -> tuple[float, float]:
        """D2 / D1 (gyro, accel): the squared white-noise density measured at twice the sample
        interval over that at the interval (white noise: 1; vibration and carried counts, whose
        integral does not grow: 1/2 or less; 1 before there are any)."""
        if self.d4_n == 0 or self.d4_2_n == 0:
            return 1.0, 1.0
        r = (self.d4_2 / self.d4_2_n * 2.0) / np.maximum(self.d4 / self.d4_n, 1e-300)
        return float(r[0]), float(r[1])

    def gyro_noise_white(self) -> bool:
        """Whether the gyros' measured high-rate noise looks white (WHITE_RATIO_MIN)."""
        return WHITE_RATIO_MIN <= self.density_ratio()[0] <= WHITE_RATIO_MAX

    def _noise_floor(self) -> tuple[float, float]:
        """White noise densities (gyro rad/sqrt(s), accel m/s/sqrt(s)) believed without
        measuring: the profile's, else the FOG-class default."""
        if self.profile is not None:
            return float(self.profile.gyro_arw_rad_sqrt_s), float(self.profile.accel_vrw_mps_sqrt_s)
        dn = DEFAULT_NOISE
        return dn["gyro_arw_dpsh"] * np.pi / 180.0 / 60.0, dn["accel_vrw_ug_sqrt_hz"] * MPS2_PER_UG

    def noise_scales(self) -> list[float]:
        """The factors on the measured high-rate white noise of the bank's hypotheses,
        noisiest first: 1, 1/NOISE_SCALE_STEP, ... until both densities are at the floor
        (one hypothesis, the larger of the two as before, when the measured noise is within
        NOISE_SCALE_STEP of the floor: white noise measured at the sample rate is the sensor's)."""
        arw, vrw = self._noise_floor()
        m_arw, m_vrw = self.white_noise()
        if self.gyro_noise_white():
            m_arw = 0.0  # white: kept as measured by every hypothesis, not a reason for a bank
        ratio = max(m_arw / arw if arw > 0 else 0.0, m_vrw / vrw if vrw > 0 else 0.0)
        if not ratio > NOISE_SCALE_STEP:
            return [1.0]
        k = min(int(np.ceil(np.log(ratio) / np.log(NOISE_SCALE_STEP))), NOISE_BANK_MAX - 1)
        return [NOISE_SCALE_STEP ** -j for j in range(k + 1)]

    def sub_epoch_displacement_n0_m2(self, C_b0n0: np.ndarray, vrw_mps_sqrt_s: float = 0.0) -> np.ndarray:
        """Covariance (n0, m^2) of the displacement faster than the epochs
        (:class:`_SubEpochDisplacement`), less what white accelerometer noise of density
        ``vrw_mps_sqrt_s`` leaves there (the filter has that already), clipped at 0."""
        if self.sub_epoch is None:
            return np.zeros((3, 3))
        cov = self.sub_epoch.cov_b0_m2
        out = C_b0n0 @ cov @ C_b0n0.T
        out = 0.5 * (out + out.T)
        lam, vec = np.linalg.eigh(out)
        lam = np.clip(lam - self.sub_epoch.white_gain_s3 * vrw_mps_sqrt_s**2, 0.0, None)
        return (vec * lam) @ vec.T

    def _noise(self, displacement_sigma_m: Any, heading_prior_rad: float,
               displacement_period_s: Any, noise_scale: float = 1.0) -> tuple[FilterNoise, str]:
        d = np.pi / 180.0
        p = self.profile
        if p is not None:
            arw, vrw = p.gyro_arw_rad_sqrt_s, p.accel_vrw_mps_sqrt_s
            bg, ba = p.gyro_bias_sigma_rad_s, p.accel_bias_sigma_mps2
            big = float(p.gyro_bias_instability_rad_s)
            bia = float(p.accel_bias_instability_mps2)
            basis = "filter covariance: measured noise + sensor-profile biases"
        else:
            dn = DEFAULT_NOISE
            arw, vrw = dn["gyro_arw_dpsh"] * d / 60.0, dn["accel_vrw_ug_sqrt_hz"] * MPS2_PER_UG
            bg, ba = dn["gyro_bias_dph"] * RAD_S_PER_DPH, dn["accel_bias_ug"] * MPS2_PER_UG
            big, ba_i = dn["gyro_bias_instability_dph"] * RAD_S_PER_DPH, dn["accel_bias_instability_ug"] * MPS2_PER_UG
            bia = ba_i
            basis = "filter covariance: measured noise + assumed FOG-class biases (no sensor profile)"
        m_arw, m_vrw = self.white_noise()
        m_vrw *= noise_scale
        if not self.gyro_noise_white():
            m_arw *= noise_scale
        if noise_scale < 1.0:
            basis = basis.replace("measured noise", f"measured noise (high-rate white noise x {noise_scale:.3g}, "
                                                    "as the innovations show it)")
        noise = FilterNoise(
            gyro_arw_rad_sqrt_s=max(arw, m_arw), accel_vrw_mps_sqrt_s=max(vrw, m_vrw),
            gyro_bias_sigma_rad_s=float(np.hypot(bg, big)), accel_bias_sigma_mps2=float(np.hypot(ba, bia)),
            gyro_bias_drift_rad_s_sqrt_s=big * np.sqrt(2.0 / BIAS_DRIFT_REF_S),
            accel_bias_drift_mps2_sqrt_s=bia * np.sqrt(2.0 / BIAS_DRIFT_REF_S),
            displacement_sigma_m=_triple(displacement_sigma_m), sway_period_s=_triple(displacement_period_s),
            sway_damping=self.displacement_damping,
            heading_prior_rad=float(heading_prior_rad))
        return noise, basis

    def _coarse_converged(self, ep: dict[str, Any]) -> bool:
        """Is the coarse attitude good enough to linearise the filter about? Its heading
        sigma (white residuals, inflated) is below ``start_sigma_deg`` AND it moved by
        less than START_DRIFT_FACTOR times that since half the window: a surge of
        decimetres is absorbed into heading by a short fit (small residuals, wrong
        heading), which only the drift of the solution shows."""
        C, _, _ = self.coarse()
        ep["C_coarse"] = C
        if self._coarse_sigma_rad() >= self.start_sigma_rad:
            return False
        earlier = [e for e in self.pending if "C_coarse" in e and e["t"] <= 0.5 * ep["t"]]
        if not earlier:
            return False
        moved = log_so3(C @ earlier[-1]["C_coarse"].T)[2]
        return abs(float(moved)) < START_DRIFT_FACTOR * self.start_sigma_rad

    def _coarse_sigma_rad(self) -> float:
        """Heading 1-sigma of the coarse fit, its white-residual figure inflated for the
        correlation of a sway's residuals over an epoch (COARSE_SIGMA_INFLATION)."""
        _, _, cov = self.coarse()
        return COARSE_SIGMA_INFLATION * float(np.sqrt(cov[2, 2]))

    def coarse(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """C_b0^n0, the fit's RMS position residual per n0 axis (m), its attitude covariance."""
        try:
            return self.sums.solve()
        except ValueError:
            raise AlignmentError(f"sway: too little data: {self.sums.n} epochs of {self.epoch_s:g} s, need 4") from None

    def _start_filter(self, C: np.ndarray | None = None, heading_prior: float | None = None,
                      noise_scale: float = 1.0) -> SwayFilter:
        """A filter from the coarse solution (or from ``C``), run over the pending epochs (they are
        not consumed: ``_epoch`` drops them once the filter is kept)."""
        C0, resid, cov = self.coarse()
        if C is None:
            C = C0
        if heading_prior is None:
            heading_prior = max(3.0 * COARSE_SIGMA_INFLATION * float(np.sqrt(cov[2, 2])), np.radians(2.0))
        period_s, rms_m = self._displacement_spectrum(C)
        noise, basis = self._noise(np.maximum(rms_m, 1e-4), heading_prior, period_s, noise_scale)
        sub = self.sub_epoch_displacement_n0_m2(C, noise.accel_vrw_mps_sqrt_s)
        if float(np.max(np.diag(sub))) > noise.position_noise_m**2:  # below: within the model's own allowance
            noise = replace(noise, sub_epoch_displacement_cov_m2=tuple(float(x) for x in sub.ravel()))
        self.displacement_model = {"period_s": [float(x) for x in period_s], "sigma_m": list(noise.displacement_sigma_m),
                                   "damping": self.displacement_damping,
                                   "sub_epoch_rms_n0_m": [float(x) for x in np.sqrt(np.diag(sub))]}
        kf = SwayFilter(C, self.site.earth_rate_ned_rad_s, noise)
        kf.noise_scale, kf.basis = float(noise_scale), basis
        prev = {"t": 0.0, "vel": np.zeros(3), "pos": np.zeros(3), "g1": np.zeros(3), "g2": np.zeros(3)}
        for ep in self.pending:
            prev = self._filter_step(kf, prev, ep)
        kf.prev_epoch = prev
        return kf

    def _start_bank(self, C: np.ndarray | None = None, heading_prior: float | None = None,
                    first: SwayFilter | None = None) -> list[SwayFilter]:
        """One filter per noise hypothesis (:meth:`noise_scales`), noisiest first; ``first``:
        the scale-1 filter when it is already run."""
        scales = self.noise_scales()
        bank = [first if first is not None else self._start_filter(C, heading_prior)]
        bank += [self._start_filter(C, heading_prior, s) for s in scales[1:]]
        return bank

    @staticmethod
    def _chosen(bank: list[SwayFilter]) -> int:
        """Index of the answer in ``bank``: the noisiest hypothesis whose innovations are not far
        smaller than it predicts (NIS_CONSISTENT), else the quietest (the floor)."""
        for i, kf in enumerate(bank):
            if kf.nis_max >= NIS_CONSISTENT:
                return i
        return len(bank) - 1

    def _prune_bank(self) -> None:
        """After NOISE_BANK_PRUNE_EPOCHS, keep the chosen hypothesis and its two neighbours (the
        answer can still move by one step either way; the cost is three filters)."""
        bank = self.bank
        if len(bank) <= 3 or bank[0].epochs < NOISE_BANK_PRUNE_EPOCHS:
            return
        c = min(max(self._chosen(bank), 1), len(bank) - 2)
        self.bank = bank[c - 1:c + 2]
        self.filter = self.bank[0]

    def _displacement_spectrum(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hull's displacement as the coarse fit sees it over the pending epochs:
        per local axis (N, E, D) its mean period (s), 2 pi sigma_x / sigma_x' (the
        second-moment frequency), and its RMS (m). N and E are taken together (a surge
        along any heading): both get the period and the RMS of the horizontal vector."""
        t = np.array([e["t"] for e in self.pending])
        _, g2 = self.grav(t)
        y = np.array([e["pos"] for e in self.pending]) @ C.T + g2
        X = np.column_stack([np.ones_like(t), t])  # the unknown initial position and velocity
        r = y - X @ np.linalg.lstsq(X, y, rcond=None)[0]
        r_n = np.einsum("kji,kj->ki", np.array([c_n0_n(self.site, tk) for tk in t]), r)  # n0 -> n(t_k)
        dr = np.diff(r_n, axis=0) / np.diff(t)[:, None]
        var_x = np.array([np.mean(np.sum(r_n[:, :2] ** 2, 1)), np.mean(r_n[:, 2] ** 2)])
        var_v = np.array([np.mean(np.sum(dr[:, :2] ** 2, 1)), np.mean(dr[:, 2] ** 2)])
        period = np.clip(2.0 * np.pi * np.sqrt(var_x / np.maximum(var_v, 1e-30)), *DISPLACEMENT_PERIOD_RANGE_S)
        return period[[0, 0, 1]], np.sqrt(var_x)[[0, 0, 1]]

    def _filter_step(self, kf: SwayFilter, pe: dict[str, Any], ep: dict[str, Any]) -> dict[str, Any]:
        dt = ep["t"] - pe["t"]
        d_alpha = ep["vel"] - pe["vel"]
        d_pos = ep["pos"] - pe["pos"] - pe["vel"] * dt
        kf.step(dt, d_alpha, d_pos, ep["C_mean"], ep["g1"] - pe["g1"], ep["g2"] - pe["g2"] - pe["g1"] * dt,
                c_n0_n(self.site, ep["t"]))
        return ep

    # ---------------------------------------------------------------- output
    def _coarse_solution(self) -> Solution:
        """Before the filter starts: the coarse fit, with its inflated sigma."""
        C, resid, cov = self.coarse()
        C_n0_n = c_n0_n(self.site, self.t_last).T
        P_att = C_n0_n @ cov @ C_n0_n.T * COARSE_SIGMA_INFLATION**2
        return Solution(
            method=self.name, C_bn=(C_n0_n @ C @ self.C_last).T,
            heading_sigma_deg=float(np.degrees(np.sqrt(P_att[2, 2]))),
            tilt_sigma_deg=float(np.degrees(np.sqrt(P_att[0, 0] + P_att[1, 1]))),
            samples=self.n, duration_s=self.t_last,
            sigma_basis="coarse fit residuals (fine filter not started yet)",
            details={"stage": "coarse", "attitude_covariance_rad2": P_att, "epochs": int(self.sums.n),
                     "displacement_rms_m": list(resid), "invalid_samples_held": self.invalid})

    def _iterated_start(self) -> SwayFilter | None:
        """Before the filter has started: the filter over the pending epochs, re-linearised
        about its own result until the heading stops moving (Gauss-Newton on the window,
        damped by the coarse prior's width about each iterate, which drops out at the fixed
        point), for a coarse fit a surge has pulled degrees off. Kept only as the answer of
        ``solution()`` (the filter itself starts at the coarse gate, with the spectrum of
        the longer window then), and only if it settled (within ITERATIONS passes) to a
        heading sigma below the coarse fit's (or ``start_sigma_deg``) with innovations its
        model explains (NIS below PROVISIONAL_NIS_MAX on every axis: a displacement model
        measured over too few periods diverges)."""
        C, _, cov = self.coarse()
        coarse_sigma = COARSE_SIGMA_INFLATION * float(np.sqrt(cov[2, 2]))
        prior = max(3.0 * coarse_sigma, np.radians(2.0))
        for _ in range(ITERATIONS):
            C_in = C
            kf = self._start_filter(C, prior)
            moved = abs(float(log_so3(kf.C @ C.T)[2]))
            C = kf.C
            if moved < 0.1 * float(np.sqrt(kf.P[2, 2])):
                ok = (float(np.sqrt(kf.P[2, 2])) < max(self.start_sigma_rad, coarse_sigma)
                      and float(np.max(kf.nis_sum)) < PROVISIONAL_NIS_MAX * max(kf.epochs, 1))
                if not ok:
                    return None
                bank = self._start_bank(C_in, prior, first=kf)
                return bank[self._chosen(bank)]
        return None

    def solution(self) -> Solution:
        if self.n == 0:
            raise AlignmentError("sway: no samples")
        kf = self.filter
        provisional = False
        if kf is None and ITERATIONS and self.sums.n * self.epoch_s >= self.coarse_s:
            if self._provisional is None or self._provisional[0] != self.sums.n:
                self._provisional = (self.sums.n, self._iterated_start())
            kf, provisional = self._provisional[1], True
        elif kf is not None:
            kf = self.bank[self._chosen(self.bank)]
        if kf is None:
            return self._coarse_solution()
        sol = self._fine_solution(kf)
        if provisional:
            sol.details["stage"] = "fine-provisional"
        return sol

    def _accel_instability_mps2(self) -> float:
        """The accelerometers' bias instability (Allan floor, m/s^2): the profile's, else the default."""
        if self.profile is not None:
            return float(self.profile.accel_bias_instability_mps2)
        return DEFAULT_NOISE["accel_bias_instability_ug"] * MPS2_PER_UG

    def _fine_solution(self, kf: SwayFilter) -> Solution:
        C_n0_n = c_n0_n(self.site, self.t_last).T
        C_nb = C_n0_n @ kf.C @ self.C_last
        P_att = C_n0_n @ kf.P[PSI, PSI] @ C_n0_n.T
        # the filter's random-walk drift stands for the bias instability at 120 s; a flicker's
        # ramp over a shorter window is up to twice its sigma and reads as heading
        # (sway_model.accel_flicker_heading_var_rad2): added to the heading variance
        flicker_var = accel_flicker_heading_var_rad2(self._accel_instability_mps2(), kf.nz.accel_bias_drift_mps2_sqrt_s,
                                                     self.site, self.t_last)
        P_att = P_att.copy()
        P_att[2, 2] += flicker_var
        P_eps = C_nb @ kf.P[EPS, EPS] @ C_nb.T
        eps_ned = C_nb @ kf.x[EPS]
        nab_ned = C_nb @ kf.x[NAB]
        return Solution(
            method=self.name,
            C_bn=C_nb.T,
            heading_sigma_deg=float(np.degrees(np.sqrt(P_att[2, 2]))),
            tilt_sigma_deg=float(np.degrees(np.sqrt(P_att[0, 0] + P_att[1, 1]))),
            gyro_bias_ned_dph=[float(eps_ned[0] / RAD_S_PER_DPH), None, float(eps_ned[2] / RAD_S_PER_DPH)],
            accel_bias_ned_ug=[None, None, float(nab_ned[2] / MPS2_PER_UG)],
            samples=self.n,
            duration_s=self.t_last,
            sigma_basis=kf.basis + " + accelerometer bias instability as flicker over the window",
            details={
                "stage": "fine",
                "accel_flicker_heading_sigma_deg": float(np.degrees(np.sqrt(flicker_var))),
                "attitude_covariance_rad2": P_att,
                "gyro_bias_sigma_ned_dph": list(np.sqrt(np.diag(P_eps)) / RAD_S_PER_DPH),
                "epochs": int(self.sums.n),
                "filter_epochs": int(kf.epochs),
                "displacement_model": self.displacement_model,
                "innovation_nis_mean": list(kf.nis_sum / max(kf.epochs, 1)),  # ~1 per axis if the model is right
                "displacement_estimate_ned_m": list(kf.C_e @ kf.x[DISP]),
                "white_noise_measured": dict(zip(("gyro_rad_sqrt_s", "accel_mps_sqrt_s"), self.white_noise())),
                "white_noise_density_ratio_2dt": dict(zip(("gyro", "accel"), self.density_ratio())),
                "white_noise_used": {"gyro_rad_sqrt_s": kf.nz.gyro_arw_rad_sqrt_s,
                                     "accel_mps_sqrt_s": kf.nz.accel_vrw_mps_sqrt_s,
                                     "scale_of_measured": kf.noise_scale},
                "noise_hypotheses": [{"scale_of_measured": f.noise_scale, "innovation_nis_max": f.nis_max}
                                     for f in (self.bank if kf in self.bank else [kf])],
                "invalid_samples_held": self.invalid,
            },
        )
