"""The daemon's input task: open the configured input (retried with backoff while it is
unavailable), read it into the engine, hand each new solution out, reopen the input when it
is lost; and the silence watch (a live input that sends nothing: the heading withdrawn, then
the alignment restarted). Every time here is loop time (s); the engine counts samples.

The driver is a plugin's code: an exception from its ``feed`` / ``feed_can`` /
``bytes_wanted`` (a driver without the never-raise guard) is a :class:`DriverFault`, handled
as a lost input: logged once per distinct fault with the plugin's name and distribution (no
traceback), counted (``InputLink.driver_faults``, in the status), and the input reopened
after the input's backoff, which keeps growing while the driver keeps failing."""

from __future__ import annotations

import asyncio
import datetime
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from ..canbus import CanHub
from ..drivers import driver_origin
from ..engine.pipeline import ALIGNED, WAITING, Pipeline
from ..errors import GyroserviceError
from ..output.publisher import STALE_AFTER_S as INPUT_SILENT_S
from ..samples import ImuBlock
from .transports import EndOfInput, InputLost, open_input
from .transports_loop import LoopSerialReader

log = logging.getLogger("gyroservice.daemon")

# A live input that falls silent this long (s) restarts the alignment: the unit may have
# been moved while nothing was seen, and sequence counters (7 bits on a KVH 1750 in
# Format A) cannot tell how long a longer gap was.
INPUT_SILENCE_RESTART_S = 2.0
# ... and one silent INPUT_SILENT_S (s) is reported as such, with no heading in the status
# or sd_notify: the publishers' own staleness limit (127250 and HDT go "not available"
# then), so every output withdraws the heading together.


class RateMeter:
    """Input rate, samples per wall-clock second, over the last completed interval; before
    the first one completes, over the part seen so far (None before any sample)."""

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self._rate_hz: float | None = None
        self._t0: float | None = None
        self._t_last = 0.0
        self._n = 0

    @property
    def rate_hz(self) -> float | None:
        if self._rate_hz is not None:
            return self._rate_hz
        if self._t0 is not None and self._t_last > self._t0:
            return self._n / (self._t_last - self._t0)
        return None

    def add(self, n: int, now: float) -> None:
        """``n`` samples read at loop time ``now`` (s)."""
        if self._t0 is None:  # the first read opens the interval (it may hold a backlog)
            self._t0 = now
            return
        self._n += n
        self._t_last = now
        self.tick(now)

    def tick(self, now: float) -> None:
        """Close the interval when ``now`` (loop time, s) is past its end."""
        if self._t0 is None:
            return
        dt = now - self._t0
        if dt >= self.interval_s:
            self._rate_hz = self._n / dt
            self._t0, self._n = now, 0


# A stall: the daemon's loop held this long (s) between two rounds of the poll task (every
# 50 ms at most), or the newest sample of a read this late for the data's own pace (a
# backlog: the process was stopped, the reader blocked on a disk, the VM suspended). Five
# 127250 periods: above the serial reader's 0.1 s timeout and a loaded host's scheduling
# hiccups, so only a real stall withdraws the heading.
STALL_AFTER_S = 0.5
# a read that blocked this long (s) found the port drained: what it returns is current
READ_WAITED_S = 0.005


