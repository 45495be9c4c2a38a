"""The start under way: while nothing is aligned yet and the aiding says the base is moving
(SOG above ``UNDER_WAY_SOG_MPS``; a speed log alone does not start it: the fit needs a course
to begin, the log only bridges a gap in the SOG/COG as a weaker velocity), the pipeline's
windows go to the in-motion alignment (:class:`~gyroservice.aligners.in_motion.InMotionAligner`,
state ``ALIGNING_UNDER_WAY``, nothing published) instead of the still or swaying methods, which
would carry the gyrocompass speed error v_N / (R W cos L). Once its heading 1-sigma is below
``HANDOVER_SIGMA_DEG`` (and it has at least ``MIN_FIT_S`` of aiding), the pipeline hands over
to the navigator (:class:`~gyroservice.engine.navigation.NavigationMode`) with that attitude,
the fit's velocity and position, no still-gyrocompass correlations, and a heading covariance
``HANDOVER_SIGMA_GROWTH`` times the fit's: the navigation filter then goes on with the same
SOG/COG and fixes. The start is then ``under way``.

Back to the still methods: the aiding's speed below ``STOPPED_SOG_MPS`` for ``STOPPED_S`` of
data, or no speed record for ``LOST_S`` (the fit is dropped: a still or swaying base aligns as
it always did; nothing without aiding).

Pure engine: no asyncio, no config (the pipeline builds it from its options).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..aiding.records import AidingRecord, SpeedCourse
from ..aligners.in_motion import METHOD, InMotionAligner, InMotionEstimate, InMotionOptions
from ..earth import Site
from ..samples import ImuBlock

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
#: the navigator starts with this many times the fit's heading sigma (its linear model
#: needs a heading error it does not underrate; the fit's sigma is first order)
HANDOVER_SIGMA_GROWTH = 1.5
#: after the hand-over the fit goes on while the navigator is under way; every this many
#: windows it is solved, and its heading restarts the navigator when its grown sigma is
#: below REFINE_GAIN x the navigator's and the two agree within REFINE_JUMP_SIGMAS of their
#: combined sigma (on a straight leg the fit's sigma falls as T^-2.5, faster than the
#: navigation filter's with its bias and current states)
FOLLOW_EVERY_WINDOWS = 5
REFINE_GAIN = 0.9
REFINE_JUMP_SIGMAS = 3.0
#: a re-seat's heading sigma is this many times the fit's (the fit is already below a degree:
#: no linearisation to allow for, only the first-order sigma's own error)
RESEAT_SIGMA_GROWTH = 1.2
#: recent aiding records kept to meet the first window of a start under way (s of data)
KEEP_S = 3.0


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
        self.last_estimate = None

    def window(self, win: ImuBlock) -> Handover | None:
        """One window to the fit (the kept records first, at the start): the hand-over when
        the heading is good enough, else None."""
        first = self.aligner.t_s is None
        self.aligner.update(win)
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

    def follow(self, win: ImuBlock, heading_rad: float, heading_sigma_rad: float) -> Any | None:
        """After the hand-over: one window to the fit; every ``FOLLOW_EVERY_WINDOWS`` the
        fit's :class:`~gyroservice.aligners.base.Solution` (sigma grown) when it should
        restart the navigator (heading ``heading_rad``, 1-sigma ``heading_sigma_rad``), else
        None. A fit that would move the heading by more than ``REFINE_JUMP_SIGMAS`` is
        refused (logged, counted) and the fit ends: one of the two is wrong."""
        if not self.following:
            return None
        self.aligner.update(win)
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
        grown = est.heading_sigma_rad * RESEAT_SIGMA_GROWTH
        if not grown < REFINE_GAIN * heading_sigma_rad:
            return None
        jump = (est.heading_rad - heading_rad + math.pi) % (2.0 * math.pi) - math.pi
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
        sol = est.solution()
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
            "records_too_late": self.aligner.dropped,
        }
