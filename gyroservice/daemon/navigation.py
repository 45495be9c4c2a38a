"""The daemon's navigation mode (issue 12): after the first alignment the heading is
never dropped because the unit moves.

At the first solution the pipeline starts a :class:`~gyroservice.nav.Navigator` from it
(its covariance, the sensor profile) and from then on hands it every classifier window,
verdict first (``set_motion``: ZUPT while still, zero mean displacement while swaying,
free inertial while moving), and every aiding record (:meth:`NavigationMode.aid`).

Two rates, one path (docs/navigation.md, "In the daemon"):

- the navigator integrates whole windows as the classifier judges them (1 s of data by
  default, cut at the same global sample counts however the input is read), so its
  state is bit-for-bit the same for the live daemon, ``process`` per step and
  ``replay``'s ``process_stepped``;
- after each window its attitude anchors the pipeline's
  :class:`~gyroservice.nav.follow.AttitudeFollower`, which carries it with the gyro to
  the latest sample: what is published (heading, roll, pitch, rate of turn) is the
  attitude at the last sample read, at the output rates, never a window late.

States (:class:`~gyroservice.state.DaemonState`) after each window: DEGRADED when the
heading's 1-sigma is above ``[navigation] degraded_sigma_deg`` or, with aiding
configured, no aiding record came for ``[aiding] lost_after_s`` of data; else
NAVIGATING on a MOVING verdict, ALIGNED on a still or swaying one. All three publish.

On a still or swaying base the aligner goes on after the first alignment (``REFINE``):
its better heading restarts the navigator (docs/navigation.md, "Refinement").
A re-alignment is asked for only by the sigma (above the limit, and grown by
``REALIGN_GROWTH`` since the navigator's start) or by
``[alignment] realign_interval_s``, never by motion. The aligner then collects the windows
it accepts (a moving window restarts it, the heading keeps flowing from the navigator);
its solution replaces the navigator's state (a new navigator from it) when it was asked by
the interval, or when its heading sigma is below the navigator's.
"""

from __future__ import annotations

import logging
import math

from ..nav import Navigator
from ..samples import ImuBlock
from ..state import BaseMotion, DaemonState

log = logging.getLogger("gyroservice.daemon")

#: Above this speed (m/s, the navigator's estimate) a window the classifier calls still is
#: cruising, not standing (see NavigationMode.window)
UNDER_WAY_MPS = 0.2
#: A sigma above the limit asks for a re-alignment only once it has grown past this
#: multiple of the sigma the navigator started with (a new alignment of the same unit
#: cannot beat its own floor: a unit whose alignment is above the limit is DEGRADED, and
#: re-aligns only when navigation has made it worse)
REALIGN_GROWTH = 1.25
#: The standing collection after the first alignment: the aligner goes on with every
#: window it accepts (a still or swaying base), solves every REFINE_EVERY_S, and the
#: navigator restarts from its solution when that heading sigma is below REFINE_GAIN times
#: the navigator's (docs/navigation.md, "In the daemon")
REFINE = "refine"
REFINE_GAIN = 0.9
#: ... but not at every REFINE_EVERY_S once that brings nothing new: the next solve waits
#: until the aligner's data have grown by REFINE_DATA_GROWTH since its last solve (its sigma
#: falls as 1 / sqrt(data), so 1.25 is the step REFINE_GAIN can resolve: a refinement comes
#: at most one such step late) or the navigator's sigma has grown by REFINE_NAV_GROWTH over
#: its value then (a navigator that drifts meets the aligner's sigma from above). A still
#: hour: ~30 solves instead of 360.
REFINE_DATA_GROWTH = 1.25
REFINE_NAV_GROWTH = 1.1
#: On a still base the navigator takes this many consecutive still windows in one pass
#: (Navigator.update_still: one mechanisation pass, one filter epoch, one ZUPT), the
#: groups counted from the first still window after any other; the published attitude
#: is followed from the last pass end meanwhile (docs/navigation.md, "Still passes")
STILL_PASS_WINDOWS = 10


def major_group(window_n: int, rate_hz: float, major_rate_hz: float) -> int:
    """Samples per major interval: the divisor of ``window_n`` closest to
    ``rate_hz / major_rate_hz`` (so a window always ends on a major epoch and the
    navigator's state is exactly at the window's end)."""
    want = max(1, int(round(rate_hz / major_rate_hz)))
    divisors = [d for d in range(1, window_n + 1) if window_n % d == 0]
    return min(divisors, key=lambda d: (abs(d - want), d))