class DataClock:
    """Time honesty: how far the input's data is behind the host's clock, in monotonic s.

    Every read gives (the monotonic times it started and returned, the data time of its
    newest sample). ``offset`` = return time - data time is smallest for a read that came as
    soon as its data did; its minimum over the last minute (``OFFSET_WINDOW_S``, so a drift
    between the unit's and the host's clocks is followed) maps data time to host time. The
    data is *stalled* (:meth:`stall_s` not None) after a gap of the poll task's rounds or a
    read lagging that mapping, each longer than ``stall_after_s``, until fresh samples have
    come: a read back within ``stall_after_s`` of the mapping, or one that started after the
    stall was seen and had to wait for the port (the backlog is read: the mapping starts
    again from it, in case samples were lost in the stall), or a lag that has stopped
    shrinking for ``stall_after_s`` (the backlog is drained: a source slower than the host's
    clock, as a player on a loaded machine, lags more and more without being behind; the
    mapping starts again there). ``live`` False (a file): never stalled, a file has no pace."""

    # short: a source whose pace differs from the host's clock (a player on a loaded host, a
    # unit's oscillator) drifts by pace error x window, which must stay below stall_after_s
    OFFSET_WINDOW_S = 5.0
    _BUCKET_S = 1.0
    _SHRINK_S = 0.02  # a lag this much below the least one seen in the stall is still shrinking

    def __init__(self, live: bool = True, stall_after_s: float = STALL_AFTER_S) -> None:
        self.live = live
        self.stall_after_s = stall_after_s
        self._buckets: list[tuple[float, float]] = []  # (bucket start, min offset), monotonic s
        self._last_tick_s: float | None = None
        self._stall_s: float | None = None  # the longest lag of the stall, while stalled
        self._stall_seen_s = 0.0  # when it was seen (monotonic s)
        self._least_lag: tuple[float, float] | None = None  # (lag, when) of the stall's least lag
        self._prev_read: tuple[float, float] | None = None  # (return time, data time) of the last read
        self.last_data_t_s: float | None = None

    def offset_s(self) -> float | None:
        """Host time minus data time of a read that came at once (s); None before a read."""
        return min(m for _, m in self._buckets) if self._buckets else None

    def _offset(self, now_s: float, offset_s: float, restart: bool = False) -> None:
        if restart:
            self._buckets.clear()
        if self._buckets and now_s - self._buckets[-1][0] < self._BUCKET_S:
            start, m = self._buckets[-1]
            self._buckets[-1] = (start, min(m, offset_s))
        else:
            self._buckets.append((now_s, offset_s))
        while now_s - self._buckets[0][0] > self.OFFSET_WINDOW_S:
            self._buckets.pop(0)

    def _stalled(self, now_s: float, lag_s: float) -> bool:
        """A stall of ``lag_s`` seen at ``now_s``; True when it starts one."""
        started = self._stall_s is None
        self._stall_s = max(self._stall_s or 0.0, lag_s)
        self._stall_seen_s = now_s
        return started

    @property
    def stalled(self) -> bool:
        """The data is recovering from a stall (an overdue poll round not counted)."""
        return self._stall_s is not None

    def tick(self, now_s: float) -> float | None:
        """A round of the poll task at ``now_s``; the gap since the last round (s) when it
        is a stall, else None."""
        last, self._last_tick_s = self._last_tick_s, now_s
        gap_s = now_s - last if last is not None else 0.0
        if not (self.live and self.last_data_t_s is not None and gap_s > self.stall_after_s):
            return None
        self._stalled(now_s, gap_s)
        return gap_s

    def read(self, t0_s: float, t1_s: float, data_t_s: float) -> bool:
        """A read that started at ``t0_s``, returned at ``t1_s`` (monotonic s) with samples up
        to data time ``data_t_s`` (s); True when the stall state changed."""
        if self.last_data_t_s is not None and data_t_s < self.last_data_t_s:
            self._buckets.clear()  # the data clock started again (a driver reset)
        self.last_data_t_s = data_t_s
        offset = self.offset_s()
        lag_s = 0.0 if offset is None else (t1_s - data_t_s) - offset
        waited = t1_s - t0_s >= READ_WAITED_S
        if not self.live:
            self._offset(t1_s, t1_s - data_t_s)
            return False
        prev, self._prev_read = self._prev_read, (t1_s, data_t_s)
        if self._stall_s is None:
            self._offset(t1_s, t1_s - data_t_s)
            # a backlog brings its data at the pace it was made; a source slower than the
            # host's clock (a player on a loaded machine) lags more and more but is not behind
            paced = prev is None or data_t_s - prev[1] >= 0.5 * (t1_s - prev[0])
            return lag_s > self.stall_after_s and paced and self._stalled(t1_s, lag_s)
        least = self._least_lag
        if least is None or lag_s < least[0] - self._SHRINK_S:
            self._least_lag = least = (lag_s, t1_s)
        drained = t1_s - least[1] >= self.stall_after_s
        if lag_s <= self.stall_after_s or (waited and t0_s >= self._stall_seen_s) or drained:
            self._offset(t1_s, t1_s - data_t_s, restart=lag_s > self.stall_after_s)
            self._stall_s = self._least_lag = None
            return True
        self._stalled(t1_s, lag_s)
        return False

    def stall_s(self, now_s: float) -> float | None:
        """How long the stall the data is recovering from was (s), None when the data is
        current; a poll round overdue by more than ``stall_after_s`` at ``now_s`` is a stall
        already (the status may be asked before the poll task runs again)."""
        if not self.live:
            return None
        if self._stall_s is not None:
            return self._stall_s
        last = self._last_tick_s
        if last is not None and self.last_data_t_s is not None and now_s - last > self.stall_after_s:
            return now_s - last
        return None

    def age_s(self, now_s: float, data_t_s: float | None) -> float | None:
        """Host seconds from the sample at data time ``data_t_s`` to ``now_s`` (monotonic),
        None before a read or without a sample."""
        offset = self.offset_s()
        if offset is None or data_t_s is None:
            return None
        return max(0.0, now_s - (data_t_s + offset))


