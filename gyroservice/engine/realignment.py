"""Every re-alignment and refinement decision of the engine, in one owner.

:class:`Realignment` holds what the aligner collects for once the first heading is out
(:class:`RealignMode`), the periodic re-alignment's clock (``[alignment]
realign_interval_s``, the one rule for both the north finder alone and navigation mode),
the counters the status shows, and the rules that decide whether a new solution is taken:

- the standing refinement (``REFINE``, navigation mode): the aligner goes on with every
  window it accepts; it solves when its data have grown by ``REFINE_DATA_GROWTH`` or the
  navigator's sigma by ``REFINE_NAV_GROWTH`` (:meth:`Realignment.refine_due`), and its
  solution restarts the navigator when its heading sigma is below ``REFINE_GAIN`` times
  the navigator's and the jump passes :meth:`Realignment.jump_ok`;
- a re-alignment asked by the sigma (above the limit and grown by ``REALIGN_GROWTH``) or by
  the interval (:meth:`Realignment.ask`): adopted when asked by the interval (whatever the
  jump, logged), or when better and the jump passes;
- the jump test: a restart that would move the heading by more than ``REFINE_JUMP_SIGMAS``
  of the combined sigma is refused (logged, counted).

Angles in the log and the jump are deg; sigmas rad unless named ``_deg``; durations in
samples at the input rate. No I/O, no configuration: the engine hands it numbers.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..attitude import attitude_error_ned

log = logging.getLogger("gyroservice.daemon")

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
#: The navigator restarts from the standing refinement's solution when that heading sigma
#: is below REFINE_GAIN times the navigator's (docs/navigation.md, "In the daemon")
REFINE_GAIN = 0.9
#: ... but not at every refinement period once that brings nothing new: the next solve waits
#: until the aligner's data have grown by REFINE_DATA_GROWTH since its last solve (its sigma
#: falls as 1 / sqrt(data), so 1.25 is the step REFINE_GAIN can resolve: a refinement comes
#: at most one such step late) or the navigator's sigma has grown by REFINE_NAV_GROWTH over
#: its value then (a navigator that drifts meets the aligner's sigma from above). A still
#: hour: ~30 solves instead of 360.
REFINE_DATA_GROWTH = 1.25
REFINE_NAV_GROWTH = 1.1


#: brings the navigator to this sample; its C_b^n (3, 3) and heading sigma (rad) there
NavNow = Callable[[], tuple[np.ndarray, float]]


class RealignMode(enum.Enum):
    """What the aligner collects for once a heading is out."""

    #: nothing: the first alignment, or the north finder alone between its solves
    NONE = "none"
    #: navigation mode's standing collection: a better heading restarts the navigator
    REFINE = "refine"
    #: a re-alignment asked because the navigator's sigma grew above the limit
    SIGMA = "sigma"
    #: a re-alignment asked by ``[alignment] realign_interval_s``
    INTERVAL = "interval"

    @property
    def realigning(self) -> bool:
        """A re-alignment (not the standing refinement) is collecting."""
        return self in (RealignMode.SIGMA, RealignMode.INTERVAL)


class Realignment:
    """Mode, periodic clock, counters and decision rules (module docstring).

    ``interval_samples``: the periodic re-alignment's period in samples (None: off);
    ``refine_samples``: the refinement period in samples (the aligner solves at most this
    often once aligned)."""

    def __init__(self, interval_samples: int | None, refine_samples: int) -> None:
        self.interval_samples = interval_samples
        self.refine_samples = refine_samples
        self.mode = RealignMode.NONE
        self.nav_samples = 0  # samples since the navigator's start (the interval's clock while navigating)
        self.realignments = 0
        self.refinements = 0  # navigator restarts from the aligner's better heading (REFINE)
        self.refinements_refused = 0  # ... not applied: the heading would have jumped (REFINE_JUMP_SIGMAS)
        self.refinements_dropped = 0  # ... dropped: the unit went under way before it was due (REFINE_HOLD_S)
        self._nav_sigma_rad = (
            math.nan
        )  # the navigator's heading sigma at the last jump measured (for its log)

    # ---------------------------------------------------------------- the one periodic rule
    def interval_due(self, samples_since: int) -> bool:
        """Whether the periodic re-alignment is due ``samples_since`` samples after the
        solution in use started (the alignment, or the navigator)."""
        return bool(self.interval_samples) and samples_since >= self.interval_samples  # type: ignore[operator]

    # ---------------------------------------------------------------- navigation mode
    def navigator_started(self) -> None:
        """A navigator from the first alignment: the standing refinement, the clock at 0."""
        self.mode = RealignMode.REFINE
        self.nav_samples = 0

    def stopped(self) -> None:
        """No solution any more (input restarted): nothing collects."""
        self.mode = RealignMode.NONE

    def ask(self, sigma_exceeded: bool, sigma_rad: float, start_sigma_rad: float, samples: int) -> bool:
        """After a navigated window of ``samples``: whether a re-alignment is asked now (the
        mode is then SIGMA or INTERVAL); the navigator's heading sigma ``sigma_rad`` against
        the one it started with."""
        self.nav_samples += samples
        if self.mode not in (RealignMode.NONE, RealignMode.REFINE):
            return False
        if self.mode is RealignMode.NONE and sigma_exceeded and sigma_rad > REALIGN_GROWTH * start_sigma_rad:
            self.mode = RealignMode.SIGMA
        elif self.interval_due(self.nav_samples):
            self.mode = RealignMode.INTERVAL
        if self.mode.realigning:
            log.info("re-alignment asked (%s): collecting while the navigator publishes", self.mode.value)
            return True
        return False

    def refine_due(
        self,
        aligned_samples: int,
        since_solve: int,
        candidate_waits: bool,
        nav_sigma_rad: float,
        refine_sigma_rad: float,
    ) -> bool:
        """Whether the standing refinement solves at this window (REFINE_DATA_GROWTH,
        REFINE_NAV_GROWTH); never while a candidate from the last solve waits."""
        if since_solve < self.refine_samples or candidate_waits:
            return False
        if aligned_samples >= REFINE_DATA_GROWTH * (
            aligned_samples - since_solve
        ):  # the data at the last solve
            return True
        return nav_sigma_rad >= REFINE_NAV_GROWTH * refine_sigma_rad

    def judge(
        self, sol: Any, nav_sigma_rad: float, nav_now: NavNow, *, under_way: bool = False
    ) -> RealignMode | None:
        """A solution of the collection against the navigator (its heading sigma
        ``nav_sigma_rad``; ``nav_now`` brings its state to this sample and gives its C_bn and
        heading sigma, asked only when a jump is to be measured): the mode to propose a
        navigator from it for (REFINE, SIGMA or INTERVAL), or None to keep the navigator. A
        finished re-alignment hands the collection back to the standing refinement.
        ``under_way``: the navigator or the aiding says the unit is under way; a solution
        then restarts nothing unless it was corrected for the speed (its details carry
        ``speed_correction``): a gyrocompass solution under way carries the speed error
        v_N / (R W cos L) (counted in ``refinements_dropped``)."""
        details = getattr(sol, "details", None)
        if under_way and not (isinstance(details, dict) and "speed_correction" in details):
            self.refinements_dropped += 1
            log.info(
                "%s solution not used: under way and not corrected for the speed",
                self.mode.value,
                extra={"event": "refinement_dropped"},
            )
            return None
        nav_sigma_deg = math.degrees(nav_sigma_rad)
        mode = self.mode
        if mode is RealignMode.REFINE:
            # the aligner, still going on a still or swaying base, now knows the heading better
            # than the navigator (which refines on such a base only through ZUPT / the mean
            # displacement, far more slowly): the navigator restarts from it; else carry on
            if sol.heading_sigma_deg < REFINE_GAIN * nav_sigma_deg and self.jump_ok(
                sol, nav_now, "refinement"
            ):
                return mode
            return None
        if (
            mode is RealignMode.INTERVAL
        ):  # an explicit fresh start: applied whatever the jump, which is logged
            adopt = True
            jump_deg, combined_deg = self.jump(sol, nav_now)
            log.info(
                "periodic re-alignment: heading %.3f deg from the navigator's (combined sigma %.3f deg)",
                jump_deg,
                combined_deg,
                extra={"event": "realignment_jump", "jump_deg": jump_deg},
            )
        else:
            adopt = sol.heading_sigma_deg < nav_sigma_deg and self.jump_ok(sol, nav_now, "re-alignment")
        self.mode = RealignMode.REFINE  # either way the aligner goes on with this data
        self.nav_samples = 0
        if not adopt:
            log.info(
                "re-alignment kept the navigator: its sigma %.3f deg, the new alignment's %.3f deg",
                nav_sigma_deg,
                sol.heading_sigma_deg,
            )
            return None
        return mode

    def adopted(self, what: RealignMode) -> None:
        """A navigator proposed for ``what`` took over (after REFINE_HOLD_S in place)."""
        if what is RealignMode.REFINE:
            self.refinements += 1
        else:
            self.realignments += 1
        self.nav_samples = 0  # the interval counts from the navigator in use

    def dropped(self) -> None:
        """A proposed navigator was dropped: the unit went under way before it was due."""
        self.refinements_dropped += 1

    def jump_ok(self, sol: Any, nav_now: NavNow, what: str) -> bool:
        """Whether restarting the navigator from ``sol`` moves the heading by at most
        ``REFINE_JUMP_SIGMAS`` of the combined sigma. If not: logged, counted
        (``refinements_refused``), not applied."""
        jump_deg, combined_deg = self.jump(sol, nav_now)
        if abs(jump_deg) <= REFINE_JUMP_SIGMAS * combined_deg:
            return True
        self.refinements_refused += 1
        log.warning(
            "%s not applied: the aligner's heading %.3f deg (sigma %.3f deg) is %.3f deg from the "
            "navigator's (sigma %.3f deg), more than %.0f of their combined sigma %.3f deg; the navigator "
            "goes on",
            what,
            sol.heading_deg,
            sol.heading_sigma_deg,
            jump_deg,
            math.degrees(self._nav_sigma_rad),
            REFINE_JUMP_SIGMAS,
            combined_deg,
            extra={"event": "refinement_refused", "jump_deg": jump_deg, "combined_sigma_deg": combined_deg},
        )
        return False

    def jump(self, sol: Any, nav_now: NavNow) -> tuple[float, float]:
        """(heading jump, combined sigma) in deg of a restart from ``sol`` now: the down
        component of the rotation vector from the navigator's attitude to the solution's (NED),
        and sqrt(sigma_solution^2 + sigma_navigator^2)."""
        C_bn_nav, nav_sigma_rad = nav_now()
        self._nav_sigma_rad = nav_sigma_rad
        jump_deg = math.degrees(float(attitude_error_ned(np.asarray(sol.C_bn, dtype=float), C_bn_nav)[2]))
        return jump_deg, math.hypot(float(sol.heading_sigma_deg), math.degrees(nav_sigma_rad))

    def status(self) -> dict[str, Any]:
        """The re-alignment part of the status's ``navigation`` block."""
        return {
            "realignments": self.realignments,
            "refinements": self.refinements,
            "refinements_refused": self.refinements_refused,
            "refinements_dropped": self.refinements_dropped,
            # "sigma" / "interval" while a re-alignment collects; the standing refinement is "refining"
            "realigning": self.mode.value if self.mode.realigning else None,
            "refining": self.mode is RealignMode.REFINE,
        }
