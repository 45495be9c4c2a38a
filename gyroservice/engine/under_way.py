"""The start under way: while nothing is aligned yet and the aiding says the base is moving
(SOG above ``UNDER_WAY_SOG_MPS``; a speed log alone does not start it: the fit needs a course
to begin, the log only bridges a gap in the SOG/COG as a weaker velocity), the pipeline's
windows go to the in-motion alignment (:class:`~gyroservice.aligners.in_motion.InMotionAligner`,
state ``ALIGNING_UNDER_WAY``, nothing published), and to the configured north finder as well,
whose solution is corrected for the gyrocompass speed error v_N / (R W cos L)
(:mod:`gyroservice.engine.speed_correction`), from a first window of ``FIRST_WINDOW_S``
(:meth:`UnderWayStart.takes_first_answer`); whichever is ready first starts the navigator
(:meth:`UnderWayStart.gyrocompass_handover` for the north finder). Once the fit's heading 1-sigma is below
``HANDOVER_SIGMA_DEG`` (and it has at least ``MIN_FIT_S`` of aiding), the pipeline hands over
to the navigator (:class:`~gyroservice.engine.navigation.NavigationMode`) with that attitude,
the fit's velocity and position, no still-gyrocompass correlations, and a heading covariance
``HANDOVER_SIGMA_GROWTH`` times the fit's: the navigation filter then goes on with the same
SOG/COG and fixes. The start is then ``under way``. After the hand-over the fit goes on,
and a swaying-base gyrocompass of its own (``sway``, corrected for the speed, restarted by a
turn) beside it; their headings, weighed together with their common error (the
accelerometers' bias instability, which both read as heading), restart the navigator where
it stands when they know the heading better than it (``FOLLOW_EVERY_WINDOWS``).

Back to the still methods: the aiding's speed below ``STOPPED_SOG_MPS`` for ``STOPPED_S`` of
data, or no speed record for ``LOST_S`` (the fit is dropped: a still or swaying base aligns as
it always did; nothing without aiding).

Pure engine: no asyncio, no config (the pipeline builds it from its options).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..aiding.records import AidingRecord, SpeedCourse
from ..aligners.base import make_aligner
from ..aligners.in_motion import METHOD, InMotionAligner, InMotionEstimate, InMotionOptions
from ..aligners.sway_model import accel_flicker_heading_var_rad2
from ..earth import Site
from ..errors import AlignmentError
from ..quat import exp_so3
from ..samples import ImuBlock
from ..state import BaseMotion
from ..stationarity import MotionEvent

log = logging.getLogger("gyroservice.daemon")

#: the aiding speed (m/s) above which a base with no heading yet aligns under way
UNDER_WAY_SOG_MPS = 0.5
#: below this speed (m/s) for STOPPED_S of data the start under way gives up (still methods)
STOPPED_SOG_MPS = 0.2
STOPPED_S = 10.0
#: no speed record for this long (s of data): the start under way gives up
LOST_S = 5.0
#: the fit's heading 1-sigma (deg) at which the navigator takes over
HANDOVER_SIGMA_DEG = 1.0
#: ... and the least aiding time (s) the fit spans then
MIN_FIT_S = 20.0
#: the navigator starts with this many times the fit's heading sigma: 1, the fit's sigma
#: carries what it used to leave out (the accelerometers' bias instability, read as heading
#: on a straight leg); with 1.5 the published sigma at 60 s with turns was 1.27 x the RMS
#: error of 12 runs, with 1 it is 1.06 x (docs/reports/start-at-sea.md); at the hand-over
#: limit of 1 deg the filter's linearisation error (1e-4 rad) is far below the sigma
HANDOVER_SIGMA_GROWTH = 1.0
#: after the hand-over the fit goes on while the navigator is under way; every this many
#: windows it is solved, and its heading restarts the navigator when its grown sigma is
#: below REFINE_GAIN x the navigator's and the two agree within REFINE_JUMP_SIGMAS of their
#: combined sigma (on a straight leg the fit's sigma falls as T^-2.5, faster than the
#: navigation filter's with its bias and current states)
FOLLOW_EVERY_WINDOWS = 5
REFINE_GAIN = 0.9
REFINE_JUMP_SIGMAS = 3.0
#: a re-seat's heading sigma is this many times the fit's (with the gyrocompass's): 1, as
#: HANDOVER_SIGMA_GROWTH (1.2 stood in for the bias instability the fit's sigma now has)
RESEAT_SIGMA_GROWTH = 1.0
#: the swaying-base gyrocompass beside the fit (its own ``sway`` aligner, every window since
#: the start under way or the last turn, corrected for the speed): from this much data (s)
#: its heading is weighed with the fit's in a re-seat (inverse variance: the two see the
#: heading through different physics, the gyros' Earth rate and the aiding's velocity), if
#: the two agree within REFINE_JUMP_SIGMAS of their combined sigma
GYROCOMPASS_MIN_S = 60.0
#: recent aiding records kept to meet the first window of a start under way (s of data)
KEEP_S = 3.0
#: while aligning under way the north finder answers from this much data (s; the configured
#: window if that is shorter), taken when its heading 1-sigma (corrected for the speed) is
#: below HANDOVER_SIGMA_DEG, else it goes on to its configured window: with no heading at
#: all a first one sooner is worth more than a full window's accuracy, and the fit and the
#: navigator refine it as the data goes on (on a straight leg at 45 N the swaying-base bound
#: at 60 s is 0.11 deg for the FOG class, docs/reports/start-at-sea.md)
FIRST_WINDOW_S = 60.0


def first_window_s(duration_s: float) -> float:
    """The north finder's window (s) while aligning under way, for a configured one of
    ``duration_s`` (s): :data:`FIRST_WINDOW_S` or the configured one if shorter."""
    return min(float(duration_s), FIRST_WINDOW_S)


@dataclass(frozen=True)
class Handover:
    """What the navigator starts from: the fit (``estimate``) and the alignment
    :class:`~gyroservice.aligners.base.Solution` made from it (heading sigma grown), the site
    where it stands (its height from the fix or the configured site), the velocity (NED
    m/s), and how long the alignment under way took (s of IMU data)."""

    estimate: InMotionEstimate
    solution: Any
    site: Site
    velocity_ned_mps: np.ndarray
    aligning_s: float


class UnderWayStart:
    """The start under way's decisions and its fit (module docstring). ``site``: the
    configured site (the latitude until a fix); ``profile``: the sensor profile (its turn-on
    biases in the fit's sigma; None: none); ``sog_sigma_mps`` / ``cog_sigma_deg`` /
    ``stw_sigma_mps``: the aiding's noise (the navigator's filter options)."""

    def __init__(
        self,
        rate_hz: float,
        site: Site,
        profile: Any,
        *,
        sog_sigma_mps: float,
        cog_sigma_deg: float,
        stw_sigma_mps: float,
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.site = site
        opts = InMotionOptions(
            sog_sigma_mps=sog_sigma_mps, cog_sigma_deg=cog_sigma_deg, stw_sigma_mps=stw_sigma_mps
        )
        self.aligner = InMotionAligner(
            rate_hz,
            site.latitude_rad,
            site.longitude_rad,
            site.height_m,
            gyro_bias_sigma_rad_s=float(getattr(profile, "gyro_bias_sigma_rad_s", 0.0) or 0.0),
            accel_bias_sigma_mps2=float(getattr(profile, "accel_bias_sigma_mps2", 0.0) or 0.0),
            accel_bias_instability_mps2=float(getattr(profile, "accel_bias_instability_mps2", 0.0) or 0.0),
            options=opts,
        )
        self.active = False
        self._recent: list[AidingRecord] = []
        self._speed: tuple[float, float] | None = None  # (t_s, m/s) of the latest speed record
        self._slow_since_s: float | None = None
        self.started_t_s: float | None = None  # data time the current attempt began
        self.attempts = 0
        self.handover: dict[str, Any] | None = None  # the status of the hand-over, once done
        self.last_estimate: InMotionEstimate | None = None
        #: the fit goes on after the hand-over (see FOLLOW_EVERY_WINDOWS)
        self.following = False
        self._follow_n = 0
        self.refinements = 0
        self.refinements_refused = 0
        #: the swaying-base gyrocompass beside the fit (GYROCOMPASS_MIN_S)
        self.gyrocompass = make_aligner("sway", site, profile)
        self.accel_bias_instability_mps2 = float(getattr(profile, "accel_bias_instability_mps2", 0.0) or 0.0)
        self._gyrocompass_n = 0  # samples in it since its last restart
        self.gyrocompass_weighed = 0  # re-seats with its heading weighed in
        self.gyrocompass_disagreed = 0  # solves where it and the fit disagreed (the fit alone)

    # ---------------------------------------------------------------- inputs
    def aid(self, record: AidingRecord) -> None:
        """An aiding record while nothing is aligned: its speed for the decision, kept a few
        seconds for the start, handed to the fit while aligning under way."""
        if isinstance(record, SpeedCourse):  # a log alone does not start it (no course: speedlog's)
            self._note_speed(record.t_s, record.sog_mps)
        if self.active or self.following:
            self.aligner.aid(record)
        else:
            self._recent.append(record)
            cut = record.t_s - KEEP_S
            self._recent = [r for r in self._recent if r.t_s >= cut]

    def _note_speed(self, t_s: float, speed_mps: float) -> None:
        if self._speed is None or t_s >= self._speed[0]:
            self._speed = (t_s, speed_mps)
        if speed_mps < STOPPED_SOG_MPS:
            if self._slow_since_s is None:
                self._slow_since_s = t_s
        else:
            self._slow_since_s = None

    # ---------------------------------------------------------------- decisions
    def takes(self, t_end_s: float) -> bool:
        """Whether the window ending at data time ``t_end_s`` goes to the start under way
        (starting it, or ending it: then False and the still methods take it)."""
        sp = self._speed
        fresh = sp is not None and t_end_s - sp[0] <= LOST_S
        if not self.active:
            if fresh and sp is not None and sp[1] > UNDER_WAY_SOG_MPS:
                self._start(t_end_s)
                return True
            return False
        why = None
        if not fresh:
            why = f"no speed record for {LOST_S:.0f} s"
        elif self._slow_since_s is not None and t_end_s - self._slow_since_s >= STOPPED_S:
            why = f"speed below {STOPPED_SOG_MPS} m/s for {STOPPED_S:.0f} s"
        if why is not None:
            self.stop(why)
            return False
        return True

    def _start(self, t_s: float) -> None:
        self.aligner.reset()
        self._gyrocompass_restart()
        self.active = True
        self.attempts += 1
        self.started_t_s = t_s
        self.last_estimate = None
        assert self._speed is not None
        log.info(
            "aligning under way (speed %.2f m/s): the still methods wait",
            self._speed[1],
            extra={"event": "aligning_under_way", "speed_mps": self._speed[1]},
        )

    def stop(self, why: str) -> None:
        """End the attempt (the fit is dropped)."""
        if self.active:
            log.info(
                "alignment under way given up: %s", why, extra={"event": "under_way_given_up", "reason": why}
            )
        self.active = False
        self.following = False
        self.aligner.reset()
        self._gyrocompass_restart()
        self.last_estimate = None

    def _gyrocompass_restart(self) -> None:
        self.gyrocompass.reset()
        self._gyrocompass_n = 0

    def _gyrocompass_window(self, win: ImuBlock, event: MotionEvent | None) -> None:
        """One window to the gyrocompass beside the fit (``event``: the classifier's, None
        when still). A definite MOVING window (a turn, a speed change) restarts it: its speed
        correction holds for a constant velocity over its data."""
        if event is not None and event.verdict is BaseMotion.MOVING and not event.provisional:
            self._gyrocompass_restart()
            return
        self.gyrocompass.update(win)
        self._gyrocompass_n += len(win)

    def _gyrocompass_solution(self, correct: Callable[[Any], Any]) -> Any | None:
        """The gyrocompass's solution corrected for the speed by ``correct`` (the pipeline's
        speed correction), once it has GYROCOMPASS_MIN_S of data; else None."""
        if self._gyrocompass_n < GYROCOMPASS_MIN_S * self.rate_hz:
            return None
        try:
            sol = correct(self.gyrocompass.solution())
        except AlignmentError:
            return None
        sigma_deg = float(sol.heading_sigma_deg)
        return sol if math.isfinite(sigma_deg) and sigma_deg > 0.0 else None

    def window(self, win: ImuBlock, event: MotionEvent | None = None) -> Handover | None:
        """One window to the fit (the kept records first, at the start) and to the
        gyrocompass beside it (``event``: the classifier's for the window, None when still):
        the hand-over when the fit's heading is good enough, else None."""
        first = self.aligner.t_s is None
        self.aligner.update(win)
        self._gyrocompass_window(win, event)
        if first:
            for r in self._recent:
                self.aligner.aid(r)
            self._recent = []
        est = self.aligner.estimate()
        self.last_estimate = est
        if est is None or est.duration_s < MIN_FIT_S:
            return None
        if math.degrees(est.heading_sigma_rad) > HANDOVER_SIGMA_DEG:
            return None
        sol = est.solution()
        sol = replace(sol, heading_sigma_deg=sol.heading_sigma_deg * HANDOVER_SIGMA_GROWTH)
        started = self.started_t_s if self.started_t_s is not None else est.t_s
        aligning_s = float(win.t_s[-1]) - started + len(win) / self.rate_hz
        site = Site(est.latitude_rad, est.longitude_rad, est.height_m)
        self.handover = {
            "t_s": est.t_s,
            "aligning_s": round(aligning_s, 3),
            "fit_s": round(est.duration_s, 3),
            "heading_sigma_deg": round(math.degrees(est.heading_sigma_rad), 4),
            "velocity_source": est.velocity_source,
            "method": METHOD,
        }
        self.active = False
        self.following = True
        self._follow_n = 0
        log.info(
            "aligned under way: heading %.3f deg (sigma %.3f deg) after %.0f s, method %s",
            math.degrees(est.heading_rad),
            math.degrees(est.heading_sigma_rad),
            aligning_s,
            METHOD,
            extra={
                "event": "aligned_under_way",
                "heading_deg": math.degrees(est.heading_rad),
                "heading_sigma_deg": math.degrees(est.heading_sigma_rad),
                "aligning_s": aligning_s,
            },
        )
        return Handover(est, sol, site, est.velocity_ned_mps, aligning_s)

    def takes_first_answer(self, solution: Any, full_window: bool) -> bool:
        """Whether the north finder's ``solution`` (its heading sigma corrected for the speed)
        may start the navigator now: always from its configured window (``full_window``) or
        when not aligning under way; from the shorter first window (:data:`FIRST_WINDOW_S`)
        only with a heading 1-sigma below :data:`HANDOVER_SIGMA_DEG`."""
        if not self.active or full_window:
            return True
        sigma_deg = float(solution.heading_sigma_deg)
        return math.isfinite(sigma_deg) and sigma_deg <= HANDOVER_SIGMA_DEG

    def gyrocompass_handover(self, solution: Any, t_end_s: float) -> Handover | None:
        """The pipeline's own north finder solved first (its windows go to it as well while
        the fit collects: on a straight leg at constant speed the swaying-base gyrocompass,
        corrected for the speed by :mod:`gyroservice.engine.speed_correction`, knows the
        heading sooner than the velocity match, whose heading comes from the Earth's rotation
        seen through the GNSS noise alone). The navigator starts from ``solution`` (at data
        time ``t_end_s``) with the fit's velocity and position, and the fit goes on as after
        its own hand-over. None: not aligning under way, or no fit yet to give them."""
        est = self.last_estimate
        if not self.active or est is None:
            return None
        started = self.started_t_s if self.started_t_s is not None else est.t_s
        aligning_s = float(t_end_s) - started
        self.handover = {
            "t_s": float(t_end_s),
            "aligning_s": round(aligning_s, 3),
            "fit_s": round(est.duration_s, 3),
            "heading_sigma_deg": round(float(solution.heading_sigma_deg), 4),
            "velocity_source": est.velocity_source,
            "method": solution.method_used or solution.method,
        }
        self.active = False
        self.following = True
        self._follow_n = 0
        log.info(
            "aligned under way by %s: heading %.3f deg (sigma %.3f deg) after %.0f s",
            self.handover["method"],
            float(solution.heading_deg),
            float(solution.heading_sigma_deg),
            aligning_s,
            extra={"event": "aligned_under_way", "aligning_s": aligning_s, "method": self.handover["method"]},
        )
        site = Site(est.latitude_rad, est.longitude_rad, est.height_m)
        return Handover(est, solution, site, est.velocity_ned_mps, aligning_s)

    def follow(
        self,
        win: ImuBlock,
        heading_rad: float,
        heading_sigma_rad: float,
        event: MotionEvent | None = None,
        correct: Callable[[Any], Any] | None = None,
    ) -> Any | None:
        """After the hand-over: one window to the fit and to the gyrocompass beside it
        (``event``: the classifier's for the window); every ``FOLLOW_EVERY_WINDOWS`` the
        fit's :class:`~gyroservice.aligners.base.Solution`, with the gyrocompass's heading
        (corrected for the speed by ``correct``; None: not used) weighed in
        (GYROCOMPASS_MIN_S), sigma grown, when it should restart the navigator (heading
        ``heading_rad``, 1-sigma ``heading_sigma_rad``), else None. One that would move the
        heading by more than ``REFINE_JUMP_SIGMAS`` is refused (logged, counted) and the fit
        ends: one of the two is wrong."""
        if not self.following:
            return None
        self.aligner.update(win)
        self._gyrocompass_window(win, event)
        self._follow_n += 1
        if self._follow_n % FOLLOW_EVERY_WINDOWS:
            return None
        est = self.aligner.estimate()
        if est is None:
            return None
        self.last_estimate = est
        if est.duration_s >= self.aligner.options.max_duration_s:
            self.following = False  # the longest fit kept: the navigator goes on alone
            self.aligner.reset()
            self._gyrocompass_restart()
        sol = est.solution()
        psi_rad, sigma_rad = est.heading_rad, est.heading_sigma_rad
        gc = None if correct is None else self._gyrocompass_solution(correct)
        gc_weighed = False
        if gc is not None:
            psi_gc_rad, sigma_gc_rad = float(gc.euler_rad[2]), math.radians(float(gc.heading_sigma_deg))
            d = (psi_gc_rad - psi_rad + math.pi) % (2.0 * math.pi) - math.pi
            var_f, var_g = sigma_rad**2, sigma_gc_rad**2
            # their common error: the accelerometers' bias instability, read by both as heading
            # over the data they share (the shorter span: the gyrocompass restarts at a turn)
            common = min(
                est.heading_drift_sigma_rad**2,
                accel_flicker_heading_var_rad2(
                    self.accel_bias_instability_mps2, 0.0, self.site, self._gyrocompass_n / self.rate_hz
                ),
                var_f,
                var_g,
            )
            var_d = var_f + var_g - 2.0 * common
            if var_d > 0.0 and abs(d) <= REFINE_JUMP_SIGMAS * math.sqrt(var_d):
                w = min(max((var_f - common) / var_d, 0.0), 1.0)
                psi_rad += w * d
                sigma_rad = math.sqrt(max(var_f + w * w * var_d - 2.0 * w * (var_f - common), common))
                C_nb = exp_so3(np.array([0.0, 0.0, w * d])) @ np.asarray(sol.C_bn, dtype=float).T
                sol = replace(sol, C_bn=C_nb.T, heading_sigma_deg=math.degrees(sigma_rad))
                gc_weighed = True
            else:
                self.gyrocompass_disagreed += 1
                log.debug(
                    "under way: the gyrocompass (%.3f deg, sigma %.3f) and the fit (%.3f deg, sigma %.3f) "
                    "disagree: the fit alone",
                    math.degrees(psi_gc_rad),
                    math.degrees(sigma_gc_rad),
                    math.degrees(est.heading_rad),
                    math.degrees(est.heading_sigma_rad),
                )
        grown = sigma_rad * RESEAT_SIGMA_GROWTH
        if not grown < REFINE_GAIN * heading_sigma_rad:
            return None
        jump = (psi_rad - heading_rad + math.pi) % (2.0 * math.pi) - math.pi
        limit = REFINE_JUMP_SIGMAS * math.hypot(grown, heading_sigma_rad)
        if abs(jump) > limit:
            self.refinements_refused += 1
            self.following = False
            self.aligner.reset()
            log.warning(
                "under-way fit refused: it would move the heading by %.3f deg (limit %.3f deg)",
                math.degrees(jump),
                math.degrees(limit),
                extra={"event": "under_way_refinement_refused", "jump_deg": math.degrees(jump)},
            )
            return None
        self.refinements += 1
        self.gyrocompass_weighed += gc_weighed
        return replace(sol, heading_sigma_deg=sol.heading_sigma_deg * RESEAT_SIGMA_GROWTH)

    def status(self) -> dict[str, Any]:
        """The ``under_way`` block: whether it is aligning, since when, the fit's heading
        sigma so far, the hand-over once done."""
        e = self.last_estimate
        return {
            "method": METHOD,
            "aligning": self.active,
            "since_t_s": self.started_t_s if self.active else None,
            "attempts": self.attempts,
            "fit_s": None if e is None else round(e.duration_s, 3),
            "heading_sigma_deg": None if e is None else round(math.degrees(e.heading_sigma_rad), 4),
            "handover": self.handover,
            "following": self.following,
            "refinements": self.refinements,
            "refinements_refused": self.refinements_refused,
            "gyrocompass_weighed": self.gyrocompass_weighed,
            "gyrocompass_disagreed": self.gyrocompass_disagreed,
            "records_too_late": self.aligner.dropped,
        }
