"""Two-position alignment: the east gyro bias observed by turning the unit.

One stationary position leaves the heading error at -eps_E / (W cos L): the east
component of the gyro bias is indistinguishable from a heading error. A second
position, after a rotation about (roughly) the vertical, sees the same body-fixed
bias along other NED axes, while the attitude of the two positions is linked by the
rotation the gyros integrate through the turn. Heading and all bias components
then separate (see docs/design/two-position.md for the derivation).

Model (body FRD, C_nb body -> NED, w_ie Earth rate and f_n = -g_n specific force
in NED, b_g / b_a body-fixed gyro / accelerometer biases):

    w_k = C_bn,k w_ie + b_g        f_k = C_bn,k f_n + b_a       k = 1, 2 (window means)
    C_nb,2 = Exp(-w_ie T) C_nb,1 R       (R: body-2 -> body-1, integrated from the
                                          gyros over the turn of duration T)

The Earth-rate term Exp(-w_ie T) is the rotation of the NED frame against inertial
space during the turn (0.04 deg in 10 s: not negligible here). The bias acting on
the integration is modelled (R_true = R Exp(-R^T S b_g), S = sum R_i dt), and
the rest of the integration error (scale factor, misalignment, ARW) is a nuisance
rotation ``delta`` with a prior. Unknowns: phi (attitude error of position 2), b_g,
b_a, delta: 12; measurements: 12 means + 3 prior rows. Gauss-Newton from TRIAD on
window 2, weighted by the measured noise of each window's means (plus, with a
sensor profile, the bias instability and the scale-factor/misalignment terms that
change between the positions). The posterior covariance gives the heading sigma;
quantities in the null space of the whitened Jacobian are reported as None.

Segmentation (streaming, O(1) memory): samples are judged in windows of
``window_s`` by the caller's motion classifier (the daemon's pipeline binds the
windows, :meth:`TwoPositionAligner.bind`, and hands each with its verdict to
:meth:`~TwoPositionAligner.update_window`; used on its own, ``update(block)`` runs a
:class:`~gyroservice.stationarity.StationarityMonitor` for the verdicts) plus an
absolute test (mean rate magnitude within ``max_rate_dps`` of Earth rate). A
stationary window passes a FIFO of ``guard_s`` before it is added to the current
position's running sums, so the slow start of a turn (below any threshold) never
leaks into a mean: on motion the FIFO goes into the turn integration instead. The
turn is closed after ``guard_s`` of consecutive stationary windows (integrated as
part of the turn: integrating stationary samples is exact, it only costs data).
A position shorter than ``min_window_s`` at the next motion is absorbed into the
turn. After more than one turn, the last two positions are used.

``solution()`` reports the attitude of the FINAL position (window 2). Before a
second position of at least ``min_second_s`` (default ``min_window_s``) exists it
raises AlignmentError
(no single-position fallback: a caller that wants one runs a single-position
method). A turn smaller than ``min_turn_deg`` (default 20 deg) is refused.
"""

from __future__ import annotations

from collections import deque
from typing import Annotated, Any, Optional, Sequence, TYPE_CHECKING

import numpy as np

from pydantic import BaseModel, model_validator

from ..errors import AlignmentError
from ..quat import log_so3
from ..ranges import Bounded
from ..earth import OMEGA_IE_RAD_S, Site
from ..samples import ImuBlock
from ..state import BaseMotion
from ..stationarity import StationarityMonitor
from ..stats import RunningMoments
from .base import (
    TWO_POSITIONS,
    Aligner,
    AlignerOptions,
    MeanAccumulator,
    Solution,
    WindowContext,
    check_stationary_means,
)
from .two_position_solver import _Position, _Turn, solve_two_position

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile

_STATIC, _TURN = "static", "turn"
#: Windows that leave the guard FIFO wait until this many samples are together and enter the
#: position's means in one call (numpy's per-call cost dominates at 100-1000 samples a window;
#: the sums are the same to rounding). Bounded: 8 s at 1 kHz, 0.5 MB (a run of windows from
#: update_still_windows goes in whole: up to auto's STILL_BATCH_N more).
POS_BATCH_N = 8192


