"""End-to-end demo without hardware (``python -m gyroservice.analysis.demo``, ``make demo``).

A simulated GEM FOG100 (fog100 driver frames) at a known attitude at 45 N writes
into a pseudo-terminal; the real :class:`~gyroservice.daemon.service.GyroService`
opens the pty's slave side through ``serial_for_url`` exactly as it would open
``/dev/ttyUSB0``, aligns, and publishes NMEA 2000 on python-can's in-process
``virtual`` interface; a listener on the same virtual channel decodes PGN 127250
with the independent ``nmea2000`` package and the demo prints the decoded heading,
the true heading and the difference. The simulated data is sent ~20x faster than
real time, so a 40 s alignment takes about 2 s of wall time.

The tests' daemon harness (a replugging pty, listeners, a config writer with every option)
is ``tests/helpers/harness.py``; this module keeps only what the demo runs.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import sys
import tempfile
import threading
import time
import tty
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..config import Config
    from ..samples import ImuBlock


# ---------------------------------------------------------------- the demo's plumbing
class _Pty:
    """A pty whose slave the daemon opens as its serial port through the symlink ``path``."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.master, slave = os.openpty()
        tty.setraw(slave)  # no echo / no CR-LF mangling before the daemon configures it
        self._slave = slave
        os.symlink(os.ttyname(slave), path)

    def write(self, data: bytes) -> int:
        """Duck-typed pyserial ``write`` for :func:`gyroservice.sim.stream.emit`."""
        mv = memoryview(data)
        while mv:
            mv = mv[os.write(self.master, mv) :]
        return len(data)

    def close(self) -> None:
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        if os.path.lexists(self.path):
            os.unlink(self.path)


def _decode_heading(msg: Any, decoder: Any) -> tuple[bool, float | None]:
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


class _HeadingListener:
    """Receives on a python-can virtual channel and keeps the last valid 127250 heading (rad),
    decoded with ``nmea2000``."""

    def __init__(self, channel: str) -> None:
        import can
        from nmea2000.decoder import NMEA2000Decoder  # type: ignore[import-untyped]

        self.bus = can.Bus(interface="virtual", channel=channel, bitrate=250000)
        self.decoder = NMEA2000Decoder()
        self.heading_rad: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="n2k-listener", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except Exception:
                return
            if msg is not None:
                is_heading, heading = _decode_heading(msg, self.decoder)
                if is_heading and heading is not None:
                    self.heading_rad = heading

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.bus.shutdown()


class _DaemonThread:
    """A GyroService on its own event loop in a background thread."""

    def __init__(self, cfg: Config) -> None:
        from ..daemon.service import GyroService

        self.service = GyroService(cfg, install_signals=False)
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


def _write_config(directory: str, *, url: str, rate_hz: float, channel: str, duration_s: float) -> Path:
    """The demo's daemon config (fog100 over the pty ``url``, NMEA 2000 on python-can's
    ``virtual`` ``channel``, the status socket beside it); returns its path."""
    p = Path(directory) / "gyroservice.toml"
    p.write_text(f"""
[site]
latitude_deg = 45.0
longitude_deg = 7.0
height_m = 100.0

[input]
driver = "fog100"
url = "{url}"
rate_hz = {rate_hz}
sensor = "fog100"

[alignment]
method = "differential"
duration_s = {duration_s}
tf_s = 0.05

[output.nmea2000]
interface = "virtual"
channel = "{channel}"
bitrate = 250000

[status]
socket = "{Path(directory) / "status.sock"}"

[logging]
level = "WARNING"
format = "text"
""")
    return p


# ---------------------------------------------------------------- demo
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gyroservice.analysis.demo", description=__doc__.split("\n\n")[0]
    )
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
        print(
            f"demo: needs nmea2000 (the independent NMEA 2000 decoder), from the analysis extra: "
            f"{ANALYSIS_INSTALL} (make demo installs it)",
            file=sys.stderr,
        )
        return 2

    from ..config import load_config
    from ..earth import Site
    from ..sim.imu import ImuErrors, Pose, simulate_static
    from ..sim.stream import emit

    logging.basicConfig(level=logging.WARNING, format="  daemon: %(levelname)s %(message)s")
    rate = 100.0
    tmp = tempfile.mkdtemp(prefix="gsdemo-", dir="/tmp")
    link = _Pty(os.path.join(tmp, "ttyFOG"))
    channel = f"gyroservice-demo-{uuid.uuid4().hex[:8]}"
    cfg_path = _write_config(tmp, url=link.path, rate_hz=rate, channel=channel, duration_s=args.duration)
    cfg = load_config(cfg_path)
    site = Site.from_deg(45.0, 7.0, 100.0)
    pose = Pose(site, *np.radians([args.roll, args.pitch, args.heading]))
    rng = np.random.default_rng(args.seed)
    errors = ImuErrors.from_profile(cfg.sensor_profile, rng)  # biases drawn from the FOG100 profile
    print(f"demo: simulated FOG100 at 45.0 N, roll {args.roll} pitch {args.pitch} heading {args.heading} deg")
    print(f"demo: serial pty {link.path} -> {os.readlink(link.path)}, NMEA 2000 on virtual:{channel}")
    print(f"demo: alignment window {args.duration:g} s of data, sent at {args.speed:g}x real time")

    listener = _HeadingListener(channel)
    daemon = _DaemonThread(cfg)
    stop = threading.Event()
    blocks = simulate_static(pose, errors, rate, 10 * 3600.0, seed=args.seed, block_s=0.5)
    sender = threading.Thread(
        target=lambda: _safe_emit(emit, blocks, rate, link, args.speed, stop), name="sim", daemon=True
    )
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
                print(
                    f"demo: [{time.monotonic() - t0:5.1f} s] state {st['state']:<18} progress {pct:3d} %  "
                    f"samples {st['samples']}  input " + ("-" if r is None else f"{r:.0f}") + " samples/s"
                )
                last = pct
            heading = listener.heading_rad
            if heading is not None:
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
    diff = (dec_deg - args.heading + 180.0) % 360.0 - 180.0  # wrapped to [-180, 180)
    print(f"demo: decoded PGN 127250 heading (independent nmea2000 decoder): {dec_deg:.3f} deg")
    print(f"demo: true heading:                                              {args.heading:.3f} deg")
    print(
        f"demo: difference:                                                {diff:+.3f} deg "
        f"(daemon's 1-sigma {st['heading_sigma_deg']:.3f} deg)"
    )
    print(f"demo: done in {time.monotonic() - t0:.1f} s wall time, daemon exit code {code}")
    return 0 if code == 0 else 1


def _safe_emit(
    emit: Callable[..., object],
    blocks: Iterable[ImuBlock],
    rate: float,
    link: _Pty,
    speed: float,
    stop: threading.Event,
) -> None:
    with contextlib.suppress(OSError):  # pty closed at the end
        emit(blocks, "fog100", rate, port=link, speed=speed, stop=stop)


if __name__ == "__main__":
    sys.exit(main())
