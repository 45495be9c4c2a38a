"""The one "aiding lost" clock: data seconds since the last accepted aiding record.

A record is accepted when the navigator's filter used it (passed its gate), or, while no
navigator runs (before the alignment, navigation off), when a decoder turned it into a
record in range (:attr:`Pipeline.last_aid_t_s`, data time). A record the filter rejects
(the gate, too old, pushed out of a full queue) or the rate limit drops is received, never
accepted: SOG that is always rejected is aiding lost. Before the first one the age counts from the
data time aiding was first awaited (the first IMU sample), so a configured aiding input that
never sends is lost after ``[aiding] lost_after_s`` of data, as one that stopped is. A data
clock that starts again (a new input, a replay from 0) starts the wait again.
"""

from __future__ import annotations


class AidingClock:
    """Age of the last accepted aiding record, in IMU data seconds."""

    def __init__(self) -> None:
        self._awaited_from_s: float | None = None  # data time aiding was first awaited

    def age_s(self, now_s: float | None, last_accepted_s: float | None) -> float | None:
        """Data seconds at ``now_s`` (the latest IMU sample's time) since
        ``last_accepted_s`` (the last accepted record's time; None: none yet), or since
        aiding was first awaited; None before any IMU sample."""
        if now_s is None:
            return None
        if self._awaited_from_s is None or self._awaited_from_s > now_s:  # first sample, or a new data clock
            self._awaited_from_s = now_s
        start = self._awaited_from_s
        ref = last_accepted_s if last_accepted_s is not None and last_accepted_s >= start else start
        return now_s - ref

    def reset(self) -> None:
        """Await aiding again from the next sample (a new pipeline)."""
        self._awaited_from_s = None
