"""Input transports of the daemon: serial (any pyserial URL), CAN (python-can), file.

Each transport's ``read()`` blocks for at most ~``READ_TIMEOUT_S`` (serial:
``SERIAL_READ_TIMEOUT_S``; it runs in an executor thread) and returns bytes (serial, file) or a list of
``can.Message``
(CAN); an empty result means "nothing yet". A serial port with a file descriptor (a tty, a
pty) is read on the event loop instead, with the same contract (:mod:`.transports_loop`). Failures raise
:class:`InputLost` (the daemon reconnects with
backoff); a file at its end raises :class:`EndOfInput`.
When the raw recorder is enabled every chunk read is also handed to it.
"""

from __future__ import annotations

import fcntl
import logging
import os
import termios
from typing import Any, BinaryIO, Literal

from ..canbus import CanHub, CanTap, is_link_down
from ..errors import GyroserviceError

log = logging.getLogger("gyroservice.daemon.input")

READ_TIMEOUT_S = 0.05  # serial / CAN blocking read timeout in the reader thread
# sized serial reads (see SerialInput.read): a read returns when the bytes completing the
# next stationarity window are in, else after this long with all that arrived meanwhile.
# One NMEA 2000 fix period: 10 wake-ups/s whatever the IMU rate.
SERIAL_READ_TIMEOUT_S = 0.1
FILE_CHUNK = 64 * 1024


class InputLost(GyroserviceError):
    """The input device vanished (serial exception, file missing, CAN error)."""


class EndOfInput(GyroserviceError):
    """A file transport reached its end."""


SERIAL_CHUNK = 64 * 1024
CAN_BATCH = 512
#: frames the CAN input's queue holds at most (the hub reads the socket eagerly; its kernel
#: receive buffer, enlarged to CAN_RCVBUF_BYTES, absorbs the stalls of the event loop)
CAN_QUEUE_FRAMES = 16384


