"""The daemon's navigation mode: after the first alignment the heading is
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

In place or under way (docs/navigation.md, "In place or under way"): the classifier
sees only what the IMU feels, and a ship steaming straight in a swell feels like one
swaying at its mooring. The navigator's own velocity and displacement decide: once its
speed is clearly not zero (``UNDER_WAY_MPS`` and 3 of its sigmas) or it has moved more
than ``AWAY_M`` (and 3 position sigmas) from where it last stood, it is under way, and
stays so until a run of ``STOP_RUN_S`` of windows whose zero-velocity innovation is small
(speed below ``UNDER_WAY_MPS`` and within the ZUPT gate) says it has stopped. Under way
every window goes to the navigator as moving (no ZUPT, no zero mean displacement) and the
aligner takes none: no refinement, no re-alignment, no restart of the navigator (an
aligner's solution under way carries the gyrocompass speed error v_N / (R W cos L), and
with speed aiding the navigator's own filter is the gyrocompass that accounts for the
transport rate).

On a still or swaying base the aligner goes on after the first alignment (``REFINE``):
its better heading restarts the navigator (docs/navigation.md, "Refinement"), unless it
would move the heading by more than ``REFINE_JUMP_SIGMAS`` of the two headings' combined
sigma (then it is logged, counted and not applied: one of the two is wrong, and the
navigator, which has held the heading since, is not thrown away for it).
A re-alignment is asked for only by the sigma (above the limit, and grown by
``REALIGN_GROWTH`` since the navigator's start) or by
``[alignment] realign_interval_s``, never by motion. The aligner then collects the windows
it accepts in place (a moving window restarts it, the heading keeps flowing from the
navigator); its solution replaces the navigator's state (a new navigator from it) when it
was asked by the interval, or when its heading sigma is below the navigator's and the jump
passes the same test.
"""

from __future__ import annotations

import logging
import math

from ..nav import Navigator
from ..samples import ImuBlock
from ..state import BaseMotion, DaemonState

log = logging.getLogger("gyroservice.daemon")

