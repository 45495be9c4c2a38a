"""The alerts on NMEA 0183: the sentences an :class:`AlertSender` adds to the 0183 writer's
block (``[output.nmea0183] alerts = "alr"`` or ``"alf"``).

* ``alr``: an ALR for an alert whenever it changes (raised, cleared, acknowledged), and
  every :data:`ALR_REPEAT_S` an ALR for each alert that is not normal (IEC 61162-1 has an
  alarm's ALR repeated while it is active).
* ``alf`` (bridge alert management): an ALF whenever an alert changes (its revision counter
  counts the changes) or an ACN asks for it (command Q), an ALC listing every alert that is
  not normal with its revision every :data:`ALC_PERIOD_S` (a receiver that missed an ALF sees
  the revision it lacks and asks), an HBT every :data:`HBT_PERIOD_S` (status V while heading
  lost or sensor fault is active), and an ARC for a command refused (responsibility transfer
  and silence are not offered).

Alerts are category B (they inform, no decision at the task station waits on them); the
priority is each alert's (:mod:`gyroservice.engine.alerts`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal

from ..engine.alerts import Alert, AlertSet, AlertState
from ..wire import nmea0183_alerts as wire

ALR_REPEAT_S = 30.0
ALC_PERIOD_S = 30.0
HBT_PERIOD_S = 60.0
CATEGORY = "B"
#: answers (ARC, ALF asked for) held for the next block at most: a flood of commands is cut
MAX_QUEUED = 16

AlertSentences = Literal["alr", "alf"]

_ALF_STATE = {
    AlertState.NORMAL: wire.ALF_NORMAL,
    AlertState.ACTIVE_UNACKNOWLEDGED: wire.ALF_ACTIVE_UNACKNOWLEDGED,
    AlertState.ACTIVE_ACKNOWLEDGED: wire.ALF_ACTIVE_ACKNOWLEDGED,
    AlertState.RECTIFIED_UNACKNOWLEDGED: wire.ALF_RECTIFIED_UNACKNOWLEDGED,
}


#: the alerts that make the HBT's equipment status V (not in normal operation) while active
_NOT_NORMAL = frozenset({"heading_lost", "sensor_fault"})


class AlertSender:
    """The alert sentences of ``alerts`` in ``kind`` (``"alr"`` or ``"alf"``) with
    ``talker``; ``wall_clock``: UTC epoch s (the HBT and ARC times)."""

    def __init__(
        self,
        alerts: AlertSet,
        kind: AlertSentences = "alr",
        talker: str = "HE",
        *,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        if kind not in ("alr", "alf"):
            raise ValueError(f"alerts must be 'alr' or 'alf' (got {kind!r})")
        self.alerts, self.kind, self.talker = alerts, kind, talker
        self._wall = wall_clock
        self._sent_revision: dict[int, int] = {a.alert_id: a.revision for a in alerts.alerts()}
        self._next_repeat_s: float | None = None
        self._next_hbt_s: float | None = None
        self._hbt_seq = 0
        self._alc_seq = 0
        self._alf_seq = 0
        self._queued: list[str] = []
        self.sentences_sent = 0

    # ---------------------------------------------------------------- commands
    def request(self, alert_id: int) -> bool:
        """ACN Q: the alert's ALF (or ALR) again at the next poll; False: no such alert."""
        alert = self.alerts.get(alert_id)
        if alert is None:
            return False
        if len(self._queued) < MAX_QUEUED:
            self._queued.append(self._sentence(alert))
        return True

    def refuse(self, alert_id: int, command: str) -> None:
        """An ARC for ``command`` on ``alert_id`` at the next poll (ALF mode only)."""
        if self.kind == "alf" and len(self._queued) < MAX_QUEUED:
            self._queued.append(wire.arc(self.talker, self._wall(), alert_id, command))

    # ---------------------------------------------------------------- sentences
    def _sentence(self, alert: Alert) -> str:
        spec = alert.spec
        if self.kind == "alr":
            return wire.alr(
                self.talker,
                alert.changed_wall_s,
                spec.alert_id,
                alert.state.active,
                alert.state.acknowledged,
                spec.text,
            )
        self._alf_seq = (self._alf_seq + 1) % 10
        return wire.alf(
            self.talker,
            alert.changed_wall_s,
            category=CATEGORY,
            priority=spec.priority.value,
            state=_ALF_STATE[alert.state],
            alert_id=spec.alert_id,
            revision=alert.revision,
            text=spec.text,
            message_id=self._alf_seq,
        )

    def sentences(self, now_s: float) -> str:
        """What is due at ``now_s`` (monotonic s): changed alerts, queued answers, the
        repeats; '' when nothing is."""
        out = self._queued
        self._queued = []
        for alert in self.alerts.alerts():
            if self._sent_revision.get(alert.alert_id) != alert.revision:
                self._sent_revision[alert.alert_id] = alert.revision
                out.append(self._sentence(alert))
        if self._next_repeat_s is None:
            self._next_repeat_s = now_s + (ALR_REPEAT_S if self.kind == "alr" else 0.0)
            self._next_hbt_s = now_s
        if now_s >= self._next_repeat_s:
            self._next_repeat_s = now_s + (ALR_REPEAT_S if self.kind == "alr" else ALC_PERIOD_S)
            pending = [a for a in self.alerts.alerts() if a.state is not AlertState.NORMAL]
            if self.kind == "alr":
                out.extend(self._sentence(a) for a in pending)
            else:
                self._alc_seq = (self._alc_seq + 1) % 100
                entries = [wire.AlcEntry(a.alert_id, a.revision) for a in pending]
                out.extend(wire.alc(self.talker, entries, self._alc_seq))
        if self.kind == "alf" and self._next_hbt_s is not None and now_s >= self._next_hbt_s:
            self._next_hbt_s = now_s + HBT_PERIOD_S
            normal = not any(a.state.active and a.spec.name in _NOT_NORMAL for a in self.alerts.alerts())
            out.append(wire.hbt(self.talker, HBT_PERIOD_S, normal, self._hbt_seq))
            self._hbt_seq = (self._hbt_seq + 1) % 10
        self.sentences_sent += len(out)
        return "".join(out)


__all__ = ["ALC_PERIOD_S", "ALR_REPEAT_S", "HBT_PERIOD_S", "AlertSender", "AlertSentences"]
