"""The engine's navigation mode: after the first alignment the heading is never dropped
because the unit moves.

At the first solution the pipeline starts a :class:`~gyroservice.nav.Navigator` from it
(its covariance, the sensor profile) and from then on hands it every classifier window,
verdict first (``set_motion``: ZUPT while still, zero mean displacement while swaying,
free inertial while moving), and every aiding record (:meth:`NavigationMode.aid`).
Refinement and re-alignment are decided in :mod:`gyroservice.engine.realignment`.

Two rates, one path (docs/design/navigation.md, "In the daemon"):

- the navigator integrates whole windows as the classifier judges them (1 s of data by
  default, cut at the same global sample counts however the input is read), so its
  state is bit-for-bit the same for the live daemon, ``process`` per step and
  ``replay``'s ``process_stepped``;
- after each window its attitude anchors the pipeline's
  :class:`~gyroservice.engine.follow.AttitudeFollower`, which carries it with the gyro to
  the latest sample: what is published (heading, roll, pitch, rate of turn) is the
  attitude at the last sample read, at the output rates, never a window late.

States (:class:`~gyroservice.state.DaemonState`) after each window: DEGRADED when the
heading's 1-sigma is above ``[navigation] degraded_sigma_deg`` or, with aiding
configured, no aiding record was accepted for ``[aiding] lost_after_s`` of data; else
NAVIGATING on a MOVING verdict, ALIGNED on a still or swaying one. All three publish.

In place or under way (docs/design/navigation.md, "In place or under way"): the classifier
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

On a still or swaying base the aligner goes on after the first alignment (the standing
refinement, :class:`~gyroservice.engine.realignment.RealignMode`): its better heading
restarts the navigator (docs/design/navigation.md, "Refinement"), unless it would move the
heading by more than ``REFINE_JUMP_SIGMAS`` of the two headings' combined sigma (then it
is logged, counted and not applied: one of the two is wrong, and the navigator, which has
held the heading since, is not thrown away for it). A re-alignment is asked for only by
the sigma (above the limit, and grown by ``REALIGN_GROWTH`` since the navigator's start)
or by ``[alignment] realign_interval_s``, never by motion. The aligner then collects the windows
it accepts in place (a moving window restarts it, the heading keeps flowing from the
navigator); its solution replaces the navigator's state (a new navigator from it) when it
was asked by the interval, or when its heading sigma is below the navigator's and the jump
passes the same test.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..aiding.records import AidingRecord
from ..earth import Site, radii_m
from ..nav import Navigator, NavigatorOptions
from ..nav.measurements import chi2_threshold
from ..nav.navigator import NavSnapshot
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
#: On a still base the navigator takes this many consecutive still windows in one pass
#: (Navigator.update_still: one mechanisation pass, one filter epoch, one ZUPT), the
#: groups counted from the first still window after any other; the published attitude
#: is followed from the last pass end meanwhile (docs/design/navigation.md, "Still passes")
STILL_PASS_WINDOWS = 10


def major_group(window_n: int, rate_hz: float, major_rate_hz: float) -> int:
    """Samples per major interval: the divisor of ``window_n`` closest to
    ``rate_hz / major_rate_hz`` (so a window always ends on a major epoch and the
    navigator's state is exactly at the window's end)."""
    want = max(1, int(round(rate_hz / major_rate_hz)))
    divisors = [d for d in range(1, window_n + 1) if window_n % d == 0]
    return min(divisors, key=lambda d: (abs(d - want), d))


@dataclass(frozen=True)
class NavigationOptions:
    """What a navigator run needs besides the data: the navigator's filter options
    (``[navigation.filter]``), the heading 1-sigma above which it is DEGRADED (deg,
    ``[navigation] degraded_sigma_deg``), whether aiding is configured and after how many
    seconds of data without an accepted record it counts as lost (``[aiding] lost_after_s``), and
    the site, sensor profile, input rate (Hz) and classifier window (samples) it runs at."""

    filter: NavigatorOptions
    degraded_sigma_deg: float
    aiding_expected: bool
    lost_after_s: float
    site: Site
    profile: Any
    rate_hz: float
    window_n: int


class NavigationMode:
    """One navigator run, from a solution at sample count ``count`` (data time ``t_s``)."""

    def __init__(
        self,
        options: NavigationOptions,
        solution: Any,
        count: int,
        t_s: float,
        previous: NavigationMode | None = None,
        under_way: tuple[Site, np.ndarray] | None = None,
    ) -> None:
        o = options
        self.options = o
        g = major_group(o.window_n, o.rate_hz, o.filter.major_rate_hz)
        opts = o.filter.model_copy(update={"major_rate_hz": o.rate_hz / g, "batch_s": 0.0})
        site = o.site
        v0 = None
        if under_way is not None:  # aligned under way (engine.under_way): where it is, how fast
            site, v0 = under_way
            opts = opts.model_copy(
                update={
                    "gyrocompass_correlation": False,
                    "initial_velocity_sigma_mps": max(opts.initial_velocity_sigma_mps, opts.sog_sigma_mps),
                }
            )
        if (
            previous is not None
        ):  # a restart where the unit now stands (it may have travelled since the start)
            p = previous.snapshot
            site = Site(p.latitude_rad, p.longitude_rad, o.site.height_m)
        self.nav = Navigator(site, solution, o.profile, o.rate_hz, opts, t_s=t_s, v_ned_mps=v0)
        self.count = count  # sample count of the navigator's state
        self.started_count = count
        self.t_start_s = t_s
        self.sigma_limit_rad = math.radians(o.degraded_sigma_deg)
        self.aiding_expected = bool(o.aiding_expected)
        self.lost_after_s = float(o.lost_after_s)
        self._carried_aid_t_s: float | None = None  # the last accepted record's time before a restart
        self.snapshot: NavSnapshot = self.nav.state()
        self.start_sigma_rad = self.snapshot.heading_sigma_rad
        self.refine_sigma_rad = self.start_sigma_rad  # the heading sigma at the last refinement solve
        self.degraded_reason: str | None = None
        # in place or under way (window): a navigator starts in place (from an alignment on a
        # still or swaying base), "home" where it stands
        self.in_place = under_way is None
        self.home_rad = (self.snapshot.latitude_rad, self.snapshot.longitude_rad)
        self._stop_run_n = 0
        self._stop_run_needed = max(1, int(round(STOP_RUN_S * o.rate_hz)))
        self._zupt_sigma_mps = float(opts.zupt_sigma_mps)
        self._zupt_gate: float | None = None
        self._gate_probability = float(opts.gate_probability)
        self.under_way_reason: str | None = None if under_way is None else "aligned under way"
        # a navigator from a newer solution, waiting REFINE_HOLD_S before it is adopted (see
        # Pipeline._navigate_window): (mode, sample count when due, what it is: a RealignMode)
        self.candidate: tuple[NavigationMode, int, Any] | None = None
        self.solution = solution  # the solution this navigator started from
        # still windows waiting for their pass (never with aiding: a record must meet the
        # state at its own time, within max_aid_age_s)
        self.still_pass_n = STILL_PASS_WINDOWS * o.window_n if not self.aiding_expected else 0
        self._still: list[ImuBlock] = []
        self._still_n = 0
        # a restart from a refined solution carries the run's counters and aiding clock
        self.carried: dict[str, dict[str, int]] = {}
        self.carried_sources: dict[str, dict[str, int]] = {}
        if previous is not None:
            previous.flush()  # its waiting still windows count in the run's measurements
            self.carried = previous.counters()
            self.carried_sources = previous.source_counters()
            self.t_start_s, self._carried_aid_t_s = previous.t_start_s, previous.last_aid_t_s

    @property
    def last_aid_t_s(self) -> float | None:
        """Data time of the last aiding record the filter used (over restarts from refined
        solutions); None: none yet."""
        a, b = self._carried_aid_t_s, self.nav.last_accepted_t_s
        return b if a is None else a if b is None else max(a, b)

    def source_counters(self) -> dict[str, dict[str, int]]:
        """used / rejected aiding records per record source since navigation started (over
        restarts from refined solutions)."""
        out = {k: dict(v) for k, v in self.carried_sources.items()}
        for source, (used, rejected) in self.nav.aid_sources.items():
            o = out.setdefault(source, {"used": 0, "rejected": 0})
            o["used"] += used
            o["rejected"] += rejected
        return out

    def counters(self) -> dict[str, dict[str, int]]:
        """received / used / rejected / reacquired per measurement kind since navigation started (over
        restarts from refined solutions)."""
        out = {k: dict(v) for k, v in self.carried.items()}
        for kind, c in self.snapshot.counters.items():
            o = out.setdefault(kind, {"received": 0, "used": 0, "rejected": 0})
            for key in ("received", "used", "rejected", "reacquired"):
                o[key] = o.get(key, 0) + int(c.get(key, 0))
        return out

    def aid(self, record: AidingRecord) -> None:
        if self.candidate is not None:
            self.candidate[0].aid(record)
        self.flush()
        self.nav.aid(record)

    def window(self, win: ImuBlock, verdict: BaseMotion) -> NavSnapshot | None:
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
                log.info(
                    "under way (%s): no ZUPT, mean displacement, refinement or re-alignment until it stops",
                    why,
                    extra={"event": "under_way", "speed_mps": speed},
                )
            return self.in_place
        if self._zupt_gate is None:
            self._zupt_gate = chi2_threshold(self._gate_probability, 2)
        d2 = speed * speed / (s.velocity_sigma_mps**2 + self._zupt_sigma_mps**2)
        if verdict is not BaseMotion.MOVING and speed < UNDER_WAY_MPS and d2 <= self._zupt_gate:
            self._stop_run_n += samples
        else:
            self._stop_run_n = 0
        if self._stop_run_n >= self._stop_run_needed:
            self.in_place, self.under_way_reason = True, None
            self.home_rad = (s.latitude_rad, s.longitude_rad)
            log.info(
                "stopped: speed %.3f m/s for %.0f s; in place again",
                speed,
                self._stop_run_n / (self._stop_run_needed / STOP_RUN_S),
                extra={"event": "stopped", "speed_mps": speed},
            )
        return self.in_place

    def _distance_m(self, s: NavSnapshot) -> float:
        """Horizontal distance (m) of snapshot ``s`` from home."""
        rm, rn = radii_m(s.latitude_rad)
        dn = (s.latitude_rad - self.home_rad[0]) * (rm + s.height_m)
        de = (
            (((s.longitude_rad - self.home_rad[1] + math.pi) % (2.0 * math.pi)) - math.pi)
            * (rn + s.height_m)
            * math.cos(s.latitude_rad)
        )
        return math.hypot(dn, de)

    def flush(self) -> NavSnapshot | None:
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
            why = (
                f"heading sigma {math.degrees(s.heading_sigma_rad):.3g} deg above "
                f"{math.degrees(self.sigma_limit_rad):.3g} deg"
            )
        elif self.aiding_expected:
            ref = self.t_start_s if self.last_aid_t_s is None else max(self.last_aid_t_s, self.t_start_s)
            if t_s - ref > self.lost_after_s:
                why = f"aiding lost ({t_s - ref:.0f} s without an accepted record)"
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

    def status(self) -> dict[str, Any]:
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
            "measurements": {
                kind: {
                    k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in (c | totals[kind]).items()
                }
                for kind, c in s.counters.items()
            },
        }