#: Above this speed (m/s, the navigator's estimate, and 3 of its sigmas) the unit is under
#: way, whatever the classifier calls the window (see NavigationMode.window)
UNDER_WAY_MPS = 0.2
#: ... and so it is once it is this far (m, horizontal, and 3 position sigmas) from where it
#: last stood (a creep below UNDER_WAY_MPS; a hull's excursions on its mooring are metres)
AWAY_M = 20.0
#: Under way, a run of this much data (s) of windows the classifier does not call moving, with
#: the navigator's speed below UNDER_WAY_MPS and its zero-velocity innovation within the ZUPT
#: gate, says the unit has stopped (in place again: ZUPT, mean displacement, refinement)
STOP_RUN_S = 10.0
#: A refinement (or a re-alignment asked by the sigma) that would move the heading by more
#: than this many of the combined sigma sqrt(sigma_aligner^2 + sigma_navigator^2) is not
#: applied (logged, counted): two consistent estimates differ by more with probability 0.3 %
REFINE_JUMP_SIGMAS = 3.0
#: A refinement or re-alignment takes effect this long (s of data) after its solve, and only
#: if the unit has stayed in place meanwhile: a navigator from the solution runs beside the
#: published one until then. A departure is seen (UNDER_WAY_MPS) 7-20 s after the speed-up
#: begins (a smooth 60 s speed-up to 5 m/s; 0.01 m/s^2), and a solve whose last seconds were
#: already that speed-up carries its acceleration as a tilt (0.1 m/s^2: 0.6 deg, times tan L
#: in heading on a swaying base): such a solution is dropped, not adopted.
REFINE_HOLD_S = 30.0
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
        site = pipe.site
        if previous is not None:  # a restart where the unit now stands (it may have travelled since the start)
            from ..earth import Site

            p = previous.snapshot
            site = Site(p.latitude_rad, p.longitude_rad, pipe.site.height_m)
        self.nav = Navigator(site, solution, pipe.profile, pipe.rate_hz, opts, t_s=t_s)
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
        # in place or under way (window): a navigator starts in place (from an alignment on a
        # still or swaying base), "home" where it stands
        self.in_place = True
        self.home_rad = (self.snapshot.latitude_rad, self.snapshot.longitude_rad)
        self._stop_run_n = 0
        self._stop_run_needed = max(1, int(round(STOP_RUN_S * pipe.rate_hz)))
        self._zupt_sigma_mps = float(opts.zupt_sigma_mps)
        self._zupt_gate = None
        self._gate_probability = float(opts.gate_probability)
        self.under_way_reason: str | None = None
        # a navigator from a newer solution, waiting REFINE_HOLD_S before it is adopted (see
        # navigate_window): (mode, sample count when due, what it is: "refinement" or the re-alignment's why)
        self.candidate: tuple[NavigationMode, int, str] | None = None
        self.solution = solution  # the solution this navigator started from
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
        if self.candidate is not None:
            self.candidate[0].aid(record)
        self.flush()
        self.last_aid_t_s = record.t_s if self.last_aid_t_s is None else max(self.last_aid_t_s, record.t_s)
        self.nav.aid(record)

    def window(self, win, verdict: BaseMotion):
        """One classifier window (an ImuBlock) with its verdict: the snapshot after it,
        or None while a still window waits for its pass (``STILL_PASS_WINDOWS``; any
        other window first flushes the waiting ones).

        A hull at constant speed on a straight course looks still (calm water) or swaying
        (a swell) to the IMU: while the navigator is under way (:meth:`judge_place`) every
        verdict is taken as MOVING (no ZUPT, no zero mean displacement)."""
        if not self.judge_place(verdict, len(win)):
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

    def judge_place(self, verdict: BaseMotion, samples: int) -> bool:
        """Whether the unit is in place for a window of ``samples`` with the classifier's
        ``verdict``, from the navigator's state before it (module docstring): in place, it
        leaves once its speed is above ``UNDER_WAY_MPS`` and 3 velocity sigmas, or it is
        ``AWAY_M`` and 3 position sigmas from home; under way, it is back in place after
        ``STOP_RUN_S`` of windows not called moving whose horizontal velocity passes the
        zero-velocity gate with a speed below ``UNDER_WAY_MPS`` (home is then where it
        stopped)."""
        s = self.snapshot
        v = s.velocity_ned_mps
        speed = math.hypot(float(v[0]), float(v[1]))
        if self.in_place:
            away = self._distance_m(s)
            why = None
            if speed > max(UNDER_WAY_MPS, 3.0 * s.velocity_sigma_mps):
                why = f"speed {speed:.2f} m/s"
            elif away > max(AWAY_M, 3.0 * s.position_sigma_m):
                why = f"{away:.0f} m from where it stood"
            if why is not None:
                self.in_place, self._stop_run_n, self.under_way_reason = False, 0, why
                log.info("under way (%s): no ZUPT, mean displacement, refinement or re-alignment until it stops",
                         why, extra={"event": "under_way", "speed_mps": speed})
            return self.in_place
        if self._zupt_gate is None:
            from ..nav.measurements import chi2_threshold

            self._zupt_gate = chi2_threshold(self._gate_probability, 2)
        d2 = speed * speed / (s.velocity_sigma_mps ** 2 + self._zupt_sigma_mps ** 2)
        if verdict is not BaseMotion.MOVING and speed < UNDER_WAY_MPS and d2 <= self._zupt_gate:
            self._stop_run_n += samples
        else:
            self._stop_run_n = 0
        if self._stop_run_n >= self._stop_run_needed:
            self.in_place, self.under_way_reason = True, None
            self.home_rad = (s.latitude_rad, s.longitude_rad)
            log.info("stopped: speed %.3f m/s for %.0f s; in place again", speed, self._stop_run_n / (
                self._stop_run_needed / STOP_RUN_S), extra={"event": "stopped", "speed_mps": speed})
        return self.in_place

    def _distance_m(self, s) -> float:
        """Horizontal distance (m) of snapshot ``s`` from home."""
        from ..earth import radii_m

        rm, rn = radii_m(s.latitude_rad)
        dn = (s.latitude_rad - self.home_rad[0]) * (rm + s.height_m)
        de = (((s.longitude_rad - self.home_rad[1] + math.pi) % (2.0 * math.pi)) - math.pi) * (
            rn + s.height_m) * math.cos(s.latitude_rad)
        return math.hypot(dn, de)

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
        if not self.in_place:
            return DaemonState.NAVIGATING, f"under way ({self.under_way_reason})"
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
            "in_place": self.in_place,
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
    _install(pipe, NavigationMode(pipe, solution, count, t_s, previous=pipe.nav), count, t_s, verdict)
    s = pipe.nav.snapshot
    log.info("navigating from the alignment: heading %.3f deg (sigma %.3f deg)", math.degrees(s.heading_rad),
             math.degrees(s.heading_sigma_rad), extra={"event": "navigating", "heading_sigma_deg":
                                                         math.degrees(s.heading_sigma_rad)})