class DriverFault(GyroserviceError):
    """The input driver raised while decoding (a bug in the plugin): the input is reopened."""


@dataclass
class InputLink:
    """The input as the status reads it: connected or not, the last error, reconnects since
    start, the rate, loop times (s) of the last data and of the start of a silence."""

    connected: bool = False
    error: str | None = None
    reconnects: int = 0
    rate: RateMeter = field(default_factory=RateMeter)
    last_input_s: float | None = None  # loop time of the last data (or of the connect)
    silent_since_s: float | None = None  # loop time the input went silent, while it is
    driver_faults: int = 0  # exceptions the driver raised while decoding, since start

    def reset(self) -> None:
        """A new config (reload): a fresh rate and connection; reconnects keep counting."""
        self.connected, self.error, self.rate = False, None, RateMeter()
        self.last_input_s = self.silent_since_s = None

    def silence(self, loop_now_s: float) -> tuple[float, str] | None:
        """(seconds, ISO UTC time) the live input has been silent at loop time ``loop_now_s``,
        while it is."""
        if self.silent_since_s is None:
            return None
        silent_s = loop_now_s - self.silent_since_s
        since = datetime.datetime.fromtimestamp(time.time() - silent_s, datetime.UTC)
        return silent_s, since.isoformat(timespec="milliseconds").replace("+00:00", "Z")


class InputHost(Protocol):
    """What the input task needs from the service around it."""

    cfg: Any
    pipeline: Pipeline

    @property
    def canbus(self) -> CanHub | None:
        """The daemon's CAN channels: a CAN input shares its channel's bus."""

    def deliver(self) -> None:
        """The engine's current solution to every output."""

    def publish_heading_now(self, now_s: float) -> None:
        """A heading just became available at loop time ``now_s`` (s)."""

    def status_changed(self) -> None:
        """The status text changed (sd_notify)."""

    def new_session(self) -> None:
        """The input (re)connected: the aiding log starts a new session."""

    def end_of_input(self) -> None:
        """A file input ended."""


