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

The NMEA 0183 reader reads in blocks (:func:`read_block`: what the port has, gathered for
SERIAL_GATHER_S after the first byte), split into lines by the decoder, which keeps the
unfinished tail and bounds a line's length.

The IMU input has priority: every arrival's work (rate limit, log, decode, the filter
update) runs through :class:`AidingWork`, which gives the aiding at most AIDING_DUTY of the
event loop's time and AIDING_BURST_S in one go; what arrives beyond that waits in a bounded
backlog (the oldest dropped and counted, ``dropped_backlog`` in the status), so no aiding
load delays the IMU reader, the publisher, the watchdog ping or a signal by more than a
burst.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import time
from collections.abc import Callable
from typing import Any, cast

from ..aiding.clock import AidingClock
from ..aiding.inputs import AidingFeed, n2k_source, nmea0183_source
from ..canbus import CanHub, is_link_down
from ..wire.nmea2000_aiding import can_filters

log = logging.getLogger("gyroservice.daemon.aiding")

SERIAL_TIMEOUT_S = 0.1  # the serial read waits this long for a first byte
# Once a byte is in, the reader waits this long (s) for the rest of what the line is sending
# and takes it in one read: at 115200 Bd ~350 bytes per read, so the cost of one read (an
# executor round trip with its thread wake-ups, ~0.3 ms on a loaded 2-core VM) comes to
# under a microsecond per byte; a sentence is handed on at most this much later than its
# LF came in (it is stamped on the data clock then).
SERIAL_GATHER_S = 0.03
SERIAL_BLOCK_BYTES = 4096  # one read takes at most this many bytes

# The aiding work on the event loop (rate limit, log, decode, the filter update) gets at
# most this share of the loop's time on average and at most AIDING_BURST_S in one go, so
# the IMU input, the publisher, the watchdog and the signal handlers always get the loop
# (AidingWork); arrivals beyond it wait, at most AIDING_BACKLOG of them (the oldest are
# dropped and counted: the rate limit keeps the newest too).
AIDING_DUTY = 0.1
AIDING_BURST_S = 0.01
AIDING_BACKLOG = 512


