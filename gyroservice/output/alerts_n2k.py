"""The alerts on NMEA 2000 (``[output.nmea2000] alerts = true``): a 126983 Alert and a 126985
Alert Text for an alert whenever it changes, and its 126983 every :data:`ALERT_REPEAT_S`
while it is not normal (the public descriptions give no interval: this one lets a display
that joins late see what is active at little bus load). Nothing is sent while every alert is
normal and none has changed. Acknowledgement is not taken from the bus (acknowledge support
No; the acknowledge status says whether one came on NMEA 0183)."""

from __future__ import annotations

from ..engine.alerts import Alert, AlertSet, AlertState, Priority
from ..wire import nmea2000_alerts as wire
from ..wire.nmea2000 import CanFrame
from .n2k_management import fast_packet

ALERT_REPEAT_S = 10.0
LOCATION_TEXT = "gyrocompass"

_TYPE = {
    Priority.ALARM: wire.TYPE_ALARM,
    Priority.WARNING: wire.TYPE_WARNING,
    Priority.CAUTION: wire.TYPE_CAUTION,
}
_PRIORITY = {Priority.ALARM: 1, Priority.WARNING: 2, Priority.CAUTION: 3}
_STATE = {
    AlertState.NORMAL: wire.STATE_NORMAL,
    AlertState.ACTIVE_UNACKNOWLEDGED: wire.STATE_ACTIVE,
    AlertState.ACTIVE_ACKNOWLEDGED: wire.STATE_ACKNOWLEDGED,
    AlertState.RECTIFIED_UNACKNOWLEDGED: wire.STATE_AWAITING_ACK,
}
#: the alerts about the sensor are technical, the others navigational
_TECHNICAL = frozenset({"sensor_fault"})


class N2kAlertSender:
    """The alert frames of ``alerts`` from the device whose ISO NAME is ``name`` (64 bits)."""

    def __init__(self, alerts: AlertSet, name: int) -> None:
        self.alerts, self.name = alerts, name
        self._sent_revision = {a.alert_id: a.revision for a in alerts.alerts()}
        self._next_repeat_s: float | None = None
        self._seq = {wire.PGN_ALERT: 0, wire.PGN_ALERT_TEXT: 0}

    def _header(self, alert: Alert) -> wire.AlertHeader:
        spec = alert.spec
        category = wire.CATEGORY_TECHNICAL if spec.name in _TECHNICAL else wire.CATEGORY_NAVIGATIONAL
        return wire.AlertHeader(
            _TYPE[spec.priority], category, spec.alert_id, self.name, alert.occurrences % 256
        )

    def _fast(self, pgn: int, payload: bytes, source: int) -> list[CanFrame]:
        seq = self._seq[pgn]
        self._seq[pgn] = (seq + 1) % 8
        return fast_packet(pgn, payload, source, seq, priority=wire.PRIORITY_ALERT)

    def _alert(self, alert: Alert, source: int) -> list[CanFrame]:
        payload = wire.alert_payload(
            self._header(alert),
            state=_STATE[alert.state],
            priority=_PRIORITY[alert.spec.priority],
            acknowledged=alert.state is AlertState.ACTIVE_ACKNOWLEDGED,
            threshold_exceeded=alert.state.active,
        )
        return self._fast(wire.PGN_ALERT, payload, source)

    def frames(self, now_s: float, source: int) -> list[CanFrame]:
        """What is due at ``now_s`` (monotonic s) from address ``source``."""
        out: list[CanFrame] = []
        for alert in self.alerts.alerts():
            if self._sent_revision.get(alert.alert_id) == alert.revision:
                continue
            self._sent_revision[alert.alert_id] = alert.revision
            out += self._alert(alert, source)
            text = wire.alert_text_payload(self._header(alert), alert.spec.text, LOCATION_TEXT)
            out += self._fast(wire.PGN_ALERT_TEXT, text, source)
        if self._next_repeat_s is None:
            self._next_repeat_s = now_s + ALERT_REPEAT_S
        elif now_s >= self._next_repeat_s:
            self._next_repeat_s = now_s + ALERT_REPEAT_S
            for alert in self.alerts.alerts():
                if alert.state is not AlertState.NORMAL:
                    out += self._alert(alert, source)
        return out


__all__ = ["ALERT_REPEAT_S", "N2kAlertSender"]
