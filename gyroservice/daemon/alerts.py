"""The daemon's alerts: the one :class:`~gyroservice.engine.alerts.AlertSet` decided on every
round of the poll task from the service's verdict and counters, each raise, clear and
acknowledgement logged as one WARNING line naming the alert's identifier, the status
JSON's ``alerts``, and the NMEA 0183 alert sentences (``[output.nmea0183] alerts``) added to
the 0183 writer's block. An ACK or ACN read on the ``[aiding.nmea0183]`` input
acknowledges (ACN Q asks for an alert's sentence again)."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from ..engine.alerts import SENSOR_FAULT, AlertEvent, AlertInputs, AlertSet, Change
from ..integrity import Integrity, IntegrityRule, Verdict, heading_aiding_age_s
from ..output.alerts_0183 import AlertSender, AlertSentences
from ..output.alerts_n2k import N2kAlertSender
from ..snapshot import Snapshot
from ..wire import nmea0183_alerts as wire
from ..wire.nmea2000_alerts import PGN_ALERT, PGN_ALERT_TEXT

log = logging.getLogger("gyroservice.daemon.alerts")


class AlertMonitor:
    """The alerts of one daemon; ``wall_clock``: UTC epoch s (the sentences' times)."""

    def __init__(self, wall_clock: Callable[[], float] = time.time) -> None:
        self.set = AlertSet()
        self.sender: AlertSender | None = None
        self.commands_refused = 0
        self._wall = wall_clock

    def attach(self, cfg: Any, outputs: Mapping[str, Any]) -> None:
        """Add the alert sentences to the NMEA 0183 output of ``cfg`` when its ``alerts``
        asks for them (the writer's ``extra`` hook), the sensor-fault alert to the NMEA 2000
        heartbeat's equipment status, and 126983 / 126985 to the NMEA 2000 output when its
        ``alerts`` is true."""
        publisher = outputs.get("nmea2000")
        if publisher is not None and hasattr(publisher, "equipment_fault"):
            publisher.equipment_fault = self.equipment_fault  # the 126993 heartbeat's status
            wanted = getattr(getattr(cfg.output, "nmea2000", None), "alerts", False)
            name = getattr(publisher, "name", None)
            if wanted is True and name is not None and hasattr(publisher, "extra_frames"):
                publisher.extra_frames = N2kAlertSender(self.set, name.to_int()).frames
                if hasattr(publisher, "announce"):
                    publisher.announce([PGN_ALERT, PGN_ALERT_TEXT])
        table: Any = getattr(cfg.output, "nmea0183", None)
        kind = getattr(table, "alerts", "off")
        writer = outputs.get("nmea0183")
        self.sender = None
        if kind not in ("alr", "alf") or writer is None or not hasattr(writer, "extra"):
            return
        sentences: AlertSentences = "alf" if kind == "alf" else "alr"
        self.sender = AlertSender(self.set, sentences, table.talker, wall_clock=self._wall)
        writer.extra = self.sender.sentences

    def equipment_fault(self) -> bool:
        """The sensor-fault alert is active (the NMEA 2000 heartbeat says Fault then)."""
        alert = self.set.get(SENSOR_FAULT.alert_id)
        return alert is not None and alert.state.active

    def inputs(self, src: Any, integrity: Integrity) -> AlertInputs:
        """What the alerts are decided from, read off the running service ``src``."""
        p = src.pipeline
        aiding = src.aiding
        age_s = aiding.age_s() if aiding is not None else None
        nav_s = None if p.nav is None or p.last_t_s is None else p.last_t_s - p.nav.t_start_s
        enabled = aiding is not None and aiding.enabled
        return _inputs(
            src.cfg,
            p,
            p.snapshot,
            integrity,
            aiding_age_s=heading_aiding_age_s(age_s, nav_s),
            aiding_enabled=enabled,
            driver_faults=src.input.link.driver_faults,
            silent=src.input.silence() is not None,
            stalled=src.input.stall_s() is not None,
        )

    def replay_tick(
        self, cfg: Any, pipeline: Any, snapshot: Snapshot, integrity: Integrity, now_s: float
    ) -> None:
        """``gyroservice replay``: decide the alerts on the data clock (``now_s``, data s)
        from the step's ``snapshot``, the pipeline's counters and the replay's verdict
        (which, as the replay's integrity rule, knows no aiding age: no aiding lost, no input
        silence or stall, no driver faults); the sentences carry no time (null), the journal
        says each change."""
        events = self.set.evaluate(_inputs(cfg, pipeline, snapshot, integrity), now_s, None)
        for event in events:
            _log_event(event)

    def tick(self, src: Any, integrity: Integrity, now_s: float) -> list[AlertEvent]:
        """Decide the alerts at ``now_s`` (monotonic s) from ``integrity`` (the verdict the
        outputs were last handed: a silent or stalled input makes it invalid here, as the
        status has it, since no new verdict is judged without samples) and log each change."""
        if src.input.silence() is not None:
            integrity = Integrity(Verdict.INVALID, "input silent")
        elif (stall_s := src.input.stall_s()) is not None:
            integrity = IntegrityRule.stalled(stall_s)
        events = self.set.evaluate(self.inputs(src, integrity), now_s, self._wall())
        for event in events:
            _log_event(event)
        return events

    def command(self, line: str, now_s: float | None = None) -> bool:
        """Handle ``line`` when it is an ACK or ACN (True: it was one, nothing else is to be
        done with it); a malformed one is counted and logged, never raised."""
        try:
            cmd = wire.parse_alert_command(line)
        except ValueError as exc:
            self.commands_refused += 1
            log.log(
                _once(self.commands_refused),
                "alert command refused: %s",
                exc,
                extra={"event": "alert_command_refused"},
            )
            return True
        if cmd is None:
            return False
        if cmd.manufacturer:  # ours carry no manufacturer mnemonic: another device's alert
            return True
        now = time.monotonic() if now_s is None else now_s
        if cmd.command == wire.ACN_ACKNOWLEDGE:
            event = self.set.acknowledge(cmd.alert_id, now, self._wall())
            if event is not None:
                _log_event(event, via=cmd.sentence)
            elif self.set.get(cmd.alert_id) is None:
                self._refuse(cmd)
        elif cmd.command == wire.ACN_REQUEST:
            if self.sender is None or not self.sender.request(cmd.alert_id):
                self._refuse(cmd)
        else:  # responsibility transfer, silence: not offered
            self._refuse(cmd)
        return True

    def _refuse(self, cmd: wire.AlertCommand) -> None:
        self.commands_refused += 1
        log.log(
            _once(self.commands_refused),
            "alert command %s %s for alert %d refused",
            cmd.sentence,
            cmd.command,
            cmd.alert_id,
            extra={"event": "alert_command_refused", "alert_id": cmd.alert_id},
        )
        if self.sender is not None:
            self.sender.refuse(cmd.alert_id, cmd.command)

    def status(self, now_s: float | None = None) -> list[dict[str, object]]:
        """The status JSON's ``alerts`` (:meth:`AlertSet.status`)."""
        return self.set.status(time.monotonic() if now_s is None else now_s)


def _inputs(
    cfg: Any,
    p: Any,
    snapshot: Snapshot,
    integrity: Integrity,
    *,
    aiding_age_s: float | None = None,
    aiding_enabled: bool = False,
    driver_faults: int = 0,
    silent: bool = False,
    stalled: bool = False,
) -> AlertInputs:
    return AlertInputs(
        integrity=integrity,
        state=snapshot.state if snapshot.state is not None else p.state,
        sigma_rad=snapshot.sigma_rad,
        sigma_limit_rad=math.radians(cfg.navigation.degraded_sigma_deg),
        aiding_age_s=aiding_age_s,
        aiding_lost_after_s=cfg.aiding.lost_after_s if aiding_enabled else None,
        driver_faults=driver_faults,
        bias_steps=len(p.bias_steps.steps),
        silent=silent,
        stalled=stalled,
    )


def replay_alerts(cfg: Any, outputs: Mapping[str, Any]) -> AlertMonitor | None:
    """The alerts of a replay whose NMEA 0183 output (a ``file:``) asks for them; None
    otherwise (nothing to decide for)."""
    if getattr(getattr(cfg.output, "nmea0183", None), "alerts", "off") == "off" or "nmea0183" not in outputs:
        return None
    monitor = AlertMonitor(wall_clock=lambda: math.nan)
    monitor.attach(cfg, outputs)
    return monitor


def _once(count: int) -> int:
    """WARNING for the first refused command, DEBUG after it (a talker that floods bad or
    unknown commands must not flood the journal; the status's ``alert_commands_refused``
    counts them all)."""
    return logging.WARNING if count == 1 else logging.DEBUG


def _log_event(event: AlertEvent, via: str | None = None) -> None:
    spec = event.spec
    log.warning(
        "alert %03d %s %s%s%s",
        spec.alert_id,
        spec.name,
        event.change.value,
        f" ({event.reason})" if event.reason and event.change is Change.RAISED else "",
        f" by {via}" if via else "",
        extra={
            "event": "alert",
            "alert_id": spec.alert_id,
            "alert": spec.name,
            "change": event.change.value,
            "alert_state": event.state.value,
            "reason": event.reason,
        },
    )


__all__ = ["AlertMonitor", "replay_alerts"]