class NavigationMode:
    """One navigator run, from a solution at sample count ``count`` (data time ``t_s``)."""

    def __init__(self, pipe, solution, count: int, t_s: float, previous: "NavigationMode | None" = None) -> None:
        nc = pipe.cfg.navigation
        g = major_group(pipe.monitor.window_n, pipe.rate_hz, nc.filter.major_rate_hz)
        opts = nc.filter.model_copy(update={"major_rate_hz": pipe.rate_hz / g, "batch_s": 0.0})
        self.nav = Navigator(pipe.site, solution, pipe.profile, pipe.rate_hz, opts, t_s=t_s)
        self.count = count  # sample count of the navigator's state
        self.started_count = count
        self.t_start_s = t_s
        self.sigma_limit_rad = math.radians(nc.degraded_sigma_deg)
        self.aiding_expected = bool(pipe.cfg.aiding.enabled)
        self.lost_after_s = float(pipe.cfg.aiding.lost_after_s)
        self.last_aid_t_s: float | None = None
        self.snapshot = self.nav.state()
        self.start_sigma_rad = self.snapshot.heading_sigma_rad
        self.refine_sigma_rad = self.start_sigma_rad  # the heading sigma at the last refinement solve
        self.degraded_reason: str | None = None
        # still windows waiting for their pass (never with aiding: a record must meet the
        # state at its own time, within max_aid_age_s)
        self.still_pass_n = STILL_PASS_WINDOWS * pipe.monitor.window_n if not self.aiding_expected else 0
        self._still: list = []
        self._still_n = 0
        # a restart from a refined solution (REFINE) carries the run's counters and aiding clock
        self.carried: dict[str, dict[str, int]] = {}
        if previous is not None:
            previous.flush()  # its waiting still windows count in the run's measurements
            self.carried = previous.counters()
            self.t_start_s, self.last_aid_t_s = previous.t_start_s, previous.last_aid_t_s

    def counters(self) -> dict[str, dict[str, int]]:
        """received / used / rejected / reacquired per measurement kind since navigation started (over
        restarts from refined solutions)."""
        out = {k: dict(v) for k, v in self.carried.items()}
        for kind, c in self.snapshot.counters.items():
            o = out.setdefault(kind, {"received": 0, "used": 0, "rejected": 0})
            for key in ("received", "used", "rejected", "reacquired"):
                o[key] = o.get(key, 0) + int(c.get(key, 0))
        return out

    def aid(self, record) -> None:
        self.flush()
        self.last_aid_t_s = record.t_s if self.last_aid_t_s is None else max(self.last_aid_t_s, record.t_s)
        self.nav.aid(record)

    def window(self, win, verdict: BaseMotion):
        """One classifier window (an ImuBlock) with its verdict: the snapshot after it,
        or None while a still window waits for its pass (``STILL_PASS_WINDOWS``; any
        other window first flushes the waiting ones).

        A hull at constant speed on a straight course looks still to the IMU: a STILL
        verdict while the navigator's own speed is clearly not zero (above
        ``UNDER_WAY_MPS`` and 3 of its sigmas) is taken as MOVING (no ZUPT)."""
        s = self.snapshot
        v = s.velocity_ned_mps
        speed = math.hypot(float(v[0]), float(v[1]))
        if verdict is BaseMotion.STILL and speed > max(UNDER_WAY_MPS, 3.0 * s.velocity_sigma_mps):
            verdict = BaseMotion.MOVING
        if verdict is BaseMotion.STILL and self.nav.motion is BaseMotion.STILL and self.still_pass_n:
            self._still.append(win)
            self._still_n += len(win)
            self.count += len(win)
            return self.flush() if self._still_n >= self.still_pass_n else None
        self.flush()
        self.nav.set_motion(verdict)
        self.nav.update(win)
        self.count += len(win)
        self.snapshot = s = self.nav.state()
        return s

    def flush(self):
        """The waiting still windows into the navigator (one pass): the snapshot after
        them, None when none waited."""
        if not self._still:
            return None
        block = ImuBlock.concat(self._still) if len(self._still) > 1 else self._still[0]
        self._still, self._still_n = [], 0
        if not self.nav.update_still(block):
            self.nav.update(block)
        self.snapshot = s = self.nav.state()
        return s

    def state_for(self, verdict: BaseMotion, t_s: float) -> tuple[DaemonState, str]:
        """The state (and why) after a window with ``verdict`` ending at data time ``t_s``."""
        s = self.snapshot
        why = None
        if not s.heading_sigma_rad <= self.sigma_limit_rad:
            why = (f"heading sigma {math.degrees(s.heading_sigma_rad):.3g} deg above "
                   f"{math.degrees(self.sigma_limit_rad):.3g} deg")
        elif self.aiding_expected:
            ref = self.t_start_s if self.last_aid_t_s is None else max(self.last_aid_t_s, self.t_start_s)
            if t_s - ref > self.lost_after_s:
                why = f"aiding lost ({t_s - ref:.0f} s without a record)"
        self.degraded_reason = why
        if why is not None:
            return DaemonState.DEGRADED, why
        if verdict is BaseMotion.MOVING:
            return DaemonState.NAVIGATING, "moving"
        return DaemonState.ALIGNED, f"navigating, base {verdict.value}"

    @property
    def sigma_exceeded(self) -> bool:
        return not self.snapshot.heading_sigma_rad <= self.sigma_limit_rad

    def status(self) -> dict:
        s = self.snapshot
        totals = self.counters()
        v = s.velocity_ned_mps
        return {
            "active": True,
            "since_t_s": self.t_start_s,
            "t_s": s.t_s,
            "heading_sigma_deg": math.degrees(s.heading_sigma_rad),
            "tilt_sigma_deg": math.degrees(s.tilt_sigma_rad),
            "velocity_ned_mps": [round(float(x), 4) for x in v],
            "speed_mps": round(float(math.hypot(v[0], v[1])), 4),
            "latitude_deg": math.degrees(s.latitude_rad),
            "longitude_deg": math.degrees(s.longitude_rad),
            "height_m": round(float(s.height_m), 3),
            "position_sigma_m": round(s.position_sigma_m, 3),
            "gyro_bias_body_dph": [round(math.degrees(float(b)) * 3600.0, 5) for b in s.gyro_bias_body_rad_s],
            "degraded_reason": self.degraded_reason,
            "measurements": {kind: {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                    for k, v in (c | totals[kind]).items()}
                             for kind, c in s.counters.items()},
        }


