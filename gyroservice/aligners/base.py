"""The aligner interface, the solution record, and the registry of methods.

Every aligner is streamed: ``update(block)`` any number of times, ``solution()``
at any time. State is running sums or a filter state, never the samples, so memory
does not grow with the number of samples.

An aligner declares itself (docs/design/alignment.md, "Writing an aligner"): its ``name``,
its ``Options`` (a pydantic model: what ``[alignment.<name>]`` may hold) and ``needs``,
the :class:`Window` it works on. The daemon's pipeline and ``gyroservice align`` decide
from these declarations alone; no method name appears in them. Built-in and third-party
aligners are found the same way, through the entry-point group ``gyroservice.aligners``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from .. import plugins
from ..attitude import attitude_error_ned, euler_from_dcm_bn
from ..constants import MPS2_PER_UG, OMEGA_IE_RAD_S, RAD_PER_ARCSEC, RAD_S_PER_DPH
from ..earth import Site
from ..errors import AlignmentError, GyroserviceError
from ..jsonsafe import finite_or_null
from ..quat import cross
from ..samples import ImuBlock
from ..state import BaseMotion
from ..stats import BlockReservoir, RunningMoments, dc_variance, line_fit, reject_outlier_blocks

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile


@dataclass
class Solution:
    """One alignment result.

    ``C_bn`` is NED -> body FRD. ``heading_sigma_deg`` is the 1-sigma of the down
    component of the attitude error rotation vector (see :mod:`gyroservice.attitude`),
    from the noise measured in the data plus, when a sensor profile is given, the
    bias floor. Bias estimates are N-frame projections; ``None`` marks a component
    that one stationary position cannot observe.
    """

    method: str
    C_bn: np.ndarray
    heading_sigma_deg: float
    tilt_sigma_deg: float
    gyro_bias_ned_dph: list[float | None] = field(default_factory=lambda: [None, None, None])
    accel_bias_ned_ug: list[float | None] = field(default_factory=lambda: [None, None, None])
    samples: int = 0
    duration_s: float = 0.0
    sigma_basis: str = ""
    details: dict[str, Any] = field(default_factory=dict)
    #: the method whose result this is when ``method`` composes others (``auto``); None: ``method``
    method_used: str | None = None

    def __post_init__(self) -> None:
        """A solution is finite or it is not a solution: a NaN or infinite attitude, sigma
        or bias estimate raises :class:`AlignmentError` naming the figures (the daemon then
        restarts the window, ``align`` exits non-zero): it is never printed, published,
        logged or written as a heading. A sigma (and the duration) is also >= 0."""
        bad = []
        C = np.asarray(self.C_bn, dtype=float)
        if C.shape != (3, 3) or not np.all(np.isfinite(C)):
            bad.append("attitude (C_bn)")
        for name in ("heading_sigma_deg", "tilt_sigma_deg", "duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= 0):
                bad.append(f"{name} = {v}")
        for name in ("gyro_bias_ned_dph", "accel_bias_ned_ug"):
            vals = getattr(self, name)
            if any(x is not None and not np.isfinite(x) for x in vals):
                bad.append(f"{name} = {list(vals)}")
        if bad:
            who = (
                self.method
                if not self.method_used or self.method_used == self.method
                else f"{self.method} ({self.method_used})"
            )
            raise AlignmentError(
                f"{who}: the solution is not finite ({'; '.join(bad)}) after {self.samples} samples: "
                "a degenerate noise or prior figure (a zero sigma in the sensor profile, a constant "
                "channel) or corrupt data; check the profile (gyroservice check-config) and the data"
            )

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        return euler_from_dcm_bn(self.C_bn)

    @property
    def roll_deg(self) -> float:
        return float(np.degrees(self.euler_rad[0]))

    @property
    def pitch_deg(self) -> float:
        return float(np.degrees(self.euler_rad[1]))

    @property
    def heading_deg(self) -> float:
        return float(np.degrees(self.euler_rad[2]))

    def error_ned_rad(self, C_bn_true: np.ndarray) -> np.ndarray:
        return attitude_error_ned(self.C_bn, C_bn_true)

    def to_json_dict(self) -> dict[str, Any]:
        def r(x: Any) -> float | None:
            return None if x is None else float(x)

        return {
            "method": self.method,
            "method_used": self.method_used or self.method,
            "roll_deg": self.roll_deg,
            "pitch_deg": self.pitch_deg,
            "heading_deg": self.heading_deg,
            "heading_sigma_deg": self.heading_sigma_deg,
            "tilt_sigma_deg": self.tilt_sigma_deg,
            "gyro_bias_ned_dph": [r(x) for x in self.gyro_bias_ned_dph],
            "accel_bias_ned_ug": [r(x) for x in self.accel_bias_ned_ug],
            "samples": self.samples,
            "duration_s": self.duration_s,
            "sigma_basis": self.sigma_basis,
            "details": _jsonable(self.details),
        }


def _jsonable(obj: Any) -> Any:
    """``details`` as plain JSON values. A diagnostic that could not be computed (NaN or
    inf: a consistency figure on degenerate data) is written as null, on purpose: the
    solution's own figures are finite (:meth:`Solution.__post_init__`)."""
    return finite_or_null(obj)


