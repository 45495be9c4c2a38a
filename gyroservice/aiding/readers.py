"""The daemon's aiding reader tasks (asyncio): NMEA 2000 from the output's CAN channel
through a python-can Notifier, NMEA 0183 from a serial port. Each is retried with the
input's backoff (``[input] reconnect_initial_s`` .. ``reconnect_max_s``) while its device
is missing or after it vanished; its counters are in :meth:`AidingReaders.status`.

The Notifier runs its own receive thread (the bus is opened with ``can_filters`` for the
aiding PGNs, so the kernel drops everything else); a frame is handed to the event loop
with ``call_soon_threadsafe`` and decoded there, on the thread that feeds the pipeline.
Passing the loop to the Notifier instead would read a SocketCAN bus from a loop
callback, where a bus error would escape into the loop's exception handler (a daemon
crash); the thread keeps it an error the reader handles: ENETDOWN (link down) keeps the
socket, which receives again after the link is up; any other error reopens the bus with
backoff.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import time
from typing import Any, Callable

from .clock import AidingClock
from .inputs import AidingFeed, n2k_source, nmea0183_source
from ..wire.nmea2000_aiding import can_filters
from .nmea0183 import MAX_LINE_BYTES

log = logging.getLogger("gyroservice.daemon.aiding")

NOTIFIER_TIMEOUT_S = 0.1  # the receive thread's recv() timeout: how fast it sees a stop
ERROR_PAUSE_S = 0.1  # a failing bus: the receive thread waits this long between errors
SERIAL_TIMEOUT_S = 0.1  # a sentence is handed on as soon as its LF is in; else after this


class _N2kListener:
    """python-can Listener: frames and errors from the Notifier's thread to the loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, on_frame: Callable, on_error: Callable) -> None:
        self._loop, self._on_frame, self._on_error = loop, on_frame, on_error

    def _post(self, fn, arg) -> None:
        try:
            self._loop.call_soon_threadsafe(fn, arg)
        except RuntimeError:  # the loop closed: the daemon is stopping
            pass

    def __call__(self, msg) -> None:  # Notifier calls listeners directly
        if msg.is_error_frame or msg.is_remote_frame:
            return
        self._post(self._on_frame, msg)

    on_message_received = __call__

    def on_error(self, exc: Exception) -> None:
        self._post(self._on_error, exc)
        time.sleep(ERROR_PAUSE_S)  # in the receive thread: no busy loop until the reader reopens

    def stop(self) -> None:
        pass


class AidingReaders:
    """The aiding inputs of one daemon config. ``pipeline``: a callable returning the
    current Pipeline; ``make_recorder``: builds the RawRecorder of the aiding log (None:
    not recorded)."""

    def __init__(self, cfg, pipeline: Callable[[], Any], make_recorder: Callable[[], Any] | None = None) -> None:
        self.cfg = cfg
        self._pipeline = pipeline
        self._make_recorder = make_recorder
        self.recorder = make_recorder() if make_recorder is not None else None
        self.feed = AidingFeed(pipeline, self.recorder.write_line if self.recorder is not None else None)
        ai = cfg.aiding
        self.sources = {}
        if ai.nmea2000.enabled:
            self.sources["nmea2000"] = n2k_source()
        if ai.nmea0183.enabled:
            self.sources["nmea0183"] = nmea0183_source()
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
        """Aiding configured and silent for more than ``[aiding] lost_after_s`` of data."""
        age = self.age_s()
        return age is not None and age > self.cfg.aiding.lost_after_s

    def status(self) -> dict[str, Any]:
        age = self.age_s()
        return {
            "enabled": self.enabled,
            "lost": self.lost(),
            "age_s": None if age is None else round(age, 3),
            "lost_after_s": self.cfg.aiding.lost_after_s,
            **{name: src.status() for name, src in self.sources.items()},
        }

    def new_session(self) -> None:
        """The IMU input (re)connected: the aiding log starts a new file with it."""
        rec = self.recorder
        if rec is not None and rec.current_path is not None:  # (a file that got nothing is kept)
            rec.close()
            self.recorder = self._make_recorder()
            self.feed.log_line = self.recorder.write_line

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()

    # ---------------------------------------------------------------- tasks
    async def _open(self, src, what: str, opener: Callable[[], Any], errors: tuple) -> Any:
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

    def _lost(self, src, what: str, exc: BaseException) -> None:
        src.connected, src.error = False, str(exc)
        log.warning("aiding %s lost: %s; reopening", what, exc, extra={"event": "aiding_lost"})

    async def _n2k_task(self) -> None:
        import can

        src = self.sources["nmea2000"]
        out = self.cfg.output.nmea2000
        what = f"NMEA 2000 on {out.interface}:{out.channel}"
        loop = asyncio.get_running_loop()
        while True:
            bus = await self._open(src, what, lambda: can.Bus(interface=out.interface, channel=out.channel,
                                                              bitrate=out.bitrate, can_filters=can_filters()),
                                   (can.CanError, OSError, ValueError))
            failed: asyncio.Future = loop.create_future()

            def on_error(exc, failed=failed) -> None:
                if getattr(exc, "error_code", None) == errno.ENETDOWN:
                    # the link went down (or the one stale ENETDOWN after it came back up): the
                    # bound socket receives again after the up, a reopen would lose frames
                    # (tests/vcan); keep it, as the IMU's CanInput does
                    if src.error is None:
                        log.warning("aiding %s: %s; waiting for the link", what, exc)
                    src.error = f"{exc} (link down)"
                elif not failed.done():
                    failed.set_result(exc)

            def on_frame(msg) -> None:
                src.error = None
                self.feed.frame(src, msg, out.channel)

            notifier = can.Notifier(bus, [_N2kListener(loop, on_frame, on_error)], timeout=NOTIFIER_TIMEOUT_S)
            try:
                exc = await failed
            finally:
                notifier.stop(timeout=2 * NOTIFIER_TIMEOUT_S)
                try:
                    bus.shutdown()
                except (can.CanError, OSError):  # pragma: no cover
                    pass
            self._lost(src, what, exc)
            await asyncio.sleep(self.cfg.input.reconnect_initial_s)

    async def _nmea0183_task(self) -> None:
        import serial

        src = self.sources["nmea0183"]
        c = self.cfg.aiding.nmea0183
        what = f"NMEA 0183 on {c.url}"
        loop = asyncio.get_running_loop()
        while True:
            port = await self._open(src, what, lambda: serial.serial_for_url(
                c.url, baudrate=c.baudrate, timeout=SERIAL_TIMEOUT_S, exclusive=True),
                (serial.SerialException, OSError, ValueError))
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