def heading_rate(heading0_rad: float | None, heading1_rad: float | None, samples: int,
                 rate_hz: float) -> float | None:
    """Rate of turn (rate of change of heading, rad/s) between two published headings
    ``samples`` apart; None without both. The same floats for ``process`` and
    ``process_stepped``."""
    if heading0_rad is None or heading1_rad is None or samples <= 0:
        return None
    d = (heading1_rad - heading0_rad + math.pi) % (2.0 * math.pi) - math.pi
    return d * rate_hz / samples


def start_navigation(pipe, solution, count: int, t_s: float, verdict: BaseMotion | None = None) -> None:
    """A navigator for ``pipe`` from ``solution``, its state at sample ``count`` (the
    last window's ``verdict``); the follower is anchored there. The aligner goes on with
    the data it has (the standing ``REFINE`` collection, see navigate_window)."""
    import numpy as np

    from .pipeline import Published

    pipe.nav = NavigationMode(pipe, solution, count, t_s, previous=pipe.nav)
    pipe._since_solve = 0
    pipe._nav_samples = 0
    pipe._realign_wanted = REFINE
    if pipe._follower is not None:
        pipe._anchors.append((count, np.asarray(solution.C_bn, dtype=float).T))
    p = pipe.published
    s = pipe.nav.snapshot
    pipe.published = Published(s.heading_rad, p.rate_rad_s, s.roll_rad, s.pitch_rad, s.heading_rad,
                               s.heading_sigma_rad)
    log.info("navigating from the alignment: heading %.3f deg (sigma %.3f deg)", math.degrees(s.heading_rad),
             math.degrees(s.heading_sigma_rad), extra={"event": "navigating", "heading_sigma_deg":
                                                         math.degrees(s.heading_sigma_rad)})
    state, reason = pipe.nav.state_for(verdict or pipe.base_motion or BaseMotion.STILL, t_s)
    pipe._set_state(state, reason)


def navigate_window(pipe, win, event, count: int, t_s: float) -> None:
    """One classifier window while navigating (``event``: the classifier's, None when
    still); ``count`` / ``t_s``: sample count and data time at its end."""
    from .pipeline import Published

    verdict = BaseMotion.STILL if event is None else event.verdict
    nm = pipe.nav
    if verdict is BaseMotion.MOVING and nm.nav.motion is not BaseMotion.MOVING:
        pipe.motion_events += 1
        pipe.last_motion_reason = event.reason
    s = nm.window(win, verdict)
    verdict = nm.nav.motion  # a cruise the classifier calls still is moving
    if s is not None:  # else a still window waiting for its pass: the follower carries the last one
        if pipe._follower is not None:
            pipe._anchors.append((count, s.C_bn.T))
        pipe.published = Published(s.heading_rad, pipe.published.rate_rad_s, s.roll_rad, s.pitch_rad,
                                   s.heading_rad, s.heading_sigma_rad)
    state, why = nm.state_for(verdict, t_s)
    pipe._set_state(state, why)
    pipe._nav_samples += len(win)
    if pipe._realign_wanted in (None, REFINE):
        if (pipe._realign_wanted is None and nm.sigma_exceeded
                and nm.snapshot.heading_sigma_rad > REALIGN_GROWTH * nm.start_sigma_rad):
            pipe._realign_wanted = "sigma"
        elif pipe.realign_samples and pipe._nav_samples >= pipe.realign_samples:
            pipe._realign_wanted = "interval"
        if pipe._realign_wanted not in (None, REFINE):
            log.info("re-alignment asked (%s): collecting while the navigator publishes", pipe._realign_wanted)
            pipe.aligner.reset()
            pipe.aligned_samples = 0
    if pipe._realign_wanted is not None:
        _realign_window(pipe, win, event, verdict, count, t_s)


