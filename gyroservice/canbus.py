"""One python-can bus per CAN channel, fanned out to every part of the daemon that uses it.

The NMEA 2000 publisher (sends, and reads address claims and ISO requests), the NMEA 2000
aiding reader (129026, 129025, ... on the publisher's channel) and the CAN IMU input may all
sit on one channel. A :class:`CanHub` opens one ``can.Bus`` per (interface, channel) and hands
each user a :class:`CanTap`: the frames its ``filters`` pass (a bounded queue, or a callback)
and the shared bus to send on.

Reading:

* with an event loop (the daemon), one python-can ``Notifier`` per bus with ``loop=``: a bus
  with a file descriptor (SocketCAN) is read by the loop itself (``add_reader``, no thread),
  one without (``virtual``) by the Notifier's thread, which hands each frame to the loop; the
  taps get their frames on the loop's thread either way;
* without one (``gyroservice replay`` publishing, a publisher driven by hand), no Notifier:
  a tap that reads drains what the bus holds into every tap's queue, so a frame sent before
  a poll is seen at that poll.

Filters: a channel with one user is opened with that user's ``filters`` (on SocketCAN the
kernel drops everything else); a shared one with the union of them (no filter when a user
takes everything) and each tap filters in software. Receive errors never reach the Notifier
or the loop: ENETDOWN (link down, or the one stale ENETDOWN after it came back up) keeps the
socket, which receives again after the up; any other error marks the bus failed, stops its
reading and is reported to every tap. :meth:`CanTap.reopen` reopens a failed or closed bus
once for all its users (or the bus of a sole user, whatever the cause); a healthy shared bus
is kept, so one user's send failures never cost the others their socket.

Memory is bounded: a tap's queue holds at most ``max_frames`` frames, the newest are dropped
beyond that (as a full kernel receive buffer drops them) and counted in ``dropped``.
"""

from __future__ import annotations

import collections
import errno
import logging
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, cast

import can

log = logging.getLogger("gyroservice.canbus")

#: a python-can filter: ``can_id``, ``can_mask`` and optionally ``extended``
CanFilter = Mapping[str, Any]
#: what a queue-reading tap holds at most, frames (~0.5 KiB each)
DEFAULT_MAX_FRAMES = 8192
NOTIFIER_TIMEOUT_S = 0.1  # a Notifier thread's recv() timeout (virtual bus): how fast it sees a stop
ERROR_PAUSE_S = 0.1  # a failing bus read by a thread: the thread waits this long between errors
MAX_PUMP_FRAMES = 512  # without a loop: frames one read drains from the bus at most
# Receive buffer of a SocketCAN socket, bytes. The default (net.core.rmem_default, ~208 KiB)
# holds only ~270 classic frames (each costs ~770 bytes of buffer): 0.9 s at 100 Hz x 3
# frames, 90 ms at 1 kHz; a longer stall of the reader (GC pause, busy host) and the kernel
# drops frames silently. 4 MiB rides out seconds.
CAN_RCVBUF_BYTES = 4 << 20


class EventLoop(Protocol):
    """What the hub uses of an asyncio event loop (it imports no asyncio: the daemon hands its
    loop in, python-can's Notifier reads the buses on it)."""

    def call_soon_threadsafe(self, callback: Callable[..., object], *args: Any) -> Any: ...

    def is_closed(self) -> bool: ...


def enlarge_rcvbuf(bus: Any, size_bytes: int = CAN_RCVBUF_BYTES) -> None:
    """SO_RCVBUFFORCE (needs CAP_NET_ADMIN), else SO_RCVBUF (capped at net.core.rmem_max), on
    a bus with a socket (SocketCAN); nothing on others."""
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return
    # Python's socket module does not export SO_RCVBUFFORCE (Linux: 33)
    for opt in (getattr(socket, "SO_RCVBUFFORCE", 33), socket.SO_RCVBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, size_bytes)
            return
        except OSError:
            continue


def matches(filters: Sequence[CanFilter] | None, msg: can.Message) -> bool:
    """python-can's filter rule: no filters pass everything; else a frame passes when for one
    filter ``(id ^ can_id) & can_mask == 0`` and, if the filter says, its id kind matches."""
    if not filters:
        return True
    for f in filters:
        if "extended" in f and bool(f["extended"]) != msg.is_extended_id:
            continue
        if (msg.arbitration_id ^ int(f["can_id"])) & int(f["can_mask"]) == 0:
            return True
    return False


def is_link_down(exc: BaseException) -> bool:
    """The error a SocketCAN socket reports while its link is down (ENETDOWN)."""
    return getattr(exc, "error_code", None) == errno.ENETDOWN


