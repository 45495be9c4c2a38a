"""The daemon harness of the end-to-end tests and the daemon benchmarks: a pty the daemon
opens as its serial port (:class:`PtyLink`, with unplug/replug), a listener decoding PGN 127250
with the independent ``nmea2000`` package (:class:`HeadingListener`), the real
:class:`~gyroservice.daemon.service.GyroService` on its own event loop (:class:`DaemonThread`),
a daemon config for simulations (:func:`write_config`) and a simulated stream sent into a pty
(:func:`emit_quietly`). Angles in deg unless the name says rad; times in s.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
import threading
import time
import tty
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gyroservice.config import Config
    from gyroservice.samples import ImuBlock


class PtyLink:
    """A pty whose slave the daemon opens through a *stable symlink* ``path``.

    ``replug()`` simulates unplug/replug: the master (and our slave fd) are closed
    - the daemon's reads fail with EIO - and a new pty is created; since a new pty
    has a new /dev/pts/N name, the symlink is re-pointed atomically to it.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self.master = self.slave = -1
        self._lock = threading.Lock()
        self._open()

    def _open(self) -> None:
        m, s = os.openpty()
        tty.setraw(s)  # no echo / no CR-LF mangling before the daemon configures it
        self.master, self.slave = m, s
        tmp = f"{self.path}.{os.getpid()}.tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(s), tmp)
        os.replace(tmp, self.path)

    def write(self, data: bytes) -> int:
        mv = memoryview(data)
        while mv:
            n = os.write(self.master, mv)
            mv = mv[n:]
        return len(data)

    def unplug(self) -> None:
        for fd in (self.master, self.slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = -1
        if os.path.lexists(self.path):
            os.unlink(self.path)

    def replug(self) -> None:
        self.unplug()
        self._open()

    def close(self) -> None:
        self.unplug()


class PortAdapter:
    """Duck-typed pyserial port for :func:`gyroservice.sim.stream.emit` writing into a :class:`PtyLink`."""

    def __init__(self, link: PtyLink) -> None:
        self.link = link

    def write(self, data: bytes) -> int:
        return self.link.write(data)


def decode_heading(msg: Any, decoder: Any) -> tuple[bool, float | None]:
    """``(True, heading_rad or None)`` for a decodable PGN 127250 frame (None: "not
    available"), ``(False, None)`` for anything else; ``decoder`` is an ``nmea2000``
    ``NMEA2000Decoder`` (independent of our encoder)."""
    from gyroservice.wire import candump

    pgn = (msg.arbitration_id >> 8) & 0x3FFFF
    if (pgn >> 8) & 0xFF < 240:
        pgn &= 0x3FF00
    if pgn != 127250:
        return False, None
    try:
        dec = decoder.decode(candump.format_line(msg, "can0", time.time()))
    except Exception:
        return False, None
    if dec is None:
        return False, None
    return True, {f.id: f.value for f in dec.fields}.get("heading")


class HeadingListener:
    """Receives on a python-can virtual channel, decodes 127250 with ``nmea2000``."""

    def __init__(self, channel: str, interface: str = "virtual", keep: int = 10000) -> None:
        import can
        from nmea2000.decoder import NMEA2000Decoder  # type: ignore[import-untyped]

        self.bus = can.Bus(interface=interface, channel=channel, bitrate=250000)
        self.decoder = NMEA2000Decoder()
        self.headings: collections.deque[tuple[float, float | None]] = collections.deque(
            maxlen=keep
        )  # (wall_s, heading_rad|None)
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="n2k-listener", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except Exception:
                return
            if msg is None:
                continue
            self.frames += 1
            is_heading, heading = decode_heading(msg, self.decoder)
            if is_heading:
                self.headings.append((time.monotonic(), heading))

    def valid(self) -> list[float]:
        return [h for _, h in list(self.headings) if h is not None]

    def wait_heading(self, timeout_s: float, after_s: float = 0.0) -> float | None:
        """Latest valid heading received after monotonic time ``after_s``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            hs = [h for t, h in list(self.headings) if h is not None and t >= after_s]
            if hs:
                return hs[-1]
            time.sleep(0.02)
        return None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.bus.shutdown()


class DaemonThread:
    """Runs a GyroService on its own event loop in a background thread."""

    def __init__(self, cfg: Config, **kwargs: Any) -> None:
        from gyroservice.daemon.service import GyroService

        kwargs.setdefault("install_signals", False)
        self.service = GyroService(cfg, **kwargs)
        self.exit_code: int | None = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="gyroservice", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.exit_code = asyncio.run(self.service.run())
        except BaseException as exc:  # surfaced by stop()
            self.error = exc

    def stop(self, timeout_s: float = 3.0) -> int | None:
        self.service.request_stop()
        self._thread.join(timeout_s)
        if self.error is not None:
            raise self.error
        return self.exit_code

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()


def write_config(
    directory: str | os.PathLike[str],
    *,
    driver: str,
    url: str,
    rate_hz: float,
    channel: str,
    duration_s: float,
    sensor: str = "fog100",
    socket_path: str | None = None,
    transport: str = "serial",
    extra: str = "",
    level: str = "INFO",
    n2k_enabled: bool = True,
    reconnect_initial_s: float = 0.05,
    reconnect_max_s: float = 0.5,
    n2k_log: str | None = None,
) -> Path:
    """A daemon config for simulations / tests; returns its path. ``n2k_log``: a candump
    file receiving every NMEA 2000 frame sent (``output.nmea2000.log``)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    sock = socket_path or str(d / "status.sock")
    text = f"""
[site]
latitude_deg = 45.0
longitude_deg = 7.0
height_m = 100.0

[input]
driver = "{driver}"
transport = "{transport}"
url = "{url}"
rate_hz = {rate_hz}
sensor = "{sensor}"
reconnect_initial_s = {reconnect_initial_s}
reconnect_max_s = {reconnect_max_s}

[alignment]
method = "differential"
duration_s = {duration_s}
tf_s = 0.05

[output.nmea2000]
enabled = {"true" if n2k_enabled else "false"}
interface = "virtual"
channel = "{channel}"
bitrate = 250000
{f'log = "{n2k_log}"' if n2k_log else ""}

[status]
socket = "{sock}"

[logging]
level = "{level}"
format = "text"
{extra}
"""
    p = d / "gyroservice.toml"
    p.write_text(text)
    return p


def capture_config(directory: str | os.PathLike[str], extra: str, *, n2k_enabled: bool = False) -> Path:
    """A config replaying the KVH 1750 capture ``directory/cap.bin`` (200 Hz, 8 s windows) with
    ``extra`` (the output tables under test); NMEA 2000 off unless ``n2k_enabled``."""
    return write_config(
        directory,
        driver="kvh1750",
        url=str(Path(directory) / "cap.bin"),
        transport="file",
        rate_hz=200.0,
        channel="can0",
        duration_s=8.0,
        n2k_enabled=n2k_enabled,
        extra=extra,
    )


def angle_diff_deg(a_deg: float, b_deg: float) -> float:
    """a - b wrapped to [-180, 180)."""
    return (a_deg - b_deg + 180.0) % 360.0 - 180.0


def emit_quietly(
    emit: Callable[..., object],
    blocks: Iterable[ImuBlock],
    rate_hz: float,
    link: PtyLink,
    speed: float,
    stop: threading.Event,
    driver: str = "fog100",
) -> None:
    """``gyroservice.sim.stream.emit`` of ``blocks`` as ``driver`` frames at ``rate_hz`` (Hz),
    ``speed`` times real time, into ``link`` until ``stop``; the OSError of a pty closed at the
    end of a test ends it quietly."""
    try:
        emit(blocks, driver, rate_hz, port=PortAdapter(link), speed=speed, stop=stop)
    except OSError:
        pass  # pty closed at the end