class SerialInput:
    def __init__(self, url: str, baudrate: int, recorder: Any = None) -> None:
        import serial

        self.url = url
        self._serial = serial
        try:
            # exclusive=True: pyserial flock()s the device fd (POSIX ports, also under spy://);
            # URL handlers without a device (socket://, rfc2217://, loop://) ignore it
            self.port = serial.serial_for_url(
                url, baudrate=baudrate, timeout=SERIAL_READ_TIMEOUT_S, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise InputLost(f"cannot open {url}: {exc}") from None
        _tty_exclusive(self.port, True)
        self.recorder = recorder
        #: what pyserial raises for a port that failed (read by the loop's reader too)
        self.serial_errors: tuple[type[BaseException], ...] = (serial.SerialException,)

    def fileno(self) -> int | None:
        """The port's file descriptor when it is device-backed (a tty, a pty), for a reader
        that waits on the event loop (:mod:`.transports_loop`); None for URL handlers without
        one (socket://, rfc2217://, loop://) and once closed."""
        fd = getattr(self.port, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def record(self, data: bytes) -> None:
        """Bytes read from the port, to the raw recorder when it is on."""
        if self.recorder is not None:
            self.recorder.write(data)

    def describe(self) -> str:
        return f"serial {self.url}"

    #: ``read(want)`` accepts a byte count (see :meth:`read`)
    sized_reads = True

    def read(self, want: int | None = None) -> bytes:
        """Bytes from the port. With ``want`` (the daemon passes the bytes that complete
        the next stationarity window): block until that many bytes have arrived or
        ``SERIAL_READ_TIMEOUT_S`` has passed, so a read returns at once when the frame that
        completes a window is in and otherwise carries everything that arrived in the
        timeout (large chunks, few wake-ups). Without ``want``: whatever is there now,
        or wait for the first byte."""
        port = self.port
        if port is None:
            raise InputLost("port closed")
        try:
            if want is not None:
                data = port.read(min(max(int(want), 1), SERIAL_CHUNK))
            else:
                n = port.in_waiting
                data = port.read(min(max(n, 1), SERIAL_CHUNK))
                if data and len(data) < SERIAL_CHUNK:
                    more = port.in_waiting
                    if more:
                        data += port.read(min(more, SERIAL_CHUNK))
        except (self._serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # TypeError/AttributeError: pyserial internals after a concurrent close
            raise InputLost(f"{self.url}: {exc}") from None
        if data:
            self.record(data)
        return data

    def close(self) -> None:
        port, self.port = self.port, None
        if port is not None:
            _tty_exclusive(port, False)
            try:
                port.close()
            except Exception:  # pragma: no cover
                pass
        if self.recorder is not None:
            self.recorder.close()


def _tty_exclusive(port: Any, on: bool) -> None:
    """TIOCEXCL / TIOCNXCL on a port that is a tty: while set, every further open() of the
    device fails with EBUSY (except for CAP_SYS_ADMIN). pyserial's ``exclusive`` is only an
    advisory flock, which a program that does not flock (minicom, cat, a second reader)
    ignores; TIOCEXCL keeps those from stealing part of the stream too."""
    fd = getattr(port, "fd", None)
    if not isinstance(fd, int) or fd < 0:
        return  # not a device-backed port (socket://, loop://, ...)
    try:
        if os.isatty(fd):
            fcntl.ioctl(fd, termios.TIOCEXCL if on else termios.TIOCNXCL)
    except OSError as exc:  # pragma: no cover - a tty that refuses: the flock still holds
        log.debug("TIOC%sEXCL on %s: %s", "" if on else "N", getattr(port, "port", "?"), exc)


class FileInput:
    """A raw capture read as fast as it goes."""

    def __init__(self, path: str, recorder: Any = None) -> None:
        self.path = path
        try:
            self.f: BinaryIO | None = open(path, "rb")
        except OSError as exc:
            raise InputLost(f"cannot open {path}: {exc.strerror or exc}") from None

    def describe(self) -> str:
        return f"file {self.path}"

    def read(self) -> bytes:
        if self.f is None:
            raise InputLost("file closed")
        try:
            data = self.f.read(FILE_CHUNK)
        except OSError as exc:
            raise InputLost(f"{self.path}: {exc}") from None
        if not data:
            raise EndOfInput(self.path)
        return data

    def close(self) -> None:
        f, self.f = self.f, None
        if f is not None:
            f.close()


class CanInput:
    """The IMU's CAN bus: a tap of the daemon's :class:`~gyroservice.canbus.CanHub` (one bus per
    channel, shared with the NMEA 2000 output and aiding when they are on the same channel).
    ``can_filters`` (the driver's :meth:`CanDriver.can_filters`) are set on the bus when the
    input is alone on its channel (SocketCAN: the kernel drops other traffic before it reaches
    the receive buffer), and applied by the hub in software when the bus is shared.
    ``canbus``: the daemon's hub (None: a bus of its own)."""

    def __init__(
        self,
        interface: str,
        channel: str,
        bitrate: int,
        recorder: Any = None,
        can_filters: list[dict[str, Any]] | None = None,
        canbus: CanHub | None = None,
    ) -> None:
        import can

        self._can = can
        self.interface, self.channel = interface, channel
        hub = canbus if canbus is not None else CanHub()
        self._tap: CanTap | None = hub.attach(
            interface, channel, bitrate, name="IMU input", filters=can_filters, max_frames=CAN_QUEUE_FRAMES
        )
        try:
            self._tap.open()  # opens the bus, or reopens it when it failed
        except (can.CanError, OSError, ValueError) as exc:
            self._tap.close()
            self._tap = None
            raise InputLost(f"cannot open CAN {interface}:{channel}: {exc}") from None
        self.recorder = recorder
        self._link_down = False

    @property
    def bus(self) -> Any:
        """The (shared) bus; None once closed."""
        return None if self._tap is None else self._tap.bus

    @property
    def dropped(self) -> int:
        """Frames lost to a full queue."""
        return 0 if self._tap is None else self._tap.dropped

    def describe(self) -> str:
        return f"CAN {self.interface}:{self.channel}"

    def read(self) -> list[Any]:
        tap = self._tap
        if tap is None or tap.bus is None:
            raise InputLost("bus closed")
        out = [m for m in tap.get(READ_TIMEOUT_S, CAN_BATCH) if not m.is_error_frame]
        exc = tap.take_error()
        if tap.failed is not None:
            raise InputLost(f"CAN {self.interface}:{self.channel}: {tap.failed}")
        if exc is not None and is_link_down(exc):
            # Link down (`ip link set can0 down`), or the one-shot ENETDOWN a socket still
            # holds after the link came back up: transient. The bound socket works again
            # after the up without a reopen, and closing/reopening it would lose the frames
            # that arrive meanwhile (tests/vcan). Keep the socket and keep reading; reads
            # just time out while the link is down. (An interface that goes away gives
            # ENODEV: the bus failed, InputLost, reopen.)
            if not self._link_down:
                log.warning(
                    "CAN %s:%s: %s; keeping the socket, waiting for the link",
                    self.interface,
                    self.channel,
                    exc,
                )
            self._link_down = True
        if out and self._link_down:
            self._link_down = False
            log.info("CAN %s:%s: frames again after the link was down", self.interface, self.channel)
        if out and self.recorder is not None:
            self.recorder.write_can(out)
        return out

    def close(self) -> None:
        tap, self._tap = self._tap, None
        if tap is not None:
            tap.close()
        if self.recorder is not None:
            self.recorder.close()


def _recorder(cfg: Any, kind: Literal["stream", "can"], channel: str = "can0") -> Any:
    try:
        from .recorder import recorder_from_config
    except ImportError:  # pragma: no cover
        return None
    try:
        return recorder_from_config(cfg, kind, channel=channel)
    except (OSError, ValueError) as exc:  # an unusable directory must not stop the input (a bug does)
        log.warning("recorder disabled: %s", exc)
        return None


def open_input(
    cfg: Any, can_filters: list[dict[str, Any]] | None = None, canbus: CanHub | None = None
) -> SerialInput | FileInput | CanInput:
    """Open the configured input; raises InputLost when it is not there (yet).
    ``can_filters``: for a CAN input, the IDs the driver reads (None: everything);
    ``canbus``: the daemon's CAN channels (a CAN input shares its channel's bus)."""
    inp = cfg.input
    if inp.transport == "serial":
        serial_in = SerialInput(inp.url, inp.baudrate)
        serial_in.recorder = _recorder(cfg, "stream")
        return serial_in
    if inp.transport == "file":
        if not os.path.exists(inp.url):
            raise InputLost(f"no such file: {inp.url}")
        return FileInput(inp.url)
    if inp.transport == "can":
        c = inp.can
        t = CanInput(c.interface, c.channel, c.bitrate, can_filters=can_filters, canbus=canbus)
        t.recorder = _recorder(cfg, "can", channel=c.channel)
        return t
    raise InputLost(f"unknown transport {inp.transport!r}")
