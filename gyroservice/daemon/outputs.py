"""The daemon's outputs: the ones the registry built from ``[output.*]``, each handed every
solution with the one integrity verdict, polled by one task (20 Hz, loop time, to the next
due send), reopened with the input's backoff while in failure. A line output faster than
the poll task (TSS1 at 100 Hz, NMEA 0183 over UDP / TCP above 20 Hz) is sent from one
thread instead (:mod:`gyroservice.daemon.line_sender`). A new output kind is a registry
entry (:mod:`gyroservice.output.registry`); nothing here names one."""

from __future__ import annotations

import asyncio
import logging
import math
import threading
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from ..canbus import CanHub
from ..integrity import INVALID, Integrity, IntegrityRule
from ..output.base import Output
from ..output.publisher import poll_delay_s
from ..snapshot import Snapshot
from ..state import DaemonState
from ..wire.nmea0183 import THS_MODE
from .alerts import AlertMonitor
from .line_sender import LineSender, line_period_s
from .refusals import make_outputs

log = logging.getLogger("gyroservice.daemon")

POLL_PERIOD_S = 0.05  # the poll task's longest sleep, s (20 Hz)
_EPS_S = 1e-4  # s: a round that wakes a hair early for a due time still counts


def _wants_poll(out: Any, now_s: float, polled_s: float) -> bool:
    """Whether ``out`` is polled in the round at loop time ``now_s``: something is due (or it
    does not say when: ``next_due_s`` absent or None), it is in failure (its reopen), or a
    poll period has passed since ``polled_s`` (its reads, e.g. ISO Requests on the bus)."""
    due = getattr(out, "next_due_s", None)
    when = due() if due is not None else None
    return (
        when is None
        or when <= now_s + _EPS_S
        or getattr(out, "in_failure", False)
        or now_s - polled_s >= POLL_PERIOD_S - _EPS_S
    )


def _threaded(out: Any) -> bool:
    """Whether ``out`` is sent from the line sender's thread: a line output faster than
    the poll period."""
    period = line_period_s(out)
    return period is not None and period < POLL_PERIOD_S - _EPS_S


def integrity_rule(cfg: Any) -> IntegrityRule:
    """The integrity rule of ``cfg``: the one sigma limit, the aiding timeout."""
    return IntegrityRule(math.radians(cfg.navigation.degraded_sigma_deg), cfg.aiding.lost_after_s)


def _kind(v: Integrity) -> tuple[str, str]:
    """A verdict and the kind of its reason (its first word), not the sigma it quotes."""
    return v.verdict.value, (v.reason or "").split(" ")[0]