class InputTask:
    """The input of one :class:`InputHost`; ``stopping`` is set when the daemon stops (the
    reads, in executor threads, end at their next return)."""

    def __init__(self, host: InputHost, stopping: threading.Event) -> None:
        self.host = host
        self.stopping = stopping
        self.link = InputLink()
        self._transport: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None  # the loop run() runs on
        self._faults_said: set[str] = set()  # the driver faults logged already
        self.clock = DataClock()  # time honesty (a new one per connection)

    def silence(self) -> tuple[float, str] | None:
        """(seconds, ISO UTC time) the live input has been silent, while it is (see
        InputLink); callable from any thread."""
        if self.link.silent_since_s is None or self._loop is None:
            return None
        return self.link.silence(self._loop.time())

    def tick(self, now: float) -> None:
        """The poll task's round at loop time ``now`` (s): the rate's interval, the stall and
        silence watches."""
        self.link.rate.tick(now)
        was_stalled = self.clock.stalled
        if self.clock.tick(now) is not None:
            link = self.link
            if link.silent_since_s is None and link.last_input_s is not None:
                # a frozen daemon heard no silence: the backlog is on its way (no restart)
                link.last_input_s = max(link.last_input_s, now)
            if not was_stalled:
                self._stall_changed(now)
        self.check_silence(now)

    def stall_s(self) -> float | None:
        """How long the stall the input is recovering from was (s), None when its data is
        current (:class:`DataClock`); callable from any thread."""
        return self.clock.stall_s(time.monotonic())

    def heading_age_s(self) -> float | None:
        """Host seconds since the sample the solution is as of (:class:`DataClock`)."""
        return self.clock.age_s(time.monotonic(), self.host.pipeline.last_t_s)

    def _stall_changed(self, now: float) -> None:
        stall = self.clock.stall_s(now)
        if stall is not None:
            log.warning(
                "stalled for %.2f s (the data is behind the clock): heading withdrawn until fresh samples",
                stall,
                extra={"event": "stall", "stall_s": round(stall, 3)},
            )
        else:
            log.info("fresh samples after the stall: heading back", extra={"event": "stall_end"})
        self.host.deliver()
        self.host.status_changed()  # sd_notify STATUS= says it too

    def check_silence(self, now: float) -> None:
        """A connected live input that has sent nothing for INPUT_SILENT_S: the heading is
        withdrawn from the status and sd_notify (the publishers' staleness limit withdraws
        it from 127250 / HDT at the same time); after INPUT_SILENCE_RESTART_S the
        alignment restarts (state WAITING_STATIONARY, the reason says since when)."""
        link = self.link
        last = link.last_input_s
        if last is None or not link.connected or now - last <= INPUT_SILENT_S:
            return
        pipe = self.host.pipeline
        if link.silent_since_s is None:
            link.silent_since_s = last
            log.warning(
                "input silent for %.1f s: heading withdrawn", now - last, extra={"event": "input_silent"}
            )
            self.host.status_changed()
        if now - last > INPUT_SILENCE_RESTART_S and pipe.state != WAITING:
            silence = link.silence(now)
            assert silence is not None
            log.warning(
                "input silent for %.1f s: restarting the alignment", now - last, extra={"event": "input_gap"}
            )
            pipe.restart(f"input silent since {silence[1]}: the unit may have moved unseen")
            self.host.deliver()

    def _resumed(self, now: float) -> None:
        """Data again at loop time ``now`` (s) after a silence (see check_silence)."""
        link = self.link
        if link.silent_since_s is not None:
            log.info(
                "input back after %.1f s of silence", now - link.silent_since_s, extra={"event": "input_back"}
            )
            link.silent_since_s = None
            self.host.status_changed()
        link.last_input_s = now

    async def run(self) -> None:
        """Open the input (retried with backoff while it is unavailable), stream it through
        the pipeline, reopen it when it is lost; returns at the end of an input file."""
        loop = self._loop = asyncio.get_running_loop()
        inp = self.host.cfg.input
        delay = inp.reconnect_initial_s
        first = True
        while not self.stopping.is_set():
            if not await self._open(loop, delay):
                await asyncio.sleep(delay)
                delay = min(delay * 2, inp.reconnect_max_s)
                continue
            if not first:
                self.link.reconnects += 1
            first = False
            try:
                flowed, lost = await self._stream(loop)
            except EndOfInput:
                log.info("end of input file %s", inp.url)
                self.close()
                self.link.connected = False
                self.host.end_of_input()
                return
            if flowed and not isinstance(lost, DriverFault):
                delay = inp.reconnect_initial_s  # data flowed: the backoff starts again
            if isinstance(lost, DriverFault):
                self._driver_fault(lost, delay)
            elif lost is not None:
                log.warning(
                    "input lost: %s; reconnecting in %.2f s", lost, delay, extra={"event": "input_lost"}
                )
                self.link.error = str(lost)
            self.close()
            # the alignment restarts before the link reads disconnected: a reader of the status
            # (another thread) that sees "not connected" sees the heading withdrawn with it
            self.host.pipeline.restart("driver fault" if isinstance(lost, DriverFault) else "input lost")
            self.link.last_input_s = self.link.silent_since_s = None
            self.link.connected = False
            self.host.deliver()
            await asyncio.sleep(delay)
            delay = min(delay * 2, inp.reconnect_max_s)

    def _driver_fault(self, fault: DriverFault, delay_s: float) -> None:
        """Count a driver fault; log it (no traceback: the plugin's bug, named) the first
        time it happens."""
        link = self.link
        link.driver_faults += 1
        text = str(fault)
        if text not in self._faults_said:  # a driver failing on every frame logs it once
            self._faults_said.add(text)
            log.error(
                "%s; reopening the input in %.2f s (fault %d)",
                text,
                delay_s,
                link.driver_faults,
                extra={"event": "driver_fault", "driver_faults": link.driver_faults},
            )
        link.error = text

    def _decoder(self) -> tuple[Callable[[Any], ImuBlock], Callable[[], int | None]]:
        """The driver's decode and bytes-wanted calls, each raising a DriverFault naming the
        plugin for anything the driver raises."""
        pipe = self.host.pipeline
        driver = pipe.driver
        name = self.host.cfg.input.driver
        decode = driver.feed_can if driver.kind == "can" else driver.feed

        def fault(what: str, exc: Exception) -> DriverFault:
            return DriverFault(f"{driver_origin(name)}: {what} raised {type(exc).__name__}: {exc}")

        def feed(data: Any) -> ImuBlock:
            try:
                block = decode(data)
            except Exception as exc:  # the contract is "never raises": a bug in the plugin
                raise fault(f"{decode.__name__}()", exc) from None
            if not isinstance(block, ImuBlock):  # the engine would fail on it
                raise fault(
                    f"{decode.__name__}()", TypeError(f"returned {type(block).__name__}, not an ImuBlock")
                )
            return block

        def wanted() -> int | None:
            try:
                return pipe.bytes_wanted()
            except Exception as exc:
                raise fault("bytes_wanted()", exc) from None

        return feed, wanted

    async def _open(self, loop: asyncio.AbstractEventLoop, delay_s: float) -> bool:
        """Open the configured input; False (logged once per distinct error) when it is
        unavailable, the caller retrying after ``delay_s`` (s)."""
        driver = self.host.pipeline.driver
        filters = driver.can_filters() if driver.kind == "can" else None
        try:
            self._transport = await loop.run_in_executor(
                None, open_input, self.host.cfg, filters, self.host.canbus
            )
        except InputLost as exc:
            if self.link.error != str(exc):
                log.warning("input unavailable: %s; retrying in %.2f s", exc, delay_s)
            self.link.error = str(exc)
            return False
        self.link.connected = True
        self.link.error = None
        self.host.new_session()  # the aiding log follows the raw recording's sessions
        log.info("input connected: %s", self._transport.describe(), extra={"event": "connected"})
        return True

    async def _stream(self, loop: asyncio.AbstractEventLoop) -> tuple[bool, InputLost | DriverFault | None]:
        """Read the open transport into the pipeline until it is lost or the daemon stops.
        Returns (samples came through, the loss or None); EndOfInput propagates."""
        pipe = self.host.pipeline
        kind = pipe.driver.kind
        transport_read = self._transport.read
        decode, bytes_wanted = self._decoder()

        def read(*want: int | None) -> tuple[float, float, Any]:  # timed, for the DataClock
            t0 = time.monotonic()
            data = transport_read(*want)
            return t0, time.monotonic(), data

        sized = bool(getattr(self._transport, "sized_reads", False)) and kind != "can"
        live = self.host.cfg.input.transport != "file"
        fileno = getattr(self._transport, "fileno", None)
        fd = fileno() if fileno is not None and kind != "can" else None
        on_loop = LoopSerialReader(self._transport, fd, loop) if fd is not None else None
        flowed = False
        self.clock = DataClock(live)
        if live:
            self.link.last_input_s = loop.time()  # silent from here if nothing comes
        try:
            while not self.stopping.is_set():
                if on_loop is not None:  # a tty / pty: no executor round trip per read
                    t0, t1, data = await on_loop.read(bytes_wanted() if sized else None)
                elif sized:
                    t0, t1, data = await loop.run_in_executor(None, read, bytes_wanted())
                else:
                    t0, t1, data = await loop.run_in_executor(None, read)
                if not data:
                    continue
                if live:  # a gap long enough to restart the alignment is the poll loop's to see
                    self._resumed(loop.time())
                aligned_before = pipe.alignments
                n = pipe.process(decode(data))  # the engine's own exceptions stay fatal (a bug)
                if n:
                    now = loop.time()
                    self.link.rate.add(n, now)
                    flowed = True
                    if pipe.last_t_s is not None and self.clock.read(t0, t1, pipe.last_t_s):
                        self._stall_changed(now)  # (delivers)
                    else:
                        self.host.deliver()
                    if pipe.alignments != aligned_before and pipe.state == ALIGNED:
                        self.host.publish_heading_now(now)
        except (InputLost, DriverFault) as exc:
            return flowed, exc
        return flowed, None

    def close(self) -> None:
        """Close the open transport, if any."""
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()


__all__ = [
    "INPUT_SILENCE_RESTART_S",
    "INPUT_SILENT_S",
    "STALL_AFTER_S",
    "DataClock",
    "DriverFault",
    "InputLink",
    "InputTask",
    "RateMeter",
]
