"""The IMU's serial input read on the event loop, for a device-backed port (a tty, a pty).

A read in an executor thread costs a round trip (two thread wake-ups and the loop's own,
~0.45 ms on a loaded 2-core VM) and pyserial's ``read(n)`` wakes in ``select`` at every
chunk the device delivers. :class:`LoopSerialReader` reads the same bytes without a thread:
it waits on the loop (a timer, or ``add_reader`` on the port's fd) and takes what the port
holds in a read that does not block. A read keeps the contract of
:meth:`~.transports.SerialInput.read`: with ``want`` (the bytes completing the next
stationarity window) it returns as soon as those bytes are in, else
``SERIAL_READ_TIMEOUT_S`` after it started with everything that arrived meanwhile. Between
the two it sleeps on a timer while the window-completing byte is still far off (from the
byte rate of the last second), and only close to it waits chunk by chunk for the fd, so a
steady stream costs about one wake-up per read instead of one per chunk, and the read that
completes a window is as prompt as before. A burst or a backlog beyond what one read(2) of
a tty returns (its line discipline's 4095 bytes) is drained fd wake-up by fd wake-up, as
fast as the kernel refills it.

A port that is readable with nothing to read (a hang-up, a device error) is read once the
blocking way, in an executor thread (:meth:`~.transports.SerialInput.read`): that raises
the port's own error (:class:`~.transports.InputLost`) or returns what came after all.
"""

from __future__ import annotations

import asyncio
import collections
import os
import time
from typing import Any

from .transports import SERIAL_CHUNK, SERIAL_READ_TIMEOUT_S, InputLost

# The byte rate (B/s) is taken over the reads of the last RATE_SPAN_S; it counts once the
# reads cover RATE_MIN_SPAN_S. Until then (and after a silence) the reader waits chunk by chunk.
RATE_SPAN_S = 1.0
RATE_MIN_SPAN_S = 0.3
# The timer wakes the reader this much before the window-completing byte is due: a fixed
# margin for the chunking of the stream (a writer or a USB adapter delivering every 10-20 ms)
# plus a share of the wait (the rate's own error); the rate itself is overstated by
# RATE_MARGIN. Erring early costs a wake-up or two; erring late would delay the heading.
WAKE_EARLY_S = 0.02
WAKE_EARLY_SHARE = 0.25
RATE_MARGIN = 1.1
# a timer may fire this early (s): a read this close to its deadline has reached it
DEADLINE_SLACK_S = 0.001
# One read(2) of a Linux tty returns at most what its line discipline buffers (4095 bytes);
# the rest waits in the kernel's flip buffers (a pty's writer blocks). A timer sleep is kept
# shorter than the stream takes to fill that buffer, and a take of FULL_TAKE_BYTES or more
# means more may be waiting (a burst, a backlog): the reader then waits on the fd, which the
# kernel makes readable again as soon as it has refilled the buffer.
LDISC_READ_BYTES = 4095
FULL_TAKE_BYTES = 4000


def _posix_read(port: Any) -> Any:
    """pyserial's posix ``Serial.read`` (None where the port is not one)."""
    try:
        from serial.serialposix import Serial
    except ImportError:  # pragma: no cover - not a posix host
        return None
    return Serial.read if isinstance(port, Serial) else None