class AidingWork:
    """Runs the aiding arrivals' work on the event loop within a budget of loop time: a
    token bucket of seconds, refilled at ``duty`` seconds per second up to ``burst_s``.
    While the bucket holds time and nothing waits, an arrival is worked at once (as it came,
    on the data clock of that moment); else it waits in a backlog of at most
    ``max_backlog`` arrivals, stamped with the data clock at its arrival, worked in order as
    the bucket refills (a loop callback of its own: everything else that is ready runs in
    between); beyond that bound the oldest waiting arrival is dropped and counted in
    ``dropped`` by source name. Called on the loop's thread only."""

    def __init__(
        self,
        duty: float = AIDING_DUTY,
        burst_s: float = AIDING_BURST_S,
        max_backlog: int = AIDING_BACKLOG,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not 0.0 < duty <= 1.0 or burst_s <= 0.0 or max_backlog < 1:
            raise ValueError(f"AidingWork: duty {duty}, burst_s {burst_s}, max_backlog {max_backlog}")
        self.duty, self.burst_s, self.max_backlog = duty, burst_s, max_backlog
        self._clock = clock
        self._tokens_s = burst_s
        self._t_s = clock()
        self._backlog: collections.deque[tuple[str, Callable[[float | None], object], float | None]] = (
            collections.deque()
        )
        self._handle: asyncio.Handle | None = None
        self.dropped: collections.Counter[str] = collections.Counter()
        self.deferred = 0  # arrivals that waited in the backlog
        self.busy_s = 0.0  # loop seconds spent in the work

    @property
    def backlog(self) -> int:
        return len(self._backlog)

    def submit(self, source: str, work: Callable[[float | None], object], t_s: float | None) -> None:
        """``work(t_s)``: one arrival of ``source``; ``t_s``: the data clock at its arrival
        (None: no IMU sample yet; such an arrival is worked at once, it costs nothing)."""
        if t_s is None or (not self._backlog and self._refill() > 0.0):
            self._run(work, t_s)
            return
        if len(self._backlog) >= self.max_backlog:
            self.dropped[self._backlog.popleft()[0]] += 1
        self._backlog.append((source, work, t_s))
        self.deferred += 1
        self._schedule()

    def close(self) -> None:
        """Drop what waits (a reload or the stop: the pipeline it was for is gone)."""
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
        self._backlog.clear()

    def _refill(self) -> float:
        now = self._clock()
        self._tokens_s = min(self.burst_s, self._tokens_s + (now - self._t_s) * self.duty)
        self._t_s = now
        return self._tokens_s

    def _run(self, work: Callable[[float | None], object], t_s: float | None) -> None:
        t0 = self._clock()
        try:
            work(t_s)
        finally:
            cost_s = self._clock() - t0
            self._tokens_s -= cost_s
            self.busy_s += cost_s

    def _drain(self) -> None:
        self._handle = None
        while self._backlog and self._refill() > 0.0:
            _, work, t_s = self._backlog.popleft()
            self._run(work, t_s)
        if self._backlog:
            self._schedule()

    def _schedule(self) -> None:
        if self._handle is not None:
            return
        loop = asyncio.get_running_loop()
        wait_s = -self._refill() / self.duty
        if wait_s > 0.0:
            self._handle = loop.call_later(wait_s, self._drain)
        else:
            self._handle = loop.call_soon(self._drain)


def read_block(port: Any) -> bytes:
    """What a pyserial port has: waits up to its timeout for a first byte, then
    SERIAL_GATHER_S for more, and takes what came in one read (at most SERIAL_BLOCK_BYTES);
    empty after the timeout."""
    data = port.read(1)
    if not data:
        return b""
    time.sleep(SERIAL_GATHER_S)
    n = port.in_waiting
    return data + port.read(min(n, SERIAL_BLOCK_BYTES)) if n else data


def _port_fd(port: Any) -> int | None:
    """The file descriptor of a device-backed pyserial port (a tty, a pty); None for URL
    handlers without one (socket://, rfc2217://, loop://)."""
    fd = getattr(port, "fd", None)
    return fd if isinstance(fd, int) and fd >= 0 else None


async def read_when_ready(loop: asyncio.AbstractEventLoop, port: Any, fd: int) -> bytes:
    """:func:`read_block` without a thread: waits on the loop for ``fd`` to become readable
    (an idle port costs nothing, where a read in an executor returns empty and is re-submitted
    every SERIAL_TIMEOUT_S: an executor round trip and two thread wake-ups each time), then
    SERIAL_GATHER_S for more, and takes what the port holds (at most SERIAL_BLOCK_BYTES), a
    read that does not block. Readable with nothing to read (a hang-up, an error on the
    device) goes to :func:`read_block` in an executor, which raises the port's error or
    waits out its timeout."""
    ready: asyncio.Future[None] = loop.create_future()

    def on_readable() -> None:  # called on every loop round while readable, until removed
        if not ready.done():
            ready.set_result(None)

    loop.add_reader(fd, on_readable)
    try:
        await ready
    finally:
        loop.remove_reader(fd)
    await asyncio.sleep(SERIAL_GATHER_S)
    n = port.in_waiting
    if not n:
        return cast(bytes, await loop.run_in_executor(None, read_block, port))
    return cast(bytes, port.read(min(n, SERIAL_BLOCK_BYTES)))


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
        self.work = AidingWork()
        #: sees each NMEA 0183 line first; True: it was not aiding (an ACK / ACN), skip it
        self.on_line: Callable[[str], bool] | None = None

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
            "backlog": self.work.backlog,
            **{
                name: {**src.status(), "dropped_backlog": self.work.dropped[name]}
                for name, src in self.sources.items()
            },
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
        self.work.close()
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

    def _sentence_work(self, src: Any, line: str) -> Callable[[float | None], object]:
        return lambda t_s: self.feed.sentence(src, line, t_s)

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
            self.work.submit(
                "nmea2000", lambda t_s: self.feed.frame(src, msg, out.channel, t_s), self._pipeline().last_t_s
            )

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
                fd = _port_fd(port)
                while True:
                    if fd is not None:
                        data = await read_when_ready(loop, port, fd)
                    else:
                        data = await loop.run_in_executor(None, read_block, port)
                    if not data:
                        continue
                    t_s = self._pipeline().last_t_s  # the data clock at the block's arrival
                    on_line = self.on_line
                    for line in src.decoder.lines(data):
                        if on_line is not None and on_line(line):
                            continue
                        self.work.submit("nmea0183", self._sentence_work(src, line), t_s)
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
