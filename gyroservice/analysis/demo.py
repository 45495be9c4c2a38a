"""End-to-end demo without hardware (``python -m gyroservice.analysis.demo``, ``make demo``).

A simulated GEM FOG100 (fog100 driver frames) at a known attitude at 45 N writes
into a pseudo-terminal; the real :class:`~gyroservice.daemon.service.GyroService`
opens the pty's slave side through ``serial_for_url`` exactly as it would open
``/dev/ttyUSB0``, aligns, and publishes NMEA 2000 on python-can's in-process
``virtual`` interface; a listener on the same virtual channel decodes PGN 127250
with the independent ``nmea2000`` package and the demo prints the decoded heading,
the true heading and the difference. The simulated data is sent ~20x faster than
real time, so a 40 s alignment takes about 2 s of wall time.

The harness classes here (:class:`PtyLink`, :class:`HeadingListener`,
:class:`DaemonThread`) are reused by the end-to-end tests.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import logging
import os
import sys
import tempfile
import threading
import time
import tty
import uuid
from pathlib import Path

import numpy as np


# ---------------------------------------------------------------- harness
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
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1
        if os.path.lexists(self.path):
            os.unlink(self.path)

    def replug(self) -> None:
        self.unplug()
        self._open()

    def close(self) -> None:
        self.unplug()


class _PortAdapter:
    """Duck-typed pyserial port for :func:`gyroservice.sim.stream.emit`."""

    def __init__(self, link: PtyLink) -> None:
        self.link = link

    def write(self, data: bytes) -> int:
        return self.link.write(data)


def decode_heading(msg, decoder) -> tuple[bool, float | None]:
    """``(True, heading_rad or None)`` for a decodable PGN 127250 frame (None: "not
    available"), ``(False, None)`` for anything else; ``decoder`` is an ``nmea2000``
    ``NMEA2000Decoder`` (independent of our encoder)."""
    from ..wire import candump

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
        from nmea2000.decoder import NMEA2000Decoder

        self.bus = can.Bus(interface=interface, channel=channel, bitrate=250000)
        self.decoder = NMEA2000Decoder()
        self.headings: collections.deque = collections.deque(maxlen=keep)  # (wall_s, heading_rad|None)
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

    def __init__(self, cfg, **kwargs) -> None:
        from ..daemon.service import GyroService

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


def write_config(directory: str | os.PathLike, *, driver: str, url: str, rate_hz: float, channel: str,
                 duration_s: float, sensor: str = "fog100", socket_path: str | None = None,
                 transport: str = "serial", extra: str = "", level: str = "INFO",
                 n2k_enabled: bool = True, reconnect_initial_s: float = 0.05,
                 reconnect_max_s: float = 0.5, n2k_log: str | None = None) -> Path:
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


def angle_diff_deg(a_deg: float, b_deg: float) -> float:
    """a - b wrapped to [-180, 180)."""
    return (a_deg - b_deg + 180.0) % 360.0 - 180.0


# ---------------------------------------------------------------- demo
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gyroservice.analysis.demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--heading", type=float, default=57.3, help="true heading, deg (default 57.3)")
    ap.add_argument("--roll", type=float, default=1.5)
    ap.add_argument("--pitch", type=float, default=-0.8)
    ap.add_argument("--duration", type=float, default=40.0, help="alignment window, s of data (default 40)")
    ap.add_argument("--speed", type=float, default=20.0, help="times real time (default 20)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--timeout", type=float, default=45.0, help="give up after this many wall seconds")
    args = ap.parse_args(argv)
    from .._extras import ANALYSIS_INSTALL, missing

    if missing("nmea2000"):  # the independent decoder the demo checks the bus with
        print(f"demo: needs nmea2000 (the independent NMEA 2000 decoder), from the analysis extra: "
              f"{ANALYSIS_INSTALL} (make demo installs it)", file=sys.stderr)
        return 2

    from ..config import load_config
    from ..earth import Site
    from ..sim import ImuErrors, Pose, simulate_static
    from ..sim.stream import emit

    logging.basicConfig(level=logging.WARNING, format="  daemon: %(levelname)s %(message)s")
    rate = 100.0
    tmp = tempfile.mkdtemp(prefix="gsdemo-", dir="/tmp")
    link = PtyLink(os.path.join(tmp, "ttyFOG"))
    channel = f"gyroservice-demo-{uuid.uuid4().hex[:8]}"
    cfg_path = write_config(tmp, driver="fog100", url=link.path, rate_hz=rate, channel=channel,
                            duration_s=args.duration, sensor="fog100", level="WARNING")
    cfg = load_config(cfg_path)
    site = Site.from_deg(45.0, 7.0, 100.0)
    pose = Pose(site, *np.radians([args.roll, args.pitch, args.heading]))
    rng = np.random.default_rng(args.seed)
    errors = ImuErrors.from_profile(cfg.sensor_profile, rng)  # biases drawn from the FOG100 profile
    print(f"demo: simulated FOG100 at 45.0 N, roll {args.roll} pitch {args.pitch} heading {args.heading} deg")
    print(f"demo: serial pty {link.path} -> {os.readlink(link.path)}, NMEA 2000 on virtual:{channel}")
    print(f"demo: alignment window {args.duration:g} s of data, sent at {args.speed:g}x real time")

    listener = HeadingListener(channel)
    daemon = DaemonThread(cfg)
    stop = threading.Event()
    blocks = simulate_static(pose, errors, rate, 10 * 3600.0, seed=args.seed, block_s=0.5)
    sender = threading.Thread(
        target=lambda: _safe_emit(emit, blocks, rate, link, args.speed, stop), name="sim", daemon=True)
    sender.start()
    t0 = time.monotonic()
    heading = None
    last = -1
    try:
        while time.monotonic() - t0 < args.timeout:
            st = daemon.service.status_dict()
            pct = int(st["progress"])
            if pct // 10 != last // 10:
                r = st["input_rate_hz"]
                print(f"demo: [{time.monotonic() - t0:5.1f} s] state {st['state']:<18} progress {pct:3d} %  "
                      f"samples {st['samples']}  input " + ("-" if r is None else f"{r:.0f}") + " samples/s")
                last = pct
            hs = listener.valid()
            if hs:
                heading = hs[-1]
                break
            time.sleep(0.1)
    finally:
        stop.set()
        sender.join(2.0)
        code = daemon.stop()
        listener.close()
        link.close()
    if heading is None:
        print("demo: FAILED: no valid heading decoded from NMEA 2000 within the timeout", file=sys.stderr)
        return 1
    st = daemon.service.status_dict()
    dec_deg = float(np.degrees(heading))
    diff = angle_diff_deg(dec_deg, args.heading)
    print(f"demo: decoded PGN 127250 heading (independent nmea2000 decoder): {dec_deg:.3f} deg")
    print(f"demo: true heading:                                              {args.heading:.3f} deg")
    print(f"demo: difference:                                                {diff:+.3f} deg "
          f"(daemon's 1-sigma {st['heading_sigma_deg']:.3f} deg)")
    print(f"demo: done in {time.monotonic() - t0:.1f} s wall time, daemon exit code {code}")
    return 0 if code == 0 else 1


def _safe_emit(emit, blocks, rate, link, speed, stop) -> None:
    try:
        emit(blocks, "fog100", rate, port=_PortAdapter(link), speed=speed, stop=stop)
    except OSError:
        pass  # pty closed at the end


if __name__ == "__main__":
    sys.exit(main())