class CanTap:
    """One user's share of a channel (made by :meth:`CanHub.attach`). ``on_frame(msg)``: called
    with each frame the filters pass (on the loop's thread in the daemon); without it the
    frames wait in a bounded queue for :meth:`get` / :meth:`recv_nowait`. ``on_error(exc)``:
    called with each receive error (failures and link-down alike)."""

    def __init__(
        self,
        channel: _Channel,
        name: str,
        filters: Sequence[CanFilter] | None,
        on_frame: Callable[[can.Message], None] | None,
        on_error: Callable[[BaseException], None] | None,
        max_frames: int,
    ) -> None:
        if max_frames < 1:
            raise ValueError(f"max_frames must be at least 1 (got {max_frames})")
        self._channel = channel
        self.name = name
        self.filters: tuple[CanFilter, ...] | None = tuple(filters) if filters else None
        self._on_frame = on_frame
        self._on_error = on_error
        self.max_frames = max_frames
        self._queue: collections.deque[can.Message] = collections.deque()
        self._cond = threading.Condition()
        self._pending_error: BaseException | None = None
        self.dropped = 0  # frames lost to a full queue
        self.errors = 0  # receive errors reported
        self.closed = False

    # -- the shared bus ------------------------------------------------------------------
    @property
    def channel(self) -> str:
        return self._channel.channel

    @property
    def bus(self) -> can.BusABC | None:
        """The shared bus (None while it is not open)."""
        return self._channel.bus

    @property
    def failed(self) -> BaseException | None:
        """The receive error that failed the bus (None while it is healthy)."""
        return self._channel.failed

    @property
    def shared(self) -> bool:
        """Another user is on this channel."""
        return len(self._channel.taps) > 1

    def open(self) -> None:
        """Open the channel's bus if it is not open (blocking: the python-can constructor);
        raises what ``can.Bus`` raises."""
        self._channel.open()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send on the shared bus; ``can.CanOperationError`` when it is not open."""
        bus = self._channel.bus
        if bus is None:
            raise can.CanOperationError(f"CAN {self.channel}: bus not open")
        bus.send(msg, timeout=timeout)

    def reopen(self) -> bool:
        """Reopen the bus if it failed or is closed, or if this tap is its only user; a healthy
        shared bus is kept. True when the bus is open afterwards."""
        return self._channel.reopen(self)

    def close(self) -> None:
        """Leave the channel; the last user's close shuts the bus down."""
        if not self.closed:
            self.closed = True
            self._channel.detach(self)
            with self._cond:
                self._cond.notify_all()

    # -- frames --------------------------------------------------------------------------
    def take_error(self) -> BaseException | None:
        """The latest receive error not yet taken (None: none since the last call)."""
        with self._cond:
            exc, self._pending_error = self._pending_error, None
        return exc

    def recv_nowait(self) -> can.Message | None:
        """The oldest queued frame, or None."""
        if self._channel.pull:
            self._channel.pump(0.0)
        with self._cond:
            return self._queue.popleft() if self._queue else None

    def get(self, timeout_s: float, max_frames: int) -> list[can.Message]:
        """Up to ``max_frames`` queued frames; waits at most ``timeout_s`` for the first one
        (returns early, maybe empty, when an error is reported or the tap is closed)."""
        if self._channel.pull:
            self._channel.pump(timeout_s)
        with self._cond:
            if not self._queue and self._pending_error is None and not self.closed:
                self._cond.wait(timeout_s)
            out: list[can.Message] = []
            while self._queue and len(out) < max_frames:
                out.append(self._queue.popleft())
            return out

    # -- from the channel ----------------------------------------------------------------
    def _deliver(self, msg: can.Message) -> None:
        if self._on_frame is not None:
            self._on_frame(msg)
            return
        with self._cond:
            if len(self._queue) >= self.max_frames:
                if not self.dropped:
                    log.warning(
                        "CAN %s: %s queue full (%d frames): dropping frames",
                        self.channel,
                        self.name,
                        self.max_frames,
                    )
                self.dropped += 1
                return
            self._queue.append(msg)
            self._cond.notify()

    def _error(self, exc: BaseException) -> None:
        with self._cond:
            self.errors += 1
            self._pending_error = exc
            self._cond.notify_all()
        if self._on_error is not None:
            self._on_error(exc)