def _join(blocks: list[ImuBlock]) -> ImuBlock:
    return blocks[0] if len(blocks) == 1 else ImuBlock.concat(blocks)


class TwoPositionOptions(AlignerOptions):
    """``[alignment.two-position]``. When the caller classifies the windows
    (:meth:`TwoPositionAligner.bind`), window_s and rate_hz are its windows' (a differing
    value set here is refused), and max_rate_dps, max_vibration_mg and min_second_s left
    out take the caller's (the daemon's [stationarity] and duration_s / 2): a value set
    here wins."""

    window_s: Annotated[float, Bounded(0.01, 60, "s")] = 1.0
    #: stationary windows wait this long before entering a position's means, s
    guard_s: Annotated[float, Bounded(0, 600, "s")] = 2.0
    #: a position shorter than this is part of the turn, s
    min_window_s: Annotated[float, Bounded(0.1, 86_400, "s")] = 10.0
    #: a smaller turn is refused, deg
    min_turn_deg: Annotated[float, Bounded(0.1, 179, "deg")] = 20.0
    max_rate_dps: Annotated[float, Bounded(1e-4, 100, "deg/s")] = 0.1
    max_vibration_mg: Annotated[float, Bounded(1e-3, 1_000, "mg")] = 1.0
    rate_hz: Optional[Annotated[float, Bounded(0.1, 100_000, "Hz")]] = None
    #: the sensitive motion test's threshold, in sigmas of the position's noise
    motion_sigma: Annotated[float, Bounded(0.1, 1_000, "sigma")] = 8.0
    #: a "turn" smaller than this is a nudge (the position goes on), deg
    nudge_deg: Annotated[float, Bounded(0, 179, "deg")] = 2.0
    #: the second position's least length, s (at least min_window_s)
    min_second_s: Optional[Annotated[float, Bounded(0.1, 86_400, "s")]] = None

    @model_validator(mode="after")
    def _nudge_below_turn(self) -> TwoPositionOptions:
        if self.nudge_deg >= self.min_turn_deg:
            raise ValueError(f"nudge_deg: must be smaller than min_turn_deg ({self.min_turn_deg:g}), "
                             f"got {self.nudge_deg:g}")
        return self


