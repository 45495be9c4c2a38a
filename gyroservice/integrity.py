"""Heading integrity, decided once: valid, estimated or invalid.

Every output reads the one :class:`Integrity` the daemon hands it with the snapshot: NMEA
2000 sends the heading (127250, 127257 yaw) unless it is invalid, NMEA 0183 THS carries it
as its mode indicator (A valid, E estimated, V invalid), the status JSON and sd_notify show
it. Nothing else decides whether a heading may go out.

The rule (:meth:`IntegrityRule.judge`), from the daemon's state, the published heading and
its 1-sigma, and the age of the last accepted aiding record:

* **invalid**: the state carries no heading (:attr:`DaemonState.publishes_heading`), or
  there is no finite heading, or the input's data is behind the host's clock after a stall
  (the process stopped, a disk blocked, the VM suspended: ``stall_s``), until fresh samples
  have come: a heading as of samples read before a freeze is not the heading now;
* **estimated**: the state is RESTORED (a saved solution not yet confirmed by the
  alignment), or the heading's 1-sigma is above the one limit (``[navigation]
  degraded_sigma_deg``), or aiding is configured and its last accepted record is older
  than ``[aiding] lost_after_s`` (data time), or the state is DEGRADED (the navigator's
  own verdict: its reason is kept);

  the age of aiding that counts is the heading's (:func:`heading_aiding_age_s`): aiding
  feeds the heading only through the navigator, so it counts from the navigator's start at
  the earliest, and not at all without one. A heading fresh from a gyrocompass alignment
  owes nothing to aiding: it is as good as its sigma says, with or without a GNSS
  configured, so with aiding configured and none yet it is valid (THS A) and the state
  ALIGNED, until the navigator has gone ``lost_after_s`` without a record, when both say
  so (DEGRADED, THS E), on the navigator's clock;
* **valid** otherwise. An unknown sigma (None) alone does not make a heading estimated.

No I/O, no configuration: the rule takes its limits as numbers.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from .constants import DEG_PER_RAD
from .state import DaemonState


class Verdict(enum.StrEnum):
    """Whether a heading may go out, and how it is marked."""

    #: a heading within its limits: THS mode A
    VALID = "valid"
    #: a heading that still goes out, marked degraded: THS mode E
    ESTIMATED = "estimated"
    #: no heading goes out: 127250 n/a, THS mode V
    INVALID = "invalid"


@dataclass(frozen=True)
class Integrity:
    """One verdict and, when estimated, why (for the status and the log)."""

    verdict: Verdict = Verdict.INVALID
    reason: str | None = None

    @property
    def heading_out(self) -> bool:
        """Whether the heading (and the yaw) may be sent."""
        return self.verdict is not Verdict.INVALID

    @property
    def estimated(self) -> bool:
        return self.verdict is Verdict.ESTIMATED


#: the verdict before any snapshot: nothing goes out
INVALID = Integrity()


def heading_aiding_age_s(aiding_age_s: float | None, navigating_for_s: float | None) -> float | None:
    """The aiding age (data s) that counts for the heading: ``aiding_age_s`` (since the last
    accepted record, or since aiding was first awaited) from the navigator's start at the
    earliest, ``navigating_for_s`` data seconds ago (the navigator's own clock: a record
    before its start aided nothing it carries); None without a navigator (aiding feeds no
    heading then) or without aiding."""
    if aiding_age_s is None or navigating_for_s is None:
        return None
    return min(aiding_age_s, max(0.0, navigating_for_s))


@dataclass(frozen=True)
class IntegrityRule:
    """The limits of the rule. ``sigma_limit_rad``: a heading 1-sigma above it is
    estimated; ``aiding_lost_after_s``: with aiding configured, an aiding record older
    than this (data seconds) makes the heading estimated (None: no aiding configured)."""

    sigma_limit_rad: float
    aiding_lost_after_s: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_limit_rad) and self.sigma_limit_rad > 0.0):
            raise ValueError(f"sigma_limit_rad must be finite and positive (got {self.sigma_limit_rad!r})")
        lost = self.aiding_lost_after_s
        if lost is not None and not (math.isfinite(lost) and lost > 0.0):
            raise ValueError(f"aiding_lost_after_s must be finite and positive or None (got {lost!r})")

    @staticmethod
    def stalled(stall_s: float) -> Integrity:
        """The verdict while the data recovers from a stall of ``stall_s`` (s)."""
        return Integrity(Verdict.INVALID, f"stalled {stall_s:.1f} s: no heading until fresh samples")

    def judge(
        self,
        state: DaemonState,
        heading_rad: float | None,
        sigma_rad: float | None,
        aiding_age_s: float | None = None,
        state_reason: str | None = None,
        stall_s: float | None = None,
    ) -> Integrity:
        """The verdict for ``state`` with the published ``heading_rad`` (rad from true
        north) and its 1-sigma ``sigma_rad`` (rad, None: unknown); ``aiding_age_s``: data
        seconds since the last accepted aiding record (or since aiding was first awaited,
        None: no aiding or no data yet); ``state_reason``: the state's reason (quoted for
        DEGRADED); ``stall_s``: the stall (s) the input's data is recovering from (None: the
        data is current)."""
        if not isinstance(state, DaemonState):
            raise TypeError(f"state must be a DaemonState (got {state!r})")
        if not state.publishes_heading or heading_rad is None or not math.isfinite(heading_rad):
            return INVALID
        if stall_s is not None:
            return self.stalled(stall_s)
        if state is DaemonState.RESTORED:  # not yet confirmed by this run's data
            return Integrity(Verdict.ESTIMATED, state_reason or "restored, not yet confirmed")
        if sigma_rad is not None and sigma_rad > self.sigma_limit_rad:
            return Integrity(
                Verdict.ESTIMATED,
                f"heading sigma {sigma_rad * DEG_PER_RAD:.3g} deg above "
                f"{self.sigma_limit_rad * DEG_PER_RAD:.3g} deg",
            )
        lost_after = self.aiding_lost_after_s
        if lost_after is not None and aiding_age_s is not None and aiding_age_s > lost_after:
            return Integrity(Verdict.ESTIMATED, "aiding lost")
        if state is DaemonState.DEGRADED:
            return Integrity(Verdict.ESTIMATED, state_reason)
        return Integrity(Verdict.VALID)
