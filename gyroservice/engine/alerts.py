"""The daemon's alerts: one set, one identifier each, raised and cleared with hysteresis.

Each alert is decided from what the daemon already knows (:class:`AlertInputs`: the one
integrity verdict, the heading's 1-sigma and its limit, the age of the aiding that counts
for the heading, the driver-fault and bias-step counters, the input's silence and stall):

* 1 ``heading_lost`` (alarm): no heading may go out (verdict invalid) after one went out,
  or the state is FAULT;
* 2 ``heading_degraded`` (warning): a heading goes out with its 1-sigma above the limit
  (``[navigation] degraded_sigma_deg``);
* 3 ``aiding_lost`` (caution): aiding configured and the aiding that counts for the heading
  older than ``[aiding] lost_after_s``;
* 4 ``sensor_fault`` (warning): a driver fault or a bias step in the last
  :data:`FAULT_HOLD_S`, or the input silent or stalled.

A condition must hold for its ``raise_after_s`` before the alert is raised, and be gone for
``clear_after_s`` before it clears (so a verdict that flickers does not flap the alert);
``heading_degraded`` also clears only below :data:`DEGRADED_CLEAR_RATIO` of the limit.

The acknowledge states are those of bridge alert management (IEC 62923-1, carried by the
ALF sentence's state field): an alert is raised *active-unacknowledged*; an acknowledgement
makes it *active-acknowledged*; an alarm whose cause goes while it is unacknowledged is
*rectified-unacknowledged* until acknowledged (a warning or caution goes straight back to
*normal*). Every change of state counts the alert's revision (1..99, then 1 again), which
the ALF and ALC sentences carry.

Pure and synchronous: times are passed in (``now_s`` monotonic s; ``wall_s`` UTC epoch s,
for the sentences' time of last change).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field

from ..constants import DEG_PER_RAD
from ..integrity import Integrity
from ..state import DaemonState

#: a driver fault or bias step keeps ``sensor_fault`` raised this long after it (s)
FAULT_HOLD_S = 60.0
#: ``heading_degraded`` clears once the 1-sigma is below this fraction of the limit
DEGRADED_CLEAR_RATIO = 0.9
#: the revision counter's range (ALF field 11: 1..99)
REVISION_MAX = 99


class Priority(enum.StrEnum):
    """Alert priority (ALF field 6)."""

    ALARM = "A"
    WARNING = "W"
    CAUTION = "C"


class AlertState(enum.StrEnum):
    """Where an alert is in its life (the status JSON's ``state``)."""

    NORMAL = "normal"
    ACTIVE_UNACKNOWLEDGED = "active_unacknowledged"
    ACTIVE_ACKNOWLEDGED = "active_acknowledged"
    RECTIFIED_UNACKNOWLEDGED = "rectified_unacknowledged"

    @property
    def active(self) -> bool:
        """The alert's cause is present."""
        return self in (AlertState.ACTIVE_UNACKNOWLEDGED, AlertState.ACTIVE_ACKNOWLEDGED)

    @property
    def acknowledged(self) -> bool:
        """Nothing waits for an acknowledgement (normal, or active and acknowledged)."""
        return self in (AlertState.NORMAL, AlertState.ACTIVE_ACKNOWLEDGED)


@dataclass(frozen=True)
class AlertSpec:
    """One alert: ``alert_id`` (1..999: the ALR alarm number and the ALF alert identifier),
    ``name`` (status, journal), ``text`` (the sentences' description, at most 16
    characters), ``priority``, and its hysteresis (s)."""

    alert_id: int
    name: str
    text: str
    priority: Priority
    raise_after_s: float = 0.0
    clear_after_s: float = 10.0

    def __post_init__(self) -> None:
        if not 1 <= self.alert_id <= 999:
            raise ValueError(f"alert_id must be 1..999 (got {self.alert_id})")
        if len(self.text) > 16 or not self.text.isascii() or any(c in self.text for c in "$*,!\\^~"):
            raise ValueError(f"alert text must be at most 16 plain ASCII characters (got {self.text!r})")


HEADING_LOST = AlertSpec(1, "heading_lost", "HEADING LOST", Priority.ALARM)
HEADING_DEGRADED = AlertSpec(2, "heading_degraded", "HDG DEGRADED", Priority.WARNING, raise_after_s=5.0)
AIDING_LOST = AlertSpec(3, "aiding_lost", "AIDING LOST", Priority.CAUTION)
SENSOR_FAULT = AlertSpec(4, "sensor_fault", "IMU FAULT", Priority.WARNING)
#: every alert, by identifier
ALERTS: tuple[AlertSpec, ...] = (HEADING_LOST, HEADING_DEGRADED, AIDING_LOST, SENSOR_FAULT)


@dataclass(frozen=True)
class AlertInputs:
    """What the alerts are decided from, at one moment.

    ``integrity``: the verdict the outputs were handed; ``state``: the daemon's state;
    ``sigma_rad`` / ``sigma_limit_rad``: the heading's 1-sigma (None: unknown) and the one
    limit, rad; ``aiding_age_s``: data seconds of the aiding that counts for the heading
    (None: none configured, or no navigator); ``aiding_lost_after_s``: its limit (None: no
    aiding configured); ``driver_faults`` / ``bias_steps``: counts since start; ``silent``:
    the live input has been silent; ``stalled``: its data is recovering from a stall."""

    integrity: Integrity
    state: DaemonState
    sigma_rad: float | None
    sigma_limit_rad: float
    aiding_age_s: float | None = None
    aiding_lost_after_s: float | None = None
    driver_faults: int = 0
    bias_steps: int = 0
    silent: bool = False
    stalled: bool = False


@dataclass
class Alert:
    """One alert's live record (``since_s``: monotonic s of the last change of state;
    ``changed_wall_s``: the same moment, UTC epoch s; ``reason``: why it was last raised)."""

    spec: AlertSpec
    state: AlertState = AlertState.NORMAL
    since_s: float | None = None
    changed_wall_s: float | None = None
    revision: int = 1
    #: how many times it was raised
    occurrences: int = 0
    reason: str | None = None
    #: monotonic s since when the condition has held (None: it does not) / been gone
    _true_since_s: float | None = field(default=None, repr=False)
    _false_since_s: float | None = field(default=None, repr=False)

    @property
    def alert_id(self) -> int:
        return self.spec.alert_id

    def _change(self, state: AlertState, now_s: float, wall_s: float | None) -> None:
        self.state = state
        self.since_s, self.changed_wall_s = now_s, wall_s
        self.revision = self.revision % REVISION_MAX + 1


class Change(enum.StrEnum):
    """What happened to an alert (the journal's word)."""

    RAISED = "raised"
    CLEARED = "cleared"
    ACKNOWLEDGED = "acknowledged"


@dataclass(frozen=True)
class AlertEvent:
    """One change of an alert: its spec, what happened, the state it is in now, why."""

    spec: AlertSpec
    change: Change
    state: AlertState
    reason: str | None


class AlertSet:
    """The alerts of one daemon (``specs``: :data:`ALERTS` unless a test says otherwise)."""

    def __init__(self, specs: Sequence[AlertSpec] = ALERTS) -> None:
        ids = [s.alert_id for s in specs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"alert identifiers must be unique (got {ids})")
        self._alerts = {s.alert_id: Alert(s) for s in specs}
        self._had_heading = False
        self._faults_seen: tuple[int, int] | None = None
        self._last_fault_s: float | None = None

    def alerts(self) -> list[Alert]:
        """Every alert, by identifier."""
        return list(self._alerts.values())

    def get(self, alert_id: int) -> Alert | None:
        return self._alerts.get(alert_id)

    # ---------------------------------------------------------------- deciding
    def conditions(self, inp: AlertInputs, now_s: float) -> dict[int, str | None]:
        """Each alert's condition now: its reason when present, None when not (the
        hysteresis of :meth:`evaluate` is not applied here)."""
        integ = inp.integrity
        if integ.heading_out:
            self._had_heading = True
        counts = (inp.driver_faults, inp.bias_steps)
        seen = self._faults_seen
        # a count that went down was reset (a restart of the alignment): no new fault
        fault_new = seen is not None and (counts[0] > seen[0] or counts[1] > seen[1])
        if fault_new:
            self._last_fault_s = now_s
        self._faults_seen = counts
        out: dict[int, str | None] = {}
        lost = None
        if inp.state is DaemonState.FAULT:
            lost = "state FAULT"
        elif not integ.heading_out and self._had_heading:
            lost = integ.reason or f"no heading (state {inp.state.value})"
        out[HEADING_LOST.alert_id] = lost
        degraded = None
        sigma, limit = inp.sigma_rad, inp.sigma_limit_rad
        alert = self._alerts.get(HEADING_DEGRADED.alert_id)
        held = alert is not None and alert.state.active
        if integ.heading_out and sigma is not None:
            threshold = limit * DEGRADED_CLEAR_RATIO if held else limit
            if sigma > threshold:
                degraded = f"heading sigma {sigma * DEG_PER_RAD:.3g} deg above {limit * DEG_PER_RAD:.3g} deg"
        out[HEADING_DEGRADED.alert_id] = degraded
        age, lost_after = inp.aiding_age_s, inp.aiding_lost_after_s
        out[AIDING_LOST.alert_id] = (
            f"no aiding for {age:.0f} s (limit {lost_after:g} s)"
            if age is not None and lost_after is not None and age > lost_after
            else None
        )
        fault = None
        if inp.silent:
            fault = "input silent"
        elif inp.stalled:
            fault = "input stalled"
        elif self._last_fault_s is not None and now_s - self._last_fault_s < FAULT_HOLD_S:
            fault = f"driver faults {inp.driver_faults}, bias steps {inp.bias_steps}"
        out[SENSOR_FAULT.alert_id] = fault
        return out

    def evaluate(self, inp: AlertInputs, now_s: float, wall_s: float | None = None) -> list[AlertEvent]:
        """Raise and clear the alerts from ``inp`` at ``now_s`` (monotonic s; ``wall_s``: UTC
        epoch s, the time of change the sentences carry); returns what changed."""
        events: list[AlertEvent] = []
        for alert_id, reason in self.conditions(inp, now_s).items():
            alert = self._alerts.get(alert_id)
            if alert is None:
                continue
            event = self._step(alert, reason, now_s, wall_s)
            if event is not None:
                events.append(event)
        return events

    def _step(
        self, alert: Alert, reason: str | None, now_s: float, wall_s: float | None
    ) -> AlertEvent | None:
        spec = alert.spec
        if reason is not None:
            alert._false_since_s = None
            if alert._true_since_s is None:
                alert._true_since_s = now_s
            if alert.state.active:
                alert.reason = reason
                return None
            if now_s - alert._true_since_s < spec.raise_after_s:
                return None
            alert.reason = reason
            alert.occurrences += 1
            alert._change(AlertState.ACTIVE_UNACKNOWLEDGED, now_s, wall_s)
            return AlertEvent(spec, Change.RAISED, alert.state, reason)
        alert._true_since_s = None
        if not alert.state.active:
            return None
        if alert._false_since_s is None:
            alert._false_since_s = now_s
        if now_s - alert._false_since_s < spec.clear_after_s:
            return None
        rectified_unack = alert.state is AlertState.ACTIVE_UNACKNOWLEDGED and spec.priority is Priority.ALARM
        alert._change(
            AlertState.RECTIFIED_UNACKNOWLEDGED if rectified_unack else AlertState.NORMAL, now_s, wall_s
        )
        return AlertEvent(spec, Change.CLEARED, alert.state, alert.reason)

    def acknowledge(self, alert_id: int, now_s: float, wall_s: float | None = None) -> AlertEvent | None:
        """Acknowledge alert ``alert_id``; the event, or None when there is no such alert or
        nothing of it waits for an acknowledgement."""
        alert = self._alerts.get(alert_id)
        if alert is None or alert.state.acknowledged:
            return None
        new = AlertState.ACTIVE_ACKNOWLEDGED if alert.state.active else AlertState.NORMAL
        alert._change(new, now_s, wall_s)
        return AlertEvent(alert.spec, Change.ACKNOWLEDGED, new, alert.reason)

    # ---------------------------------------------------------------- reading
    def status(self, now_s: float) -> list[dict[str, object]]:
        """The status JSON's ``alerts``: ``id``, ``name``, ``state``, ``since_s`` (seconds in
        that state, null before the first change), ``acknowledged``, ``priority``,
        ``reason`` (while not normal)."""
        return [
            {
                "id": a.alert_id,
                "name": a.spec.name,
                "state": a.state.value,
                "since_s": None if a.since_s is None else round(now_s - a.since_s, 3),
                "acknowledged": a.state.acknowledged,
                "priority": a.spec.priority.name.lower(),
                "reason": None if a.state is AlertState.NORMAL else a.reason,
            }
            for a in self._alerts.values()
        ]


__all__ = [
    "AIDING_LOST",
    "ALERTS",
    "DEGRADED_CLEAR_RATIO",
    "FAULT_HOLD_S",
    "HEADING_DEGRADED",
    "HEADING_LOST",
    "SENSOR_FAULT",
    "Alert",
    "AlertEvent",
    "AlertInputs",
    "AlertSet",
    "AlertSpec",
    "AlertState",
    "Change",
    "Priority",
]