class AlignerOptions(BaseModel):
    """Base of an aligner's options model: unknown keys are refused by name."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


@dataclass(frozen=True)
class Window:
    """What data an aligner works on, as the motion classifier judges it.

    - ``accepts``: the window verdicts (:class:`~gyroservice.state.BaseMotion`) whose
      samples the aligner takes. A window with any other verdict restarts the alignment
      (state MOTION), unless ``through_motion``.
    - ``through_motion``: the aligner keeps its state through windows it does not accept
      (two-position: the turn is part of the method). Every window then goes to
      :meth:`Aligner.update_window` with its verdict, one at a time; the state shows
      MOTION on them and nothing is published.
    - ``self_paced``: the aligner says itself when it has enough data: its
      ``solution()`` raises :class:`AlignmentError` "not yet" (the state stays ALIGNING;
      not an alignment error). Otherwise the pipeline solves once ``duration_s`` of
      accepted data (at least ``min_duration_s``) is in.
    - ``min_duration_s``: the least accepted data the method can use, s.
    """

    accepts: frozenset[BaseMotion]
    through_motion: bool = False
    self_paced: bool = False
    min_duration_s: float = 0.0

    def takes(self, verdict: BaseMotion) -> bool:
        """Whether a window with this verdict goes into the alignment."""
        return verdict in self.accepts


#: A still base: any motion restarts the alignment (the static methods).
STILL = Window(frozenset({BaseMotion.STILL}))
#: Two still positions with a turn between: motion does not restart, the aligner segments.
TWO_POSITIONS = Window(frozenset({BaseMotion.STILL}), through_motion=True, self_paced=True)
#: A still or swaying base (moored, idling): only moving restarts.
SWAYING_OK = Window(frozenset({BaseMotion.STILL, BaseMotion.SWAYING}))


@dataclass(frozen=True)
class WindowContext:
    """What the caller (the daemon's pipeline, ``gyroservice align``) tells an aligner
    about the windows it hands over: the sample rate, the classifier's window length and
    limits, and the configured alignment duration."""

    rate_hz: float
    window_s: float
    duration_s: float
    max_rate_dps: float
    max_vibration_mg: float


class Aligner(abc.ABC):
    """Base of all alignment methods. ``profile`` is an optional SensorProfile.

    A subclass sets ``name``, ``Options`` (its options as a pydantic model: defaults,
    ranges and checks across keys, the one place they are written), ``needs`` (a
    :class:`Window`) and, if its solution is the attitude at its latest sample,
    ``attitude_at_latest_sample``, and implements ``reset``, ``update``, ``solution`` and
    ``samples``. It is built as ``cls(site, profile, options)`` with ``options`` an
    ``Options`` instance (:func:`make_aligner` validates keyword options into one) and
    reads them from ``self.options``.
    """

    name: ClassVar[str] = ""
    Options: ClassVar[type[AlignerOptions]] = AlignerOptions
    needs: ClassVar[Window] = STILL
    #: True: ``solution()`` is the attitude at the last sample given (a swaying base); the
    #: daemon then carries it forward with the gyro until the next solve, so the
    #: published heading, roll and pitch follow the hull (:mod:`gyroservice.engine.follow`).
    #: False: the attitude of the whole (still) window, published as it is. A method that
    #: composes others (``auto``) is followed when the part that answered declares it
    #: (:func:`solved_at_latest_sample`).
    attitude_at_latest_sample: ClassVar[bool] = False

    def __init__(self, site: Site, profile: Any = None, options: AlignerOptions | None = None) -> None:
        self.site = site
        self.profile = profile
        #: the validated options (an instance of ``Options``; its defaults when none are given)
        self.options = self.checked_options(options)
        self.reset()

    @classmethod
    def checked_options(cls, options: AlignerOptions | None) -> Any:
        """``options``, or the ``Options`` defaults for None; TypeError for anything that is
        not an instance of ``Options``. Options are validated once, by the model: a subclass
        reads them from here and never repeats their defaults or ranges."""
        if options is None:
            return cls.Options()
        if not isinstance(options, cls.Options):
            raise TypeError(
                f"{cls.name}: options must be a {cls.Options.__name__}, not {type(options).__name__} "
                "(make_aligner validates keyword options)"
            )
        return options

    @abc.abstractmethod
    def reset(self) -> None: ...

    @abc.abstractmethod
    def update(self, block: ImuBlock) -> None: ...

    @abc.abstractmethod
    def solution(self) -> Solution: ...

    @property
    @abc.abstractmethod
    def samples(self) -> int: ...

    def bind(self, context: WindowContext) -> None:
        """Called once, before any data, by a caller that classifies the windows
        (``needs.through_motion`` aligners use it to know the windows). Default: nothing."""

    def update_window(self, window: ImuBlock, verdict: BaseMotion, provisional: bool = False) -> None:
        """One classifier window with its verdict (``needs.through_motion`` aligners are fed
        this way); ``provisional``: a MOVING verdict the classifier's horizon could not yet
        confirm (:class:`~gyroservice.stationarity.MotionEvent`). Default: ``update(window)``."""
        self.update(window)

    def update_still_run(self, run: ImuBlock, count: int) -> None:
        """``count`` consecutive windows of equal length (``run``) the caller's classifier
        judged STILL, in one call. Default: :meth:`update_window` on each."""
        wn = len(run) // count if count else 0
        for k in range(count):
            self.update_window(run.select(slice(k * wn, (k + 1) * wn)), BaseMotion.STILL)

    @classmethod
    def check_options(cls, options: BaseModel, duration_s: float) -> None:
        """Refuse options that do not fit the alignment duration (ValueError, naming the
        option). Default: nothing."""

    @classmethod
    def check_context(cls, options: BaseModel, context: WindowContext) -> None:
        """Refuse options that contradict the caller's windows (ValueError ``"key: message"``),
        before :meth:`bind`; the config calls it with ``[stationarity]`` and ``[input]``'s
        figures, so ``check-config`` refuses what the daemon could not start with. Default:
        nothing."""


#: Blocks of the outlier test, s: short, so that dropping one costs little (1/1200 of 2 min).
BLOCK_S = 0.1
#: Batches of the sigma (batch means), s: long against an IMU's internal filter.
BATCH_S = 1.0
#: Fewer batches than this: the sigma falls back to the per-sample variance.
MIN_BATCHES = 8
#: Net rotation (coning correction) is computed over groups of this length, s.
CONING_GROUP_S = 1.0
#: A fitted drift (slopes of a triad's batch means) whose chi-square (3 dof) exceeds this
#: (the 1 % point) enters the sigma.
DRIFT_CHI2_3 = 11.34
#: Outlier test floors (noise-free data): rad/s and m/s^2.
_FLOOR = np.array([1e-12] * 3 + [1e-9] * 3)


@dataclass
class MeanEstimate:
    """Robust mean rate (rad/s) and specific force (m/s^2), body FRD, and the variances of
    their errors (per axis), with what was done to get them."""

    gyro_rad_s: np.ndarray
    accel_mps2: np.ndarray
    cov: np.ndarray  # 6x6, [gyro (rad/s)^2, accel (m/s^2)^2]
    basis: str
    details: dict[str, Any]

    @property
    def var_gyro(self) -> np.ndarray:
        return np.diag(self.cov)[:3].copy()

    @property
    def var_accel(self) -> np.ndarray:
        return np.diag(self.cov)[3:].copy()


class MeanAccumulator:
    """Running means of gyro and accel for static alignment, streamed, O(1) memory.

    Two views of the same samples:

    - ``gyro`` / ``accel``: per-sample running moments (plain mean and variance), kept for
      callers that want them (the Kalman filter's start, the two-position motion test);
    - ``estimate()``: the means the static aligners use. The gyro samples are treated as
      the average rate over their interval (what a delta-angle unit gives divided by dt), and
      each 1 s group's *net rotation* is formed from the increments with the coning
      correction (Savage's two-sample form: rotation vector = sum dtheta + 1/2 sum
      (alpha_{k-1} + dtheta_{k-1}/6) x dtheta_k), so a vibration whose rate averages to zero
      but whose attitude returns (coning) does not rectify into a false Earth rate. The
      sums go into 0.1 s blocks (a bounded :class:`BlockReservoir`); blocks whose means are
      outliers against a line fit (a glitch, a knock) are dropped and counted; the sigma is
      the DC level of the spectrum of 1 s batch means (:func:`dc_variance`), which holds for
      low-passed and quantised noise where the per-sample variance does not; a drift the
      window can see (a significant slope of the batch means) enters the sigma.
    """

    def __init__(self, block_s: float = BLOCK_S, batch_s: float = BATCH_S, max_blocks: int = 2048) -> None:
        self.gyro = RunningMoments(3)
        self.accel = RunningMoments(3)
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.block_s, self.batch_s, self.max_blocks = float(block_s), float(batch_s), int(max_blocks)
        self.dt_nominal_s: float | None = None
        self._res: BlockReservoir | None = None
        self._pending: list[ImuBlock] = []
        self._group_n = 1
        self._seen = 0  # samples in the reservoir
        self._alpha = np.zeros(3)  # sum of rates since the start of the current coning group
        self._w_last = np.zeros(3)

    def add(self, block: ImuBlock) -> None:
        if len(block) == 0:
            return
        ok = block.valid
        if not ok.all():
            block = block.select(ok)
            if len(block) == 0:
                return
        self.gyro.add(block.gyro_rad_s)
        self.accel.add(block.accel_mps2)
        if self.t_first is None:
            self.t_first = float(block.t_s[0])
        self.t_last = float(block.t_s[-1])
        if self._res is None:
            self._pending.append(block)
            allb = ImuBlock.concat(self._pending)
            if len(allb) < 2:
                return
            self._pending = []
            dt = float(np.median(np.diff(allb.t_s[:1000])))
            if not dt > 0:
                dt = 1.0  # no usable time stamps: count samples
            self.dt_nominal_s = dt
            self._group_n = max(1, int(round(CONING_GROUP_S / dt)))
            self._res = BlockReservoir(6, max(1, int(round(self.block_s / dt))), self.max_blocks)
            block = allb
        self._feed(block)

    def _feed(self, block: ImuBlock) -> None:
        # channel-major, in place, with as few numpy calls as possible: this runs once per
        # window for every aligner that takes windows one by one (auto's parts), and numpy's
        # per-call and strided-axis costs dominate at 100-1000 samples
        w = block.gyro_rad_s
        n = len(w)
        gn = self._group_n
        k0 = -self._seen % gn  # the first sample of the block that starts a coning group
        wt = np.ascontiguousarray(w.T)
        # alpha_{k-1}: rates summed since the group start, before sample k (exclusive cumsum)
        alpha = np.cumsum(wt, axis=1)
        alpha -= wt
        # the group carried over from the last call (its sum so far is self._alpha); groups
        # that start in this block subtract the sum up to their start
        alpha[:, :k0] += self._alpha[:, None]
        full = (n - k0) // gn if n > k0 else 0
        if full:  # every whole group at once: each sample less the sum up to its group's start
            starts = alpha[:, k0 : k0 + full * gn : gn]
            alpha[:, k0 : k0 + full * gn] -= np.repeat(starts, gn, axis=1)
        if k0 + full * gn < n:  # the group that goes on in the next call
            a = k0 + full * gn
            alpha[:, a:] -= alpha[:, a : a + 1].copy()
        u = np.empty_like(wt)
        u[:, 0] = self._w_last
        u[:, 1:] = wt[:, :-1]
        u /= 6.0
        u += alpha  # alpha_{k-1} + dtheta_{k-1} / 6
        assert self.dt_nominal_s is not None and self._res is not None  # set by add() before _feed
        cone = cross(u.T, wt.T).T  # u x w, (3, n)
        cone *= 0.5 * self.dt_nominal_s
        cone += wt
        x = np.empty((n, 6))
        x[:, :3] = cone.T
        x[:, 3:] = block.accel_mps2
        self._alpha = alpha[:, -1] + wt[:, -1]
        self._w_last = w[-1].copy()
        self._seen += n
        self._res.add(x, block.t_s)

    def copy(self) -> MeanAccumulator:
        """An independent copy (its state is small: moments and the bounded reservoir)."""
        other = MeanAccumulator.__new__(MeanAccumulator)
        other.__dict__.update(self.__dict__)
        other.gyro, other.accel = RunningMoments(3), RunningMoments(3)
        other.gyro.merge(self.gyro)
        other.accel.merge(self.accel)
        other._res = None if self._res is None else self._res.copy()
        other._pending = list(self._pending)
        other._alpha, other._w_last = self._alpha.copy(), self._w_last.copy()
        return other

    @property
    def n(self) -> int:
        return self.gyro.n

    @property
    def dt_s(self) -> float:
        """Mean sample interval, s."""
        if self.n < 2 or self.t_first is None or self.t_last is None:
            return float("nan")
        return (self.t_last - self.t_first) / (self.n - 1)

    @property
    def duration_s(self) -> float:
        if self.n < 2 or self.t_first is None or self.t_last is None:
            return 0.0
        return (self.t_last - self.t_first) + self.dt_s

    def estimate(self) -> MeanEstimate:
        """Robust means and the variances of their errors (see the class docstring)."""
        per_sample = MeanEstimate(
            self.gyro.mean.copy(),
            self.accel.mean.copy(),
            np.diag(np.concatenate([self.gyro.var, self.accel.var]) / max(self.n, 1)),
            "per-sample variance (too few samples for batch means)",
            {"blocks": 0, "rejected_blocks": 0},
        )
        res = self._res
        if res is None or self.dt_nominal_s is None or res.full + (res.partial_n > 0) < 2:
            return per_sample
        y, c, t = res.blocks()
        keep = reject_outlier_blocks(y, c, t, _FLOOR)
        nk = float(c[keep].sum())
        mean = (c[keep, None] * y[keep]).sum(axis=0) / nk
        bad = ~keep
        details: dict[str, Any] = {
            "blocks": int(len(c)),
            "block_s": res.block_n * self.dt_nominal_s,
            "rejected_blocks": int(bad.sum()),
            "rejected_s": float(c[bad].sum() * self.dt_nominal_s),
        }
        if bad.any():
            details["rejected_block_times_s"] = [float(x) for x in t[bad][:20]]
        # batch means over whole batches of closed blocks (kept blocks only)
        per = max(1, int(round(self.batch_s / (res.block_n * self.dt_nominal_s))))
        nb = res.full // per
        cov, basis = per_sample.cov, per_sample.basis
        if nb >= MIN_BATCHES:
            sl = slice(0, nb * per)
            ck = np.where(keep[sl], c[sl], 0.0).reshape(nb, per)
            cb = ck.sum(axis=1)
            sums = (ck[..., None] * y[sl].reshape(nb, per, 6)).sum(axis=1)
            tb_sum = (ck * t[sl].reshape(nb, per)).sum(axis=1)
            cref = float(per * res.block_n)
            use = cb >= 0.5 * cref
            if use.sum() >= MIN_BATCHES:
                zb, cb, tb = sums[use] / cb[use, None], cb[use], tb_sum[use] / cb[use]
                a, b, tc, sxx = line_fit(tb, zb, cb)
                e = (zb - a - np.outer(tb - tc, b)) * np.sqrt(cb / cref)[:, None]
                A, quant = dc_variance(e)
                var = A * cref / nk
                se_b = np.maximum(np.sqrt(A * cref / sxx), _FLOOR * 1e-6)
                span = float(tb[-1] - tb[0]) + self.batch_s
                # drift test per sensor triad: chi-square of the three slopes (3 dof, 5 %)
                z2 = (b / se_b) ** 2
                drift = np.repeat([z2[:3].sum() > DRIFT_CHI2_3, z2[3:].sum() > DRIFT_CHI2_3], 3)
                # the drift from the window's start to its centre (where the mean sits), a
                # common offset of the channels that drift: a rank-one term
                # (b^2 - se^2: the noise of the slope taken out, an unbiased size of the drift)
                d = np.where(
                    drift, np.sign(b) * np.sqrt(np.clip(b**2 - se_b**2, 0.0, None)) * span / 2.0, 0.0
                )
                cov = np.diag(var) + np.outer(d, d)
                basis = "batch means (DC spectral level)" + (
                    " with a carried-quantisation term" if quant else ""
                )
                if drift.any():
                    basis += " + visible drift"
                details.update(
                    {
                        "batches": int(use.sum()),
                        "batch_s": cref * self.dt_nominal_s,
                        "drift_gyro_dph_per_h": [float(x) / RAD_S_PER_DPH * 3600.0 for x in b[:3]],
                        "drift_accel_ug_per_h": [float(x) / MPS2_PER_UG * 3600.0 for x in b[3:]],
                        "drift_in_sigma": [bool(x) for x in drift],
                    }
                )
        return MeanEstimate(mean[:3], mean[3:], cov, basis, details)


def bias_floor_variances(profile: SensorProfile | None, site: Site) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis variances (body) of the constant errors a profile admits: gyro in
    (rad/s)^2 and accel in (m/s^2)^2. Scale-factor and misalignment sigmas act on the
    Earth rate and gravity respectively and are folded in as equivalent biases; the bias
    instability (Allan floor) as the drift of the bias away from its turn-on value over
    the alignment, which one position cannot tell from the turn-on bias either."""
    if profile is None:
        return np.zeros(3), np.zeros(3)
    arcsec = RAD_PER_ARCSEC
    w = OMEGA_IE_RAD_S
    g = site.gravity_mps2
    vg = float(profile.gyro_bias_sigma_rad_s) ** 2 + float(profile.gyro_bias_instability_rad_s) ** 2
    va = float(profile.accel_bias_sigma_mps2) ** 2 + float(profile.accel_bias_instability_mps2) ** 2
    vg += (profile.gyro_scale_factor_sigma_ppm or 0.0) ** 2 * 1e-12 * w**2
    vg += (profile.gyro_misalignment_sigma_arcsec or 0.0) ** 2 * arcsec**2 * w**2
    va += (profile.accel_scale_factor_sigma_ppm or 0.0) ** 2 * 1e-12 * g**2
    va += (profile.accel_misalignment_sigma_arcsec or 0.0) ** 2 * arcsec**2 * g**2
    return np.full(3, vg), np.full(3, va)


def check_stationary_means(acc: MeanAccumulator, site: Site, min_samples: int = 10) -> None:
    """Refuse data that cannot be a stationary alignment, with the reason."""
    if acc.n < min_samples:
        raise AlignmentError(f"too few samples: got {acc.n}, need at least {min_samples}")
    g = site.gravity_mps2
    f_norm = float(np.linalg.norm(acc.accel.mean))
    if abs(f_norm - g) > 0.05 * g:
        raise AlignmentError(
            f"data is not stationary: mean specific force {f_norm:.4f} m/s^2 differs from gravity {g:.4f} "
            "m/s^2 by more than 5%"
        )
    w_norm = float(np.linalg.norm(acc.gyro.mean))
    if w_norm > 50 * OMEGA_IE_RAD_S:
        raise AlignmentError(
            f"data is moving: mean rotation rate {np.degrees(w_norm) * 3600:.1f} deg/h is far above Earth "
            "rate (15.04 deg/h)"
        )


#: The entry-point group aligners register in (pyproject.toml ``[project.entry-points]``).
ENTRY_POINT_GROUP = "gyroservice.aligners"

_REGISTRY: dict[str, type[Aligner]] = {}
_loaded = False


class AlignerLoadError(GyroserviceError, TypeError):
    """An aligner entry point that does not load to an aligner class (the message names
    the entry point, its module and class), or a name two distributions declare."""


def register(cls: type[Aligner]) -> type[Aligner]:
    """Register an aligner class in this process (for a class that is not installed with
    an entry point, e.g. in a test). Installed aligners use the entry-point group."""
    _REGISTRY[cls.name] = cls
    return cls


def _load_entry_points() -> None:
    """Load the group's entry points once per process (:mod:`gyroservice.plugins`: a
    third-party aligner with a built-in's name is ignored, with a warning)."""
    global _loaded  # noqa: PLW0603  (a load-once flag for this module's registry)
    if _loaded:
        return
    found = plugins.resolve(ENTRY_POINT_GROUP)
    for name in found.conflicts:
        if name not in _REGISTRY:
            raise AlignerLoadError(found.conflict_text(name))
    for name, ep in found.used.items():
        if name not in _REGISTRY:
            _REGISTRY[name] = plugins.load(ep, (Aligner,), AlignerOptions, AlignerLoadError)
    _loaded = True


def methods() -> list[str]:
    """Names of the installed alignment methods, sorted."""
    _load_entry_points()
    return sorted(_REGISTRY)


def aligner_class(method: str) -> type[Aligner]:
    """The class registered under ``method``; ValueError naming the choices if none."""
    names = methods()
    if method not in _REGISTRY:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(names)}")
    return _REGISTRY[method]


def solved_at_latest_sample(aligner: Aligner, sol: Solution) -> bool:
    """Whether ``sol`` (a solution of ``aligner``) is the attitude at the last sample the
    aligner was given: its class declares ``attitude_at_latest_sample``, or ``aligner``
    composes methods (``auto``) and the part that answered (``sol.method_used``) declares
    it. The daemon carries such a solution forward with the gyro until the next solve."""
    if aligner.attitude_at_latest_sample:
        return True
    part = sol.method_used
    if part is None or part == sol.method:
        return False
    cls = _REGISTRY.get(part)
    return cls is not None and cls.attitude_at_latest_sample


def make_aligner(
    method: str, site: Site, profile: Any = None, options: AlignerOptions | None = None, **keywords: Any
) -> Aligner:
    """An aligner of ``method``. Its options are either ``options``, an instance of the
    method's ``Options`` already validated (the config's ``[alignment.<method>]`` table), or
    ``keywords``, validated here by that model: TypeError naming an unknown option,
    ValueError for a bad value. Validated once either way: the aligner does not check again."""
    cls = aligner_class(method)
    if options is not None:
        if keywords:
            raise TypeError(f"{method}: give options as an {cls.Options.__name__} or as keywords, not both")
        return cls(site, profile, options)
    try:
        opts = cls.Options.model_validate(keywords)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            key = ".".join(str(x) for x in e["loc"])
            msg = e["msg"].removeprefix("Value error, ")
            problems.append(
                f"{key}: unknown option"
                if e["type"] == "extra_forbidden"
                else (f"{key}: {msg}" if key else msg)
            )
        kind = TypeError if all(e["type"] == "extra_forbidden" for e in exc.errors()) else ValueError
        raise kind(f"{method}: " + "; ".join(problems)) from None
    return cls(site, profile, opts)