class _GuardedBus:
    """What the Notifier reads: the bus, with receive errors turned into reports to the
    channel (a SocketCAN error raised in the loop's reader callback would otherwise reach the
    loop's exception handler, and one in a Notifier thread would end that thread)."""

    def __init__(self, channel: _Channel, bus: can.BusABC, generation: int) -> None:
        self._channel, self._bus, self._generation = channel, bus, generation
        self.channel_info = bus.channel_info

    def fileno(self) -> int:
        return self._bus.fileno()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        try:
            return self._bus.recv(timeout)
        except (
            can.CanError,
            OSError,
            ValueError,
            AttributeError,
        ) as exc:  # AttributeError: shut down under it
            self._channel.report_error(self._generation, exc)
            if self._channel.reads_in_thread:
                time.sleep(ERROR_PAUSE_S)  # no busy loop until the bus is reopened or stopped
            return None


class _Channel:
    """One (interface, channel): its bus, its taps, its Notifier."""

    def __init__(
        self, hub: CanHub, interface: str, channel: str, bitrate: int, bus_kwargs: Mapping[str, Any]
    ) -> None:
        self.hub, self.interface, self.channel, self.bitrate = hub, interface, channel, bitrate
        self.bus_kwargs = dict(bus_kwargs)
        self.taps: list[CanTap] = []
        self.bus: can.BusABC | None = None
        self.failed: BaseException | None = None
        self.generation = 0
        self.hw_filters: tuple[CanFilter, ...] | None = None
        self.notifier: can.Notifier | None = None
        self.reads_in_thread = False
        self.lock = threading.RLock()

    @property
    def pull(self) -> bool:
        return self.hub.loop is None

    # -- filters -------------------------------------------------------------------------
    def _union(self) -> tuple[CanFilter, ...] | None:
        if len(self.taps) == 1:
            return self.taps[0].filters
        if not self.taps or any(t.filters is None for t in self.taps):
            return None
        return tuple(f for t in self.taps for f in t.filters or ())

    def _refilter(self) -> None:
        union = self._union()
        if union == self.hw_filters:
            self.hw_filters = union  # the same filters: the sole tap's own tuple
            return
        self.hw_filters = union
        if self.bus is not None:
            self.bus.set_filters(cast(Any, [dict(f) for f in union]) if union else None)

    # -- lifecycle -----------------------------------------------------------------------
    def attach(self, tap: CanTap) -> None:
        with self.lock:
            self.taps.append(tap)
            self._refilter()

    def detach(self, tap: CanTap) -> None:
        with self.lock:
            if tap in self.taps:
                self.taps.remove(tap)
            if not self.taps:
                self._shutdown()
                self.hub._forget(self)
            else:
                self._refilter()

    def open(self) -> None:
        with self.lock:
            if self.bus is not None and self.failed is None:
                return
            self._shutdown()
            self.hw_filters = self._union()
            filters = [dict(f) for f in self.hw_filters] if self.hw_filters else None
            bus = can.Bus(
                interface=self.interface,
                channel=self.channel,
                bitrate=self.bitrate,
                can_filters=filters,
                **self.bus_kwargs,
            )
            if self.interface == "socketcan":
                enlarge_rcvbuf(bus)
            self.bus, self.failed = bus, None
            self.generation += 1
            if not self.pull:
                self.hub._on_loop(self._start_notifier, self.generation)

    def reopen(self, tap: CanTap) -> bool:
        with self.lock:
            if self.bus is not None and self.failed is None and self.taps != [tap]:
                return True  # healthy and shared: kept for the others
            self._shutdown()
        try:
            self.open()
        except can.CanInterfaceNotImplementedError:
            raise  # a configuration error, not a transient failure
        except (can.CanError, OSError, ValueError) as exc:
            log.warning("cannot open CAN %s/%s: %s", self.interface, self.channel, exc)
            return False
        return True

    def _shutdown(self) -> None:
        notifier, self.notifier = self.notifier, None
        if notifier is not None:
            self.hub._on_loop(notifier.stop, 0.0)  # a thread ends at its next recv timeout
        bus, self.bus = self.bus, None
        self.generation += 1  # frames and errors of the old bus are dropped from here
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError) as exc:  # pragma: no cover
                log.debug("CAN %s shutdown: %s", self.channel, exc)

    # -- reading -------------------------------------------------------------------------
    def _start_notifier(self, generation: int) -> None:
        with self.lock:
            bus = self.bus
            if bus is None or generation != self.generation or self.notifier is not None:
                return
            try:
                bus.fileno()
                self.reads_in_thread = False
            except NotImplementedError:
                self.reads_in_thread = True
            guarded = cast(can.BusABC, _GuardedBus(self, bus, generation))
            self.notifier = can.Notifier(
                guarded,
                [lambda msg: self.dispatch(generation, msg)],
                timeout=NOTIFIER_TIMEOUT_S,
                loop=cast(Any, self.hub.loop),
            )

    def dispatch(self, generation: int, msg: can.Message) -> None:
        if generation != self.generation or msg.is_error_frame:
            return
        hw = self.hw_filters
        for tap in list(self.taps):
            if tap.filters is None or tap.filters is hw or matches(tap.filters, msg):
                tap._deliver(msg)

    def pump(self, timeout_s: float) -> None:
        """Without a loop: what the bus holds (waiting up to ``timeout_s`` for the first frame)
        to every tap."""
        with self.lock:
            bus, gen = self.bus, self.generation
            if bus is None or self.failed is not None:
                return
            guarded = _GuardedBus(self, bus, gen)
            msg = guarded.recv(timeout_s)
            n = 0
            while msg is not None:
                self.dispatch(gen, msg)
                n += 1
                if n >= MAX_PUMP_FRAMES or self.bus is not bus:
                    break
                msg = guarded.recv(0.0)

    def report_error(self, generation: int, exc: BaseException) -> None:
        if self.pull:
            self._on_error(generation, exc)
        else:
            self.hub._on_loop(self._on_error, generation, exc)

    def _on_error(self, generation: int, exc: BaseException) -> None:
        with self.lock:
            if generation != self.generation or self.failed is not None:
                return
            if not is_link_down(exc):
                # a failed bus: no more reads (a dead socket is readable for ever) until reopened
                self.failed = exc
                notifier, self.notifier = self.notifier, None
                if notifier is not None:
                    notifier.stop(0.0)
            taps = list(self.taps)
        for tap in taps:
            tap._error(exc)