def _install(pipe, mode: NavigationMode, count: int, t_s: float, verdict: BaseMotion | None) -> None:
    """``mode`` becomes the pipeline's navigator at sample ``count`` (its state there): the
    follower anchored there, the published attitude its own."""
    from .pipeline import Published

    pipe.nav = mode
    pipe._since_solve = 0
    pipe._nav_samples = 0
    pipe._realign_wanted = REFINE
    s = mode.snapshot
    if pipe._follower is not None:
        pipe._anchors.append((count, s.C_bn.T))
    p = pipe.published
    pipe.published = Published(s.heading_rad, p.rate_rad_s, s.roll_rad, s.pitch_rad, s.heading_rad,
                               s.heading_sigma_rad)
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
    if nm.candidate is not None:
        adopted = _candidate_window(pipe, nm, win, verdict, count, t_s)
        if adopted is not nm:
            nm, s = adopted, adopted.snapshot
    verdict = nm.nav.motion  # a cruise the classifier calls still, or any window under way, is moving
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


def _candidate_window(pipe, nm: NavigationMode, win, verdict: BaseMotion, count: int, t_s: float) -> NavigationMode:
    """The waiting candidate navigator takes the window too; it is dropped when the unit
    has gone under way, adopted (the pipeline's navigator from now on) once due. Returns
    the navigator that publishes after this window."""
    cand, due, what = nm.candidate  # type: ignore[misc]
    cand.window(win, verdict)
    if not nm.in_place:
        nm.candidate = None
        pipe.refinements_dropped += 1
        log.info("%s dropped: the unit went under way within %.0f s of its solve (its data may hold the departure)",
                 "refinement" if what == REFINE else f"re-alignment ({what})", REFINE_HOLD_S,
                 extra={"event": "refinement_dropped"})
        return nm
    if count < due:
        return nm
    nm.candidate = None
    cand.flush()
    cand.in_place, cand.home_rad = True, nm.home_rad
    s = cand.snapshot
    pipe.solution = cand.solution
    if what == REFINE:
        pipe.refinements += 1
        log.debug("refined while navigating: heading %.4f deg (sigma %.4f deg; the navigator had %.4f deg)",
                  math.degrees(s.heading_rad), math.degrees(s.heading_sigma_rad),
                  math.degrees(nm.snapshot.heading_sigma_rad))
    else:
        pipe.realignments += 1
        pipe._nav_samples = 0
        log.info("re-aligned (%s): heading %.3f deg (sigma %.3f deg; the navigator had %.3f deg)", what,
                 math.degrees(s.heading_rad), math.degrees(s.heading_sigma_rad),
                 math.degrees(nm.snapshot.heading_sigma_rad),
                 extra={"event": "realigned", "heading_deg": math.degrees(s.heading_rad),
                        "heading_sigma_deg": math.degrees(s.heading_sigma_rad)})
    realign = pipe._realign_wanted
    _install(pipe, cand, count, t_s, verdict)
    pipe._realign_wanted = realign
    return cand


def _propose(pipe, sol, count: int, t_s: float, verdict: BaseMotion, what: str) -> None:
    """A navigator from ``sol`` (at sample ``count``) waits beside the published one for
    ``REFINE_HOLD_S`` (see navigate_window); ``what``: REFINE or the re-alignment's why."""
    nm = pipe.nav
    cand = NavigationMode(pipe, sol, count, t_s, previous=nm)
    cand.solution = sol
    nm.candidate = (cand, count + max(1, int(round(REFINE_HOLD_S * pipe.rate_hz))), what)