def _refine_due(pipe) -> bool:
    """Whether the standing refinement solves at this window (REFINE_DATA_GROWTH)."""
    since = pipe._since_solve
    if since < pipe.refine_samples:
        return False
    if pipe.aligned_samples >= REFINE_DATA_GROWTH * (pipe.aligned_samples - since):  # the data at the last solve
        return True
    return pipe.nav.snapshot.heading_sigma_rad >= REFINE_NAV_GROWTH * pipe.nav.refine_sigma_rad


def _realign_window(pipe, win, event, verdict: BaseMotion, count: int, t_s: float) -> None:
    """A window for the re-alignment: the aligner takes what it accepts (a window it does
    not take restarts a method that needs an unbroken still run); with enough data its
    solution replaces the navigator's state when asked by the interval or when better."""
    from ..aligners.base import AlignmentError

    needs = pipe.needs
    if pipe._realign_wanted == REFINE and verdict is BaseMotion.MOVING:
        # the refinement is for a still or swaying base: motion starts it over (the
        # navigator carries the heading through turns; no aligner work while under way)
        if pipe.aligned_samples:
            pipe.aligner.reset()
            pipe.aligned_samples = 0
        return
    taken = needs.takes(verdict)
    if needs.through_motion:
        pipe.aligner.update_window(win, verdict, provisional=bool(event is not None and event.provisional))
    elif taken:
        pipe.aligner.update(win)
    else:
        pipe.aligner.reset()
        pipe.aligned_samples = 0
    if not taken:
        return
    pipe.aligned_samples += len(win)
    pipe._since_solve += len(win)
    refine = pipe._realign_wanted == REFINE
    if pipe.aligned_samples < pipe.needed_samples or (refine and not _refine_due(pipe)):
        return
    pipe._since_solve = 0
    if refine:
        pipe.nav.refine_sigma_rad = pipe.nav.snapshot.heading_sigma_rad
    try:
        sol = pipe.aligner.solution()
    except AlignmentError as exc:
        if not needs.self_paced:
            pipe.alignment_errors += 1
            log.warning("re-alignment failed: %s; restarting it", exc)
            pipe.aligner.reset()
            pipe.aligned_samples = 0
        return
    nav_sigma_deg = math.degrees(pipe.nav.snapshot.heading_sigma_rad)
    why = pipe._realign_wanted
    if refine:
        # the aligner, still going on a still or swaying base, now knows the heading better
        # than the navigator (which refines on such a base only through ZUPT / the mean
        # displacement, far more slowly): the navigator restarts from it; else carry on
        if sol.heading_sigma_deg < REFINE_GAIN * nav_sigma_deg:
            pipe.refinements += 1
            pipe.solution = sol
            log.debug("refined while navigating: heading %.4f deg (sigma %.4f deg; the navigator had %.4f deg)",
                      sol.heading_deg, sol.heading_sigma_deg, nav_sigma_deg)
            start_navigation(pipe, sol, count, t_s, verdict)
        return
    adopt = why == "interval" or sol.heading_sigma_deg < nav_sigma_deg
    pipe._realign_wanted = REFINE  # either way the aligner goes on with this data
    pipe._nav_samples = 0
    if not adopt:
        log.info("re-alignment kept the navigator: its sigma %.3f deg, the new alignment's %.3f deg",
                 nav_sigma_deg, sol.heading_sigma_deg)
        return
    pipe.realignments += 1
    pipe.solution = sol
    log.info("re-aligned (%s): heading %.3f deg (sigma %.3f deg; the navigator had %.3f deg)", why,
             sol.heading_deg, sol.heading_sigma_deg, nav_sigma_deg,
             extra={"event": "realigned", "heading_deg": sol.heading_deg, "heading_sigma_deg": sol.heading_sigma_deg})
    start_navigation(pipe, sol, count, t_s, verdict)