class CanHub:
    """The CAN channels of one daemon (or one command), one bus each. ``loop``: the event loop
    whose thread reads the buses through python-can's Notifier (None: no Notifier, the taps
    read on demand; see the module docstring). Made on the loop's thread."""

    def __init__(self, loop: EventLoop | None = None) -> None:
        self.loop = loop
        self._loop_thread = threading.get_ident()
        self._channels: dict[tuple[str, str], _Channel] = {}
        self._lock = threading.Lock()

    def attach(
        self,
        interface: str,
        channel: str,
        bitrate: int,
        *,
        name: str,
        filters: Sequence[CanFilter] | None = None,
        on_frame: Callable[[can.Message], None] | None = None,
        on_error: Callable[[BaseException], None] | None = None,
        max_frames: int = DEFAULT_MAX_FRAMES,
        bus_kwargs: Mapping[str, Any] | None = None,
    ) -> CanTap:
        """A tap on ``interface:channel`` for the user ``name`` (the bus is opened by
        :meth:`CanTap.open`). The first user's ``bitrate`` and ``bus_kwargs`` open the bus; a
        later user asking for another bitrate is told in the log (one physical bus has one)."""
        with self._lock:
            ch = self._channels.get((interface, channel))
            if ch is None:
                ch = self._channels[(interface, channel)] = _Channel(
                    self, interface, channel, bitrate, bus_kwargs or {}
                )
            elif bitrate != ch.bitrate:
                log.warning(
                    "CAN %s:%s: %s asks for %d bit/s, the bus is opened at %d bit/s",
                    interface,
                    channel,
                    name,
                    bitrate,
                    ch.bitrate,
                )
        tap = CanTap(ch, name, filters, on_frame, on_error, max_frames)
        ch.attach(tap)
        return tap

    def channels(self) -> dict[str, list[str]]:
        """``interface:channel`` -> the names of its users."""
        with self._lock:
            chans = list(self._channels.values())
        return {f"{c.interface}:{c.channel}": [t.name for t in c.taps] for c in chans}

    def close(self) -> None:
        """Close every tap left (and so every bus)."""
        with self._lock:
            chans = list(self._channels.values())
        for ch in chans:
            for tap in list(ch.taps):
                tap.close()

    def _forget(self, ch: _Channel) -> None:
        with self._lock:
            if self._channels.get((ch.interface, ch.channel)) is ch:
                del self._channels[(ch.interface, ch.channel)]

    def _on_loop(self, fn: Callable[..., Any], *args: Any) -> None:
        """``fn(*args)`` on the loop's thread: now when called there (or when the loop is gone),
        else at the loop's next turn."""
        loop = self.loop
        if loop is None or threading.get_ident() == self._loop_thread or loop.is_closed():
            fn(*args)
            return
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # closed in between
            fn(*args)


__all__ = [
    "CAN_RCVBUF_BYTES",
    "CanFilter",
    "CanHub",
    "CanTap",
    "EventLoop",
    "enlarge_rcvbuf",
    "is_link_down",
    "matches",
]