class Outputs(Mapping[str, Output]):
    """The running outputs by config section (read as a mapping) and the verdict they were
    last handed (:attr:`integrity`). ``injected`` outputs (tests) replace their section's
    and survive a reload."""

    def __init__(self, injected: Mapping[str, Output | None] | None = None) -> None:
        self._injected = {k: v for k, v in (injected or {}).items() if v is not None}
        self._by_section: dict[str, Output] = {}
        self.integrity: Integrity = INVALID
        self.alerts = AlertMonitor()
        #: held by the line sender's thread while it polls; taken here for everything else
        #: that touches the outputs (or the alerts their sentences read)
        self.lock = threading.RLock()  # re-entered: on_tick may deliver (update)
        self._sender: LineSender | None = None

    def __getitem__(self, section: str) -> Output:
        return self._by_section[section]

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_section)

    def __len__(self) -> int:
        return len(self._by_section)

    def build(self, cfg: Any, canbus: CanHub | None = None) -> None:
        """Build the outputs ``cfg`` enables, unless built already (ConfigError: refused);
        ``canbus``: the daemon's CAN channels, shared by the outputs on CAN."""
        if not self._by_section:
            self._by_section = make_outputs(cfg, self._injected, canbus)
            self.alerts.attach(cfg, self._by_section)

    def judge(
        self,
        rule: IntegrityRule,
        state: DaemonState,
        snapshot: Snapshot,
        aiding_age_s: float | None,
        state_reason: str | None,
        stall_s: float | None = None,
    ) -> bool:
        """Decide the verdict for the engine's ``snapshot`` (``aiding_age_s``: data seconds
        since the last accepted aiding record; ``stall_s``: the stall the input recovers
        from); True when it changed in a way worth telling (into or out of "estimated", or
        its kind of reason), which is logged here."""
        verdict = rule.judge(
            state, snapshot.heading_rad, snapshot.sigma_rad, aiding_age_s, state_reason, stall_s
        )
        if verdict == self.integrity:
            return False
        before, self.integrity = self.integrity, verdict
        if not ((verdict.estimated or before.estimated) and _kind(verdict) != _kind(before)):
            return False
        mode = THS_MODE[verdict.verdict]
        log.info(
            "heading integrity %s%s",
            mode,
            f" ({verdict.reason})" if verdict.reason else "",
            extra={
                "event": "integrity",
                "ths_mode": mode,
                "integrity": verdict.verdict.value,
                "reason": verdict.reason,
            },
        )
        return True

    def update(self, published: Snapshot) -> None:
        """Hand every output ``published`` (what may go out) and the current verdict."""
        with self.lock:
            for out in self._by_section.values():
                out.update(published, self.integrity)

    def command(self, line: str) -> bool:
        """An alert command read on an input line (ACK / ACN: True when it was one), under
        :attr:`lock` (the alert sentences are read by the line sender's thread)."""
        with self.lock:
            return self.alerts.command(line)

    def publish_heading_now(self, now_s: float) -> None:
        """A heading just became available: outputs that can (``send_fix_now``: the NMEA
        2000 publisher's 127250/127251) send it now, not at their next slot of the poll
        task (the schedule continues from here). ``now_s``: loop time, s."""
        for out in self._by_section.values():
            kick = getattr(out, "send_fix_now", None)
            if kick is not None:
                kick()
                out.poll(now_s)

    async def poll_task(
        self, reconnect_initial_s: float, reconnect_max_s: float, on_tick: Callable[[float], None]
    ) -> None:
        """Poll every output until cancelled; ``on_tick(now_s)`` first on every round (loop
        time, s: the input's rate and silence watch). A line output faster than the poll
        period is polled by the line sender's thread, started and stopped with this task. The
        outputs count and log their own I/O errors (CAN / serial); anything else they raise
        (here or in the thread) is a bug and ends the task (the supervisor exits 70). An
        output in failure is reopened after ``reconnect_initial_s``, the wait doubling up to
        ``reconnect_max_s`` while reopening fails."""
        loop = asyncio.get_running_loop()
        failing: dict[str, tuple[float, float]] = {}  # section -> (failing since / last reopen, backoff) s
        # an output due faster than the poll period and not a line output (those go to the
        # thread) makes the rounds faster: the watches and the other outputs still go at most
        # once a period, unless they are due
        ticked_s = -math.inf
        polled_s: dict[str, float] = {}  # section -> loop time of its last poll, s

        def reopen_when_failing(section: str, out: Output, now: float) -> None:
            if not getattr(out, "in_failure", False):
                failing.pop(section, None)
                return
            since, backoff = failing.get(section, (now, reconnect_initial_s))
            if section in failing and now - since >= backoff:
                log.info("reopening %s", getattr(out, "label", section))
                with self.lock:
                    ok = out.reopen()
                since, backoff = now, reconnect_initial_s if ok else min(backoff * 2, reconnect_max_s)
            failing[section] = (since, backoff)

        threaded = {s for s, out in self._by_section.items() if _threaded(out)}
        here = [out for s, out in self._by_section.items() if s not in threaded]
        sender = LineSender([self._by_section[s] for s in threaded], self.lock, loop.time, POLL_PERIOD_S)
        self._sender = sender
        sender.start()
        try:
            while True:
                if sender.error is not None:
                    raise sender.error
                now = loop.time()
                if now - ticked_s >= POLL_PERIOD_S - _EPS_S:
                    with self.lock:
                        on_tick(now)
                    ticked_s = now
                for section, out in self._by_section.items():
                    if section not in threaded:  # a threaded one is only reopened here
                        if not _wants_poll(out, now, polled_s.get(section, -math.inf)):
                            continue
                        polled_s[section] = now
                        out.poll(now)
                    reopen_when_failing(section, out, now)
                # sleep to the next due send (the 100 ms grid), at most one poll period
                await asyncio.sleep(poll_delay_s(here, loop.time(), POLL_PERIOD_S))
        finally:
            sender.stop()
            if self._sender is sender:
                self._sender = None

    def close(self, built_only: bool = False) -> None:
        """Close every output (``built_only``: the ones built from the config, which are
        then dropped so the next :meth:`build` makes them again; injected ones stay)."""
        if self._sender is not None:
            self._sender.stop()
        for section, out in list(self._by_section.items()):
            if built_only and self._injected.get(section) is out:
                continue
            try:
                out.close()
            except OSError as exc:  # pragma: no cover
                log.warning("closing output: %s", exc)
        if built_only:
            self._by_section = {}


__all__ = ["POLL_PERIOD_S", "Outputs", "integrity_rule"]