class LoopSerialReader:
    """Reads of a :class:`~.transports.SerialInput` whose port has a file descriptor, on
    ``loop``; every read returns (monotonic s when it started, when it returned, bytes)."""

    def __init__(self, transport: Any, fd: int, loop: asyncio.AbstractEventLoop) -> None:
        self.transport = transport
        self.fd = fd
        self.loop = loop
        self._returns: collections.deque[tuple[float, int]] = collections.deque()  # (t, bytes)
        port = transport.port
        # pyserial's own posix read: the fd can be read directly (a wrapper such as spy://
        # overrides read() to see the bytes)
        self._direct = type(port).read is _posix_read(port)
        self.timer_waits = 0  # waits on a timer (counted for the benchmarks and tests)
        self.fd_waits = 0  # waits for the fd to become readable

    def rate_bytes_per_s(self) -> float | None:
        """The stream's byte rate over the last RATE_SPAN_S of reads, None without enough."""
        r = self._returns
        if len(r) < 2 or r[-1][0] - r[0][0] < RATE_MIN_SPAN_S:
            return None
        return sum(n for _, n in list(r)[1:]) / (r[-1][0] - r[0][0])

    def _returned(self, t_s: float, n: int) -> None:
        r = self._returns
        if not n:  # nothing in a whole read: a silence, the rate starts again with the data
            r.clear()
            return
        r.append((t_s, n))
        while len(r) > 2 and t_s - r[1][0] >= RATE_SPAN_S:
            r.popleft()

    def _available(self, limit: int) -> bytes:
        """At most ``limit`` bytes the port holds, without blocking (b"" when it holds none)."""
        port = self.transport.port
        if port is None:
            raise InputLost("port closed")
        try:
            if self._direct:  # one read(2) on pyserial's fd (VMIN = VTIME = 0: b"" when empty)
                try:
                    data = os.read(self.fd, limit)
                except BlockingIOError:
                    return b""
            else:  # a wrapper's own read (spy://): through pyserial
                n = port.in_waiting
                data = port.read(min(n, limit)) if n else b""
        except (*self.transport.serial_errors, OSError, TypeError, AttributeError) as exc:
            raise InputLost(f"{self.transport.url}: {exc}") from None
        if data:
            self.transport.record(data)
        return data

    async def _readable(self, timeout_s: float | None) -> bool:
        """Wait for the fd to become readable (True) or ``timeout_s`` (False)."""
        loop = self.loop
        ready: asyncio.Future[bool] = loop.create_future()

        def done(value: bool) -> None:
            if not ready.done():
                ready.set_result(value)

        self.fd_waits += 1
        loop.add_reader(self.fd, done, True)
        timer = loop.call_later(timeout_s, done, False) if timeout_s is not None else None
        try:
            return await ready
        finally:
            loop.remove_reader(self.fd)
            if timer is not None:
                timer.cancel()

    async def read(self, want: int | None = None) -> tuple[float, float, bytes]:
        """Bytes from the port, as :meth:`~.transports.SerialInput.read`: with ``want``, once
        that many are in or after SERIAL_READ_TIMEOUT_S with what came (possibly nothing);
        without, what the port holds once it holds something."""
        t0 = time.monotonic()
        if want is None:
            data = await self._take(SERIAL_CHUNK)
            while not data:
                if not await self._readable(None):  # pragma: no cover - no timeout given
                    continue
                data = await self._take(SERIAL_CHUNK, readable=True)
            return t0, time.monotonic(), data
        cap = min(max(int(want), 1), SERIAL_CHUNK)
        deadline = t0 + SERIAL_READ_TIMEOUT_S
        buf = await self._take(cap)
        full = len(buf) >= FULL_TAKE_BYTES
        while len(buf) < cap:
            now = time.monotonic()
            if now >= deadline - DEADLINE_SLACK_S:
                break
            rate = self.rate_bytes_per_s()
            if rate is None and not buf and not self._returns:
                # no stream (the start, or a silence): wait for it without a timer
                if await self._readable(None):
                    got = await self._take(cap - len(buf), readable=True)
                    buf, full = buf + got, len(got) >= FULL_TAKE_BYTES
                continue
            if rate is not None and not full:
                due = now + (cap - len(buf)) / (rate * RATE_MARGIN)
                wake = due - WAKE_EARLY_S - WAKE_EARLY_SHARE * (due - now)
                wake = min(wake, now + LDISC_READ_BYTES / rate)
                if wake > now:
                    self.timer_waits += 1
                    await asyncio.sleep(min(wake, deadline) - now)
                    got = await self._take(cap - len(buf))
                    buf, full = buf + got, len(got) >= FULL_TAKE_BYTES
                    continue
            if await self._readable(deadline - now):
                got = await self._take(cap - len(buf), readable=True)
                buf, full = buf + got, len(got) >= FULL_TAKE_BYTES
        t1 = time.monotonic()
        self._returned(t1, len(buf))
        return t0, t1, bytes(buf)

    async def _take(self, limit: int, readable: bool = False) -> bytes:
        """:meth:`_available`; nothing to read from a ``readable`` fd (a hang-up) goes to the
        blocking read (which raises the port's error, or returns what came after all)."""
        data = self._available(limit)
        return await self._blocking(limit) if readable and not data else data

    async def _blocking(self, want: int | None) -> bytes:
        """The blocking read in an executor thread, for a port readable with nothing to read."""
        data: bytes = await self.loop.run_in_executor(None, self.transport.read, want)
        return data


__all__ = ["LoopSerialReader"]