def _refine_due(pipe) -> bool:
    """Whether the standing refinement solves at this window (REFINE_DATA_GROWTH); never
    while a candidate from the last solve waits."""
    since = pipe._since_solve
    if since < pipe.refine_samples or pipe.nav.candidate is not None:
        return False
    if pipe.aligned_samples >= REFINE_DATA_GROWTH * (pipe.aligned_samples - since):  # the data at the last solve
        return True
    return pipe.nav.snapshot.heading_sigma_rad >= REFINE_NAV_GROWTH * pipe.nav.refine_sigma_rad


def _realign_window(pipe, win, event, verdict: BaseMotion, count: int, t_s: float) -> None:
    """A window for the re-alignment: the aligner takes what it accepts (a window it does
    not take restarts a method that needs an unbroken still run); with enough data its
    solution replaces the navigator's state when asked by the interval or when better."""
    from ..errors import AlignmentError

    needs = pipe.needs
    if not pipe.nav.in_place or (pipe._realign_wanted == REFINE and verdict is BaseMotion.MOVING):
        # the aligner is for a still or swaying base where the unit stands: motion, or being
        # under way whatever the classifier says, starts it over (the navigator carries the
        # heading; an aligner under way would carry the speed error v_N / (R W cos L))
        if pipe.aligned_samples:
            pipe.aligner.reset()
            pipe.aligned_samples = 0
            pipe._since_solve = 0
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
        if sol.heading_sigma_deg < REFINE_GAIN * nav_sigma_deg and _jump_ok(pipe, sol, "refinement"):
            _propose(pipe, sol, count, t_s, verdict, REFINE)
        return
    if why == "interval":  # an explicit fresh start: applied whatever the jump, which is logged
        adopt = True
        jump_deg, combined_deg = _jump(pipe, sol)
        log.info("periodic re-alignment: heading %.3f deg from the navigator's (combined sigma %.3f deg)", jump_deg,
                 combined_deg, extra={"event": "realignment_jump", "jump_deg": jump_deg})
    else:
        adopt = sol.heading_sigma_deg < nav_sigma_deg and _jump_ok(pipe, sol, "re-alignment")
    pipe._realign_wanted = REFINE  # either way the aligner goes on with this data
    pipe._nav_samples = 0
    if not adopt:
        log.info("re-alignment kept the navigator: its sigma %.3f deg, the new alignment's %.3f deg",
                 nav_sigma_deg, sol.heading_sigma_deg)
        return
    _propose(pipe, sol, count, t_s, verdict, why)


def _jump_ok(pipe, sol, what: str) -> bool:
    """Whether restarting the navigator from ``sol`` moves the heading by at most
    ``REFINE_JUMP_SIGMAS`` of the combined sigma (the down component of the rotation vector
    between the two attitudes, NED, at this sample). If not: logged, counted
    (``pipe.refinements_refused``), not applied."""
    jump_deg, combined_deg = _jump(pipe, sol)
    if abs(jump_deg) <= REFINE_JUMP_SIGMAS * combined_deg:
        return True
    s = pipe.nav.snapshot
    pipe.refinements_refused += 1
    log.warning("%s not applied: the aligner's heading %.3f deg (sigma %.3f deg) is %.3f deg from the navigator's "
                "(sigma %.3f deg), more than %.0f of their combined sigma %.3f deg; the navigator goes on", what,
                sol.heading_deg, sol.heading_sigma_deg, jump_deg, math.degrees(s.heading_sigma_rad),
                REFINE_JUMP_SIGMAS, combined_deg,
                extra={"event": "refinement_refused", "jump_deg": jump_deg, "combined_sigma_deg": combined_deg})
    return False


def _jump(pipe, sol) -> tuple[float, float]:
    """(heading jump, combined sigma) in deg of a restart from ``sol`` now: the down
    component of the rotation vector from the navigator's attitude to the solution's (NED),
    and sqrt(sigma_solution^2 + sigma_navigator^2)."""
    import numpy as np

    from ..attitude import attitude_error_ned

    nm = pipe.nav
    nm.flush()  # the navigator's state at this sample (waiting still windows in)
    s = nm.snapshot
    jump_deg = math.degrees(float(attitude_error_ned(np.asarray(sol.C_bn, dtype=float), s.C_bn)[2]))
    return jump_deg, math.hypot(float(sol.heading_sigma_deg), math.degrees(s.heading_sigma_rad))
