"""The one view of the daemon's solution as of some sample: what the engine hands out.

:class:`Snapshot` is built by the engine (:class:`gyroservice.engine.pipeline.Pipeline`,
its ``snapshot`` after any sample, and one per step of ``process_stepped``) and read by
the outputs (NMEA 2000, NMEA 0183), the status socket and the recorder. It is frozen: a
reader never sees it change under it.

Angles are rad: heading and yaw from true north in [0, 2 pi), roll and pitch of body FRD
in NED; the rate of turn is the heading's rate of change, rad/s (+ = starboard); ``sigma_rad`` is the
heading's 1-sigma; ``progress_pct`` 0..100 of the alignment. None: not available. A
non-finite number is never carried (it becomes None, logged once per snapshot), so no
NaN or infinity reaches the bus or the status.

:meth:`Snapshot.published` is the snapshot as it may go out: heading, yaw and rate of
turn only in a state that publishes a heading (:attr:`DaemonState.publishes_heading`).

``motion`` (:class:`Motion`) is the heave, surge and sway at the output reference point
(gyroservice.engine.heave) when the heave filter runs; None otherwise.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from .state import DaemonState

if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger("gyroservice.snapshot")

#: the float fields a non-finite value is withheld from
_FLOAT_FIELDS = ("heading_rad", "rate_rad_s", "roll_rad", "pitch_rad", "yaw_rad", "progress_pct", "sigma_rad")
_warned: set[str] = set()
#: the states whose snapshot may carry heading, yaw and rate of turn out (DaemonState.publishes_heading)
_PUBLISHING = frozenset(
    st for st in DaemonState if st.publishes_heading
)  # fields already warned about (then DEBUG: a navigator gone bad must not flood)


@dataclass(frozen=True)
class Motion:
    """Heave, surge and sway at the output reference point (gyroservice.engine.heave):
    ``heave_m`` up positive, m; ``heave_rate_mps`` up positive, m/s; ``surge_m`` forward
    and ``sway_m`` starboard along the vessel's level heading, m; ``accel_up_mps2`` the
    vertical acceleration (gravity removed, up positive) and ``accel_horizontal_mps2``
    the horizontal one's magnitude, m/s^2, at the IMU; ``settled``: the filter is past
    its settling time. Built only from finite numbers."""

    heave_m: float
    heave_rate_mps: float
    surge_m: float
    sway_m: float
    accel_up_mps2: float
    accel_horizontal_mps2: float
    settled: bool


@dataclass(frozen=True)
class Snapshot:
    """State, progress and solution as of one sample (module docstring for units)."""

    #: the state machine's state (None: no engine behind it yet; sent as not available)
    state: DaemonState | None = None
    heading_rad: float | None = None
    rate_rad_s: float | None = None
    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rad: float | None = None
    progress_pct: float | None = None
    sigma_rad: float | None = None
    #: C_b^n (body FRD to NED) of the solution at this sample, for the rate of turn of the
    #: samples that follow (None before a solution)
    C_nb: np.ndarray | None = field(default=None, compare=False, repr=False)
    #: a navigator carries the solution (navigation mode) rather than the aligner alone
    navigating: bool = False
    #: the method of the solution (a composed method's part: ``auto`` -> ``sway`` ...)
    method_used: str | None = None
    #: heave, surge and sway at the reference point (None: the heave filter is off or has
    #: no attitude yet)
    motion: Motion | None = None

    def __post_init__(self) -> None:  # never a NaN or inf on the bus or in the status: None
        isfinite = math.isfinite
        # the fast path, built once per published step: one test per field, no generator
        if (
            (self.heading_rad is None or isfinite(self.heading_rad))
            and (self.rate_rad_s is None or isfinite(self.rate_rad_s))
            and (self.roll_rad is None or isfinite(self.roll_rad))
            and (self.pitch_rad is None or isfinite(self.pitch_rad))
            and (self.yaw_rad is None or isfinite(self.yaw_rad))
            and (self.progress_pct is None or isfinite(self.progress_pct))
            and (self.sigma_rad is None or isfinite(self.sigma_rad))
        ):
            return
        for name in _FLOAT_FIELDS:
            v = getattr(self, name)
            if v is not None and not isfinite(v):
                object.__setattr__(self, name, None)
                log.log(
                    logging.DEBUG if name in _warned else logging.WARNING,
                    "snapshot %s was not finite: withheld (published as not available)",
                    name,
                    extra={"event": "nonfinite", "field": name},
                )
                _warned.add(name)

    @property
    def publishes_heading(self) -> bool:
        """Whether heading, yaw and rate of turn go out in this snapshot's state."""
        return self.state in _PUBLISHING

    def published(self) -> Snapshot:
        """This snapshot as it may go out: heading, yaw and rate None unless its state
        publishes a heading; roll, pitch, sigma and progress as they are."""
        if self.state in _PUBLISHING:
            return self
        return Snapshot(
            self.state,
            None,
            None,
            self.roll_rad,
            self.pitch_rad,
            None,
            self.progress_pct,
            self.sigma_rad,
            self.C_nb,
            self.navigating,
            self.method_used,
            self.motion,
        )