class TwoPositionAligner(Aligner):
    name = "two-position"
    Options = TwoPositionOptions
    needs = TWO_POSITIONS

    def __init__(self, site: Site, profile: SensorProfile | None = None,
                 options: TwoPositionOptions | None = None) -> None:
        o: TwoPositionOptions = self.checked_options(options)
        self.min_second_s = float(o.min_window_s if o.min_second_s is None else max(o.min_second_s, o.min_window_s))
        self.motion_sigma = float(o.motion_sigma)
        self.nudge_deg = float(o.nudge_deg)
        self.window_s = float(o.window_s)
        self.guard_s = float(o.guard_s)
        self.min_window_s = float(o.min_window_s)
        self.min_turn_deg = float(o.min_turn_deg)
        self.max_rate_dps = float(o.max_rate_dps)
        self.max_vibration_mg = float(o.max_vibration_mg)
        self.rate_hz = None if o.rate_hz is None else float(o.rate_hz)
        self._bound = False  # True: the caller classifies the windows (update_window)
        #: set by a caller that uses this aligner's first position as its own still data (method
        #: auto): at the first motion this aligner sees, the position's means with the guard FIFO
        #: (the still data up to that window) go to ``position_at_motion`` as (means, windows
        #: before that window), and the flag clears
        self.share_position = False
        self.position_at_motion: tuple[MeanAccumulator, int] | None = None
        super().__init__(site, profile, o)

    @classmethod
    def check_context(cls, options: BaseModel, context: WindowContext) -> None:
        """``window_s`` and ``rate_hz`` describe the windows, and bound, the windows are the
        caller's: a value the user set that differs from them is refused (it cannot win,
        and overwriting it silently would hide the mistake)."""
        o = options if isinstance(options, TwoPositionOptions) else TwoPositionOptions.model_validate(options)
        for key, theirs, where in (("window_s", context.window_s, "[stationarity] window_s"),
                                   ("rate_hz", context.rate_hz, "[input] rate_hz")):
            mine = getattr(o, key)
            if key in o.model_fields_set and mine is not None and float(mine) != float(theirs):
                raise ValueError(f"{key}: {mine:g} differs from the classifier windows this aligner is given "
                                 f"({theirs:g}, {where}): leave {key} out of [alignment.two-position] or change {where}")

    def bind(self, context: WindowContext) -> None:
        """The caller's windows: their length and rate (a differing ``window_s`` /
        ``rate_hz`` the user set is refused, :meth:`check_context`). The caller's limits
        and half the configured duration (at least ``min_window_s``) for the second
        position are defaults only: ``max_rate_dps``, ``max_vibration_mg`` and
        ``min_second_s`` the user set in ``[alignment.two-position]`` win."""
        o: TwoPositionOptions = self.options
        self.check_context(o, context)
        given = o.model_fields_set
        self.window_s, self.rate_hz = float(context.window_s), float(context.rate_hz)
        if "max_rate_dps" not in given:
            self.max_rate_dps = float(context.max_rate_dps)
        if "max_vibration_mg" not in given:
            self.max_vibration_mg = float(context.max_vibration_mg)
        if o.min_second_s is None:
            self.min_second_s = float(max(context.duration_s / 2, self.min_window_s))
        self._bound = True
        self.reset()

    # ------------------------------------------------------------ streaming
    def reset(self) -> None:
        self._monitor: StationarityMonitor | None = None
        self._ready = False
        self._wn = 0
        self._guard_n = 0
        self._buf: list[ImuBlock] = []
        self._buf_n = 0
        self._fifo: deque[ImuBlock] = deque()
        self._phase = _STATIC
        self._pos_acc = MeanAccumulator()
        # sharing (share_position): the guard FIFO's oldest windows already in _pos_acc (added
        # by current_position, so that they enter the means once), the windows of them that
        # have left the FIFO since, and _pos_acc as it was before them (current_position)
        self._early: deque[ImuBlock] = deque()
        self._early_left: list[ImuBlock] = []
        self._before_early: MeanAccumulator | None = None
        self._pos_wait: list[ImuBlock] = []  # windows out of the FIFO, not yet in _pos_acc
        self._pos_wait_n = 0
        self._pos_t_before: float | None = None  # time of the last sample before the current position
        self._prev: _Position | None = None
        self._turn: _Turn | None = None  # the turn being integrated (phase _TURN)
        self._link: _Turn | None = None  # the closed turn from _prev to the current position
        self._calm = 0  # consecutive stationary windows inside a turn
        self._ref = RunningMoments(3)  # gyro samples of the current position (FIFO included)
        self._older: tuple[Any, Any] = (None, None)  # (prev, link) before the current turn, to undo a nudge
        self.nudges = 0
        self._t_last: float | None = None
        self.turns_seen = 0
        self.windows = 0
        self.moving_windows = 0

    def _setup(self, block: ImuBlock) -> None:
        rate = self.rate_hz
        if rate is None:
            if len(block) < 2:
                return
            rate = 1.0 / float(np.median(np.diff(block.t_s[:1000])))
        self.rate_hz = rate
        if self._bound:  # the caller's windows, as its StationarityMonitor cuts them
            self._wn = max(2, int(round(self.window_s * rate)))
        else:
            # its own segmentation (with the sensitive test against each position's noise) keeps
            # the classifier's fixed limits
            self._monitor = StationarityMonitor(rate, self.profile, self.max_rate_dps, self.max_vibration_mg,
                                                self.window_s, noise_limits=False)
            self._wn = self._monitor.window_n
        self._ready = True
        self._guard_n = int(np.ceil(self.guard_s / self.window_s - 1e-9))
        self._rate_limit = OMEGA_IE_RAD_S + np.radians(self.max_rate_dps)
        if self.profile is not None:
            # a stationary unit's rate magnitude is Earth rate within its bias: a slow steady
            # rotation (which no change test sees) is caught here
            noise = float(self.profile.gyro_arw_rad_sqrt_s) / np.sqrt(self.window_s)
            lim = 6.0 * (float(self.profile.gyro_bias_sigma_rad_s) + noise)
            self._rate_limit = OMEGA_IE_RAD_S + min(np.radians(self.max_rate_dps), lim)

    def update_window(self, window: ImuBlock, verdict: BaseMotion, provisional: bool = False) -> None:
        """One window of the caller's classifier (after :meth:`bind`) with its verdict."""
        if not self._bound:
            raise TypeError("two-position: update_window() needs bind() first; update() classifies itself")
        if len(window) == 0:
            return
        if not self._ready:
            self._setup(window)
        self._window(window, verdict is not BaseMotion.STILL)

    def update(self, block: ImuBlock) -> None:
        if len(block) == 0:
            return
        if self._bound:
            raise TypeError("two-position: bound to a caller's windows: feed update_window()")
        if self._monitor is None:
            self._buf.append(block)
            self._buf_n += len(block)
            self._setup(ImuBlock.concat(self._buf))
            if self._monitor is None:
                return
        else:
            self._buf.append(block)
            self._buf_n += len(block)
        if self._buf_n < self._wn:
            return
        allb = ImuBlock.concat(self._buf)
        k = 0
        while k + self._wn <= len(allb):
            self._window(allb.select(slice(k, k + self._wn)))
            k += self._wn
        rest = allb.select(slice(k, None))
        self._buf = [rest] if len(rest) else []
        self._buf_n = len(rest)

    def _is_moving(self, win: ImuBlock, classified_moving: bool | None = None) -> bool:
        """The classifier's verdict (the caller's, or this aligner's own monitor's), then
        the absolute rate test and the sensitive test against the position's noise."""
        if classified_moving is None:
            assert self._monitor is not None  # unbound: _setup made its own monitor
            classified_moving = bool(self._monitor.update(win))
        if classified_moving:
            return True
        ok = win.valid
        if not ok.any():
            return False
        m = win.gyro_rad_s[ok].mean(axis=0)
        if float(np.linalg.norm(m)) > self._rate_limit:
            self._reset_monitor()  # a steady turn: keep it out of the monitor's reference
            return True
        if self._ref.n >= self._wn:
            # sensitive test against the noise of the windows before (the position's, or in
            # a turn the calm windows since the last motion): a rotation far below the
            # monitor's limits (the slow start or end of a turn) must not leak into a mean
            s = np.sqrt(self._ref.var * (1.0 / int(ok.sum()) + 1.0 / self._ref.n))
            if np.any(np.abs(m - self._ref.mean) > self.motion_sigma * s + 1e-9):
                self._reset_monitor()
                return True
        return False

    def _reset_monitor(self) -> None:
        if self._monitor is not None:
            self._monitor.reset()

    def _dt(self, t: np.ndarray) -> np.ndarray:
        assert self.rate_hz is not None  # _setup set it
        prev = self._t_last if self._t_last is not None else t[0] - 1.0 / self.rate_hz
        return np.diff(np.concatenate([[prev], t]))

    def _integrate(self, win: ImuBlock) -> None:
        if self._turn is not None:
            self._turn.add(win.gyro_rad_s, self._dt(win.t_s), win.valid)
        self._t_last = float(win.t_s[-1])

    def _window(self, win: ImuBlock, classified_moving: bool | None = None) -> None:
        self.windows += 1
        moving = self._is_moving(win, classified_moving)
        self.moving_windows += moving
        if self._phase == _STATIC:
            if not moving:
                self._fifo.append(win)
                self._ref.add(win.gyro_rad_s[win.valid])
                if len(self._fifo) > self._guard_n:
                    self._to_position(self._fifo.popleft())
                return
            if self.share_position:
                self.stop_sharing()
                self.position_at_motion = (self.current_position(), self.windows - 1)
            self._start_turn()
            while self._fifo:
                self._integrate(self._fifo.popleft())
            self._integrate(win)
            return
        # in a turn
        self._integrate(win)
        if moving:
            self._calm = 0
            self._ref.reset()
        else:
            self._calm += 1
            self._ref.add(win.gyro_rad_s[win.valid])
        if self._calm >= max(self._guard_n, 1):
            self._close_turn()

    def _to_position(self, w: ImuBlock, batch: bool = True) -> None:
        """Samples out of the guard FIFO into the current position (in batches; ``batch``
        False: the caller checks the batch's size)."""
        if self._early and w is self._early[0]:  # in the means already (current_position)
            self._early_left.append(self._early.popleft())
            if not self._early:
                self._before_early, self._early_left = None, []
            self._t_last = float(w.t_s[-1])
            return
        if self._pos_acc.n == 0 and not any(x.valid.any() for x in self._pos_wait):
            self._pos_t_before = self._t_last
        self._pos_wait.append(w)
        self._pos_wait_n += len(w)
        if batch and self._pos_wait_n >= POS_BATCH_N:
            self._flush_position()
        self._t_last = float(w.t_s[-1])

    # ------------------------------------------------------------ runs of still windows
    def update_still_windows(self, run: ImuBlock, count: int) -> None:
        """``count`` consecutive windows (``run``, equal lengths) the caller's classifier judged
        STILL: as ``update_window`` one by one, but on a still base in one pass. Between two
        positions (a turn) and on invalid samples the windows go one by one; in a position,
        the per-window tests (:meth:`_is_moving`) run vectorised over the run and the windows
        up to the first that fails are taken at once (the reference of the sensitive test is
        then formed from sums: the same to rounding)."""
        if not self._bound:
            raise TypeError("two-position: update_still_windows() needs bind() first")
        if count <= 0 or len(run) == 0:
            return
        if not self._ready:
            self._setup(run)
        wn = len(run) // count
        k = 0
        while k < count:
            if self._phase == _STATIC and wn == self._wn:
                n_ok, ref = self._passing(run.select(slice(k * wn, count * wn)), count - k)
                j = k + n_ok
                if j > k:
                    self._take_still(run.select(slice(k * wn, j * wn)), j - k, ref)
                    k = j
                    continue
            self._window(run.select(slice(k * wn, (k + 1) * wn)), False)
            k += 1

    def _passing(self, run: ImuBlock, count: int) -> tuple[int, tuple[int, np.ndarray, np.ndarray]]:
        """How many windows from the start of ``run`` pass :meth:`_is_moving`'s rate and
        sensitive tests (all samples valid; else 0: they go one by one), and the sensitive
        test's reference after them (samples, mean, sum of squared deviations)."""
        ref = self._ref
        if not run.valid.all():
            return 0, (ref.n, ref.mean, ref.m2)
        wn = self._wn
        g = np.ascontiguousarray(run.gyro_rad_s.T).reshape(3, count, wn)
        mean = g.mean(axis=2)  # (3, count)
        fail = np.sqrt(np.einsum("ij,ij->j", mean, mean)) > self._rate_limit
        # per window: sum of squared deviations, from the sum of squares (the rates are Earth
        # rate plus noise: a few digits lost of sixteen)
        m2w = np.clip(np.einsum("ijk,ijk->ij", g, g) - wn * mean * mean, 0.0, None)
        # the reference before window i (i = count: after all): the position's moments merged
        # with the run's windows before it (Chan's formula from sums, about c)
        c = ref.mean.copy() if ref.n else mean[:, 0].copy()
        d = mean - c[:, None]
        zero = np.zeros((3, 1))
        cd = np.concatenate([zero, np.cumsum(d, axis=1)], axis=1)
        cd2 = np.concatenate([zero, np.cumsum(d * d, axis=1)], axis=1)
        cm2 = np.concatenate([zero, np.cumsum(m2w, axis=1)], axis=1)
        i = np.arange(count + 1)
        n_ref = ref.n + wn * i
        d0 = (ref.mean - c)[:, None]  # the position's mean, about c
        mu = (ref.n * d0 + wn * cd) / np.maximum(n_ref, 1)  # the reference's mean, about c
        m2 = ref.m2[:, None] + cm2 + wn * (cd2 - 2.0 * mu * cd + i * mu * mu) + ref.n * (d0 - mu) ** 2
        m2 = np.clip(m2, 0.0, None)
        var = m2[:, :count] / np.maximum(n_ref[:count] - 1, 1)
        sig = np.sqrt(var * (1.0 / wn + 1.0 / np.maximum(n_ref[:count], 1)))
        sens = np.any(np.abs(d - mu[:, :count]) > self.motion_sigma * sig + 1e-9, axis=0) & (n_ref[:count] >= wn)
        bad = np.flatnonzero(fail | sens)
        j = int(bad[0]) if len(bad) else count
        return j, (int(n_ref[j]), c + mu[:, j], m2[:, j])

    def _take_still(self, run: ImuBlock, count: int, ref: tuple[int, np.ndarray, np.ndarray]) -> None:
        """``count`` windows that passed, in the STATIC phase: as :meth:`_window` takes
        them one by one (FIFO, reference ``ref`` after them, position)."""
        self.windows += count
        self._ref.n, self._ref.mean, self._ref.m2 = ref
        wn = len(run) // count
        over = len(self._fifo) + count - self._guard_n  # windows that leave the FIFO
        while over > 0 and self._fifo:
            self._to_position(self._fifo.popleft(), batch=False)
            over -= 1
        if over > 0:
            self._to_position(run.select(slice(0, over * wn)), batch=False)
        for k in range(max(over, 0), count):
            self._fifo.append(run.select(slice(k * wn, (k + 1) * wn)))
        if self._pos_wait_n >= POS_BATCH_N:  # the run's windows in one batch, not cut at its size
            self._flush_position()

    @property
    def _pos(self) -> MeanAccumulator:
        """The current position's running means, with the windows that wait for them."""
        self._unearly()
        if self._pos_wait:
            self._flush_position()
        return self._pos_acc

    @_pos.setter
    def _pos(self, acc: MeanAccumulator) -> None:
        self._pos_acc, self._pos_wait, self._pos_wait_n = acc, [], 0
        self._early, self._early_left, self._before_early = deque(), [], None

    def _unearly(self) -> None:
        """The position's means without the FIFO's windows current_position put in them."""
        if self._before_early is None:
            return
        acc = self._before_early
        if self._early_left:
            acc.add(_join(self._early_left))
        self._pos_acc = acc
        self._early, self._early_left, self._before_early = deque(), [], None

    def stop_sharing(self) -> None:
        """``share_position`` off: the position's means as without it."""
        self.share_position = False
        self._unearly()

    def _flush_position(self) -> None:
        waiting = self._pos_wait
        self._pos_acc.add(_join(waiting))
        self._pos_wait, self._pos_wait_n = [], 0

    def _start_turn(self) -> None:
        self._phase = _TURN
        self._calm = 0
        self._ref.reset()
        long_enough = self._pos.n > 1 and self._pos.duration_s >= self.min_window_s
        if long_enough:
            self._older = (self._prev, self._link)
            self._prev = _Position(self._pos, self._pos_t_before)
            self._turn = _Turn()
        elif self._prev is not None and self._link is not None:
            # too short to be a position: part of the turn from the previous one
            self._turn = self._link
            if self._pos.n > 0:
                self._turn.add_static(self._pos.gyro.mean, _Position(self._pos, self._pos_t_before).span_s)
        else:
            self._prev = None
            self._turn = None  # motion before any usable first position: nothing to integrate
        self._link = None
        self._pos = MeanAccumulator()

    def _close_turn(self) -> None:
        turn, self._turn = self._turn, None
        self._phase = _STATIC
        self._pos = MeanAccumulator()
        self._ref.reset()
        self._calm = 0
        self._link = turn
        if turn is None:
            return
        if np.degrees(np.linalg.norm(log_so3(turn.R))) < self.nudge_deg:
            # a nudge (a bump, or a false alarm), not a turn: the position before it is
            # part of the link from the one before that, if there is one
            self.nudges += 1
            frozen = self._prev
            assert frozen is not None  # a turn is measured from a frozen position
            older_prev, older_link = self._older
            self._older = (None, None)
            if older_prev is not None and older_link is not None:
                older_link.add_static(frozen.w, frozen.span_s)
                self._prev, self._link = older_prev, older_link.then(turn)
            else:
                self._prev, self._link = None, None  # restart the first position
            return
        self.turns_seen += 1

    @property
    def samples(self) -> int:
        if self._before_early is not None:  # as _pos.n, without forming it
            n = self._before_early.n + sum(int(w.valid.sum()) for w in self._early_left)
        else:
            n = self._pos.n
        n += sum(len(w) for w in self._fifo)
        if self._prev is not None and self._link is not None:
            n += self._prev.n
        return n

    # ------------------------------------------------------------ solution
    def current_position(self) -> MeanAccumulator:
        """The current position's means with the windows still in the guard FIFO (a copy).
        Sharing (``share_position``), the FIFO's windows go into the position's means here
        (all valid; the means before them are kept, for a motion): asked at most once per
        guard_s (auto: per solve), every sample enters the means once."""
        new = list(self._fifo)[len(self._early):]
        if self.share_position and all(w.valid.all() for w in new):
            if new and not self._early:
                pos = self._pos  # (the windows out of the FIFO, flushed)
                if pos.n == 0:
                    return self._current_position()
                self._before_early, self._early_left = pos.copy(), []
            elif new and self._early_left and self._before_early is not None:
                # asked again within guard_s: the means before the FIFO move on (bounded)
                self._before_early.add(_join(self._early_left))
                self._early_left = []
            if new:
                self._pos_acc.add(_join(new))
                self._early.extend(new)
            if self._early:
                return self._pos_acc.copy()
        return self._current_position()

    def current_position_size(self, then: Sequence[ImuBlock] = ()) -> tuple[int, float]:
        """Samples and ``duration_s`` of :meth:`current_position` (with the blocks ``then``
        after it), without forming it (the accumulator's formula on the same valid samples)."""
        acc = self._pos_acc
        n, t_first, t_last = acc.n, acc.t_first, acc.t_last
        for w in [*self._pos_wait, *list(self._fifo)[len(self._early):], *then]:
            if len(w) and w.valid.all():  # (the common case, without the index array)
                n += len(w)
                t_first = float(w.t_s[0]) if t_first is None else t_first
                t_last = float(w.t_s[-1])
                continue
            ok = np.flatnonzero(w.valid)
            if len(ok):
                n += len(ok)
                t_first = float(w.t_s[ok[0]]) if t_first is None else t_first
                t_last = float(w.t_s[ok[-1]])
        if n < 2 or t_first is None or t_last is None:
            return n, 0.0
        return n, (t_last - t_first) + (t_last - t_first) / (n - 1)

    def _current_position(self) -> MeanAccumulator:
        acc = self._pos.copy()
        if self._fifo:
            acc.add(_join(list(self._fifo)))
        return acc

    def solution(self) -> Solution:
        if not self._ready:
            raise AlignmentError("two-position: too few samples")
        if self._phase == _TURN:
            if self._prev is None:
                raise AlignmentError("two-position: the unit is moving; no stationary first position yet")
            raise AlignmentError(f"two-position: turning (first position {self._prev.duration_s:.1f} s); "
                                 "waiting for the second position")
        cur = self._current_position()
        if self._prev is None or self._link is None:
            raise AlignmentError(f"two-position: no turn found: one stationary position of {cur.duration_s:.1f} s; "
                                 "turn the unit by about 180 deg about the vertical and hold it still")
        if cur.n < 2 or cur.duration_s < self.min_second_s:
            raise AlignmentError(f"two-position: second position {cur.duration_s:.1f} s of the {self.min_second_s:.0f} s needed")
        check_stationary_means(self._prev.acc, self.site)
        check_stationary_means(cur, self.site)
        return solve_two_position(self.site, self._prev, _Position(cur), self._link, self.profile,
                                  self.min_turn_deg, method=self.name)
