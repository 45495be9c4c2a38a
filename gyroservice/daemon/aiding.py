"""The daemon's aiding reader tasks (asyncio): NMEA 2000 from the output's CAN channel,
NMEA 0183 from a serial port. Each is retried with the input's backoff
(``[input] reconnect_initial_s`` .. ``reconnect_max_s``) while its device is missing or
after it vanished; its counters are in :meth:`AidingReaders.status`.

The NMEA 2000 reader is a tap of the daemon's :class:`~gyroservice.canbus.CanHub`: it shares
the one bus of the output's channel with the publisher (python-can's Notifier fans it out on
the event loop's thread), takes the aiding PGNs only (the kernel's filters when it is alone on
the channel, the hub's software filter when the bus is shared) and decodes them on the thread
that feeds the pipeline. A receive error is a report, never an exception in the loop:
ENETDOWN (link down) keeps the socket, which receives again after the link is up; any other
error reopens the bus with backoff (once for all its users).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Any

from ..aiding.clock import AidingClock
from ..aiding.inputs import AidingFeed, n2k_source, nmea0183_source
from ..aiding.nmea0183 import MAX_LINE_BYTES
from ..canbus import CanHub, is_link_down
from ..wire.nmea2000_aiding import can_filters

log = logging.getLogger("gyroservice.daemon.aiding")

SERIAL_TIMEOUT_S = 0.1  # a sentence is handed on as soon as its LF is in; else after this


class AidingReaders:
    """The aiding inputs of one daemon config. ``pipeline``: a callable returning the
    current Pipeline; ``make_recorder``: builds the RawRecorder of the aiding log (None:
    not recorded); ``canbus``: the daemon's CAN channels (None: the NMEA 2000 reader opens a
    bus of its own)."""

    def __init__(
        self,
        cfg: Any,
        pipeline: Callable[[], Any],
        make_recorder: Callable[[], Any] | None = None,
        canbus: CanHub | None = None,
    ) -> None:
        self.cfg = cfg
        self._canbus = canbus
        self._pipeline = pipeline
        self._make_recorder = make_recorder
        self.recorder = make_recorder() if make_recorder is not None else None
        self.feed = AidingFeed(pipeline, self.recorder.write_line if self.recorder is not None else None)
        ai = cfg.aiding
        self.sources = {}
        if ai.nmea2000.enabled:
            self.sources["nmea2000"] = n2k_source(ai.max_speed_mps, ai.max_rate_hz)
        if ai.nmea0183.enabled:
            self.sources["nmea0183"] = nmea0183_source(ai.max_speed_mps, ai.max_rate_hz)
        self.clock = AidingClock()

    @property
    def enabled(self) -> bool:
        return bool(self.sources)

    def tasks(self) -> dict[str, Any]:
        """Coroutines to spawn, by task name."""
        out = {}
        if "nmea2000" in self.sources:
            out["aiding-nmea2000"] = self._n2k_task()
        if "nmea0183" in self.sources:
            out["aiding-nmea0183"] = self._nmea0183_task()
        return out

    # ---------------------------------------------------------------- integrity
    def age_s(self) -> float | None:
        """Data seconds since the last accepted aiding record (or since aiding was first
        awaited, while none came: :class:`~.clock.AidingClock`); None without aiding or
        before the first IMU sample."""
        if not self.enabled:
            return None
        pipe = self._pipeline()
        return self.clock.age_s(pipe.last_t_s, getattr(pipe, "last_aid_t_s", None))

    def lost(self) -> bool:
        """Aiding configured and no record accepted for more than ``[aiding] lost_after_s``
        of data (records received but rejected by the filter do not count)."""
        age = self.age_s()
        return age is not None and age > self.cfg.aiding.lost_after_s

    def status(self) -> dict[str, Any]:
        """``lost`` / ``age_s`` (of the last accepted record), each input's counters, and
        ``records``: per record source, ``received`` (decoded, handed to the pipeline),
        ``used`` / ``rejected`` by the navigator's filter and ``dropped_rate`` (by the rate
        limit, never decoded)."""
        age = self.age_s()
        return {
            "enabled": self.enabled,
            "lost": self.lost(),
            "age_s": None if age is None else round(age, 3),
            "lost_after_s": self.cfg.aiding.lost_after_s,
            "max_rate_hz": self.cfg.aiding.max_rate_hz,
            "records": self.record_counts(),
            **{name: src.status() for name, src in self.sources.items()},
        }

    def record_counts(self) -> dict[str, dict[str, int]]:
        """received / used / rejected / dropped_rate per record source (see :meth:`status`)."""
        counts = getattr(self._pipeline(), "aid_counts", None)  # (a stand-in pipeline may have none)
        have = counts() if counts is not None else {}
        out: dict[str, dict[str, int]] = {k: dict(v) for k, v in have.items()}
        for src in self.sources.values():
            for name, n in src.limiter.dropped().items():
                o = out.setdefault(name, {"received": 0, "used": 0, "rejected": 0})
                o["dropped_rate"] = o.get("dropped_rate", 0) + n
        for o in out.values():
            o.setdefault("dropped_rate", 0)
        return dict(sorted(out.items()))

    def new_session(self) -> None:
        """The IMU input (re)connected: the aiding log starts a new file with it."""
        rec = self.recorder
        if rec is not None and rec.current_path is not None and self._make_recorder is not None:
            rec.close()  # (a file that got nothing is kept)
            self.recorder = self._make_recorder()
            self.feed.log_line = self.recorder.write_line

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()

    # ---------------------------------------------------------------- tasks
    async def _open(
        self, src: Any, what: str, opener: Callable[[], Any], errors: tuple[type[BaseException], ...]
    ) -> Any:
        """``opener()`` (in an executor), retried with the input's backoff until it works
        (each distinct error logged once); ``src`` is marked connected."""
        loop = asyncio.get_running_loop()
        delay = self.cfg.input.reconnect_initial_s
        while True:
            try:
                handle = await loop.run_in_executor(None, opener)
                break
            except errors as exc:
                if src.error != str(exc):
                    log.warning("aiding %s: cannot open: %s; retrying", what, exc)
                src.error, src.connected = str(exc), False
                await asyncio.sleep(delay)
                delay = min(delay * 2, self.cfg.input.reconnect_max_s)
        src.reconnects += src.opened
        src.opened = src.connected = True
        src.error = None
        log.info("aiding %s connected", what, extra={"event": "aiding_connected"})
        return handle

    def _lost(self, src: Any, what: str, exc: BaseException) -> None:
        src.connected, src.error = False, str(exc)
        log.warning("aiding %s lost: %s; reopening", what, exc, extra={"event": "aiding_lost"})

    async def _n2k_task(self) -> None:
        import can

        src = self.sources["nmea2000"]
        out = self.cfg.output.nmea2000
        what = f"NMEA 2000 on {out.interface}:{out.channel}"
        loop = asyncio.get_running_loop()
        failed: asyncio.Future[BaseException] = loop.create_future()

        def on_error(exc: BaseException) -> None:  # on the loop's thread
            if is_link_down(exc):
                # the link went down (or the one stale ENETDOWN after it came back up): the
                # bound socket receives again after the up, a reopen would lose frames
                # (tests/vcan); keep it, as the IMU's CanInput does
                if src.error is None:
                    log.warning("aiding %s: %s; waiting for the link", what, exc)
                src.error = f"{exc} (link down)"
            elif not failed.done():
                failed.set_result(exc)

        def on_frame(msg: Any) -> None:  # on the loop's thread
            if msg.is_remote_frame:
                return
            src.error = None
            self.feed.frame(src, msg, out.channel)

        hub = self._canbus if self._canbus is not None else CanHub(loop)
        tap = hub.attach(
            out.interface,
            out.channel,
            out.bitrate,
            name="NMEA 2000 aiding",
            filters=can_filters(),
            on_frame=on_frame,
            on_error=on_error,
        )
        try:
            while True:  # tap.open: opens the bus, or reopens it when it failed (once for all its users)
                await self._open(src, what, tap.open, (can.CanError, OSError, ValueError))
                exc = await failed
                failed = loop.create_future()
                self._lost(src, what, exc)
                await asyncio.sleep(self.cfg.input.reconnect_initial_s)
        finally:
            tap.close()

    async def _nmea0183_task(self) -> None:
        import serial

        src = self.sources["nmea0183"]
        c = self.cfg.aiding.nmea0183
        what = f"NMEA 0183 on {c.url}"
        loop = asyncio.get_running_loop()
        while True:
            port = await self._open(
                src,
                what,
                lambda: serial.serial_for_url(
                    c.url, baudrate=c.baudrate, timeout=SERIAL_TIMEOUT_S, exclusive=True
                ),
                (serial.SerialException, OSError, ValueError),
            )
            try:
                while True:
                    data = await loop.run_in_executor(None, port.read_until, b"\n", MAX_LINE_BYTES + 2)
                    for line in src.decoder.lines(data) if data else ():
                        self.feed.sentence(src, line)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError / AttributeError: pyserial internals on a port closed under it
                self._lost(src, what, exc)
            finally:
                src.connected = False
                try:
                    port.close()
                except Exception:  # pragma: no cover
                    pass
            await asyncio.sleep(self.cfg.input.reconnect_initial_s)
