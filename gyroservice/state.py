"""The daemon's alignment state and the base-motion classes, one definition each.

:class:`DaemonState` is what the pipeline's state machine is in; the status JSON, the
sd_notify ``STATUS=`` line, the NMEA 2000 gyro status PGN and the NMEA 0183 validity all
use it. It is a ``str`` enum: its values are the strings users and tests read in the
status JSON (``"ALIGNED"``), and ``json.dumps`` writes them as such.

:class:`BaseMotion` is the motion classifier's verdict on one window (see
:mod:`gyroservice.stationarity`); an aligner declares which verdicts it can work through
(:class:`gyroservice.aligners.base.Window`).
"""

from __future__ import annotations

import enum


class DaemonState(enum.StrEnum):
    """State of the alignment state machine (docs/guide/daemon.md, "State machine")."""

    #: no usable data yet, or the input was lost / restarted: nothing published
    WAITING_STATIONARY = "WAITING_STATIONARY"
    #: the aligner is collecting windows it accepts; progress counts toward duration_s
    ALIGNING = "ALIGNING"
    #: a heading is published and refined
    ALIGNED = "ALIGNED"
    #: the last window was one the aligner does not accept: no heading is published
    MOTION = "MOTION"
    #: an internal fault: nothing is published
    FAULT = "FAULT"
    #: aligned and under way: the navigator publishes (docs/design/navigation.md, "In the daemon")
    NAVIGATING = "NAVIGATING"
    #: navigating, but the heading's sigma is above [navigation] degraded_sigma_deg or the
    #: configured aiding is lost: still published (THS mode E)
    DEGRADED = "DEGRADED"
    #: the last good solution, kept across a restart and checked against the first data
    #: (gyroservice.engine.hot_start): published, estimated (THS mode E), until the alignment
    #: confirms it (ALIGNED) or replaces it
    RESTORED = "RESTORED"
    #: nothing aligned yet and the base under way with speed aiding: the in-motion
    #: alignment collects (docs/reports/start-at-sea.md); nothing published
    ALIGNING_UNDER_WAY = "ALIGNING_UNDER_WAY"

    @property
    def publishes_heading(self) -> bool:
        """Whether heading, yaw and rate of turn go on the wire in this state."""
        return self in _PUBLISHING


_PUBLISHING = frozenset(
    {DaemonState.ALIGNED, DaemonState.NAVIGATING, DaemonState.DEGRADED, DaemonState.RESTORED}
)


class BaseMotion(enum.StrEnum):
    """The motion classifier's verdict on one window of samples."""

    #: standing still (vibration with stable means included)
    STILL = "still"
    #: a disturbed base: angular motion and specific-force changes, no net rotation or
    #: displacement (moored, rocking, an engine idling, people aboard, wind); the
    #: attitude-integrating method (sway) fits it. Told from MOVING over the classifier's
    #: horizon (gyroservice.stationarity, "Base motion" in docs/design/alignment.md)
    SWAYING = "swaying"
    #: turning or under way
    MOVING = "moving"
