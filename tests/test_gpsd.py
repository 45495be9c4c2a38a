"""gpsd reads the heading the daemon writes (R-INTEROP).

The daemon's NMEA 0183 output pty is forwarded here to a second pty whose slave a real
gpsd (Debian's package, started by the test: ``gpsd -N -n -b -S <port> /dev/pts/N``,
listening on 127.0.0.1 only) reads; the test watches gpsd's JSON on that TCP port. gpsd
turns HDT into an ``ATT`` report with ``heading`` (THS and ROT are not decoded by 3.22).

Which talkers gpsd's packet lexer accepts decides whether it reads the sentences at all:
``$HE`` (north-seeking gyro, the IEC 61162-1 talker for a gyrocompass) only from gpsd
3.23.1 on (gpsd commit 3b6984453, Sep 2021, "Add support for Robertson RGC12 Gyro
Compass"); 3.22 (Debian 12, Raspberry Pi OS bookworm) drops ``$HE...`` as noise but
reads ``$IN`` (integrated navigation), ``$GP``, ``$HC``. docs/guide/nmea2000.md has the table.
Without gpsd the test skips on a developer machine and fails when CI=true.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import socket
import subprocess
import time
import tty
from pathlib import Path

import pytest

from tests.helpers.daemon_cycle import HDT_RE, TRUE_DEG, DaemonCycle, missing_tool

GPSD = shutil.which("gpsd") or ("/usr/sbin/gpsd" if Path("/usr/sbin/gpsd").exists() else None)
HE_FROM_VERSION = (3, 23, 1)


def gpsd_version() -> tuple[int, ...]:
    out = subprocess.run([GPSD, "-V"], capture_output=True, text=True, timeout=10, check=False).stdout
    m = re.search(r"(\d+)\.(\d+)(?:\.(\d+))?", out)
    assert m, out
    return tuple(int(g) for g in m.groups(default="0"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Gpsd:
    """gpsd in the foreground on a pty we write to; JSON watcher on its loopback port."""

    def __init__(self, tmp: Path) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = free_port()
        self.log = open(tmp / "gpsd.log", "wb")
        # -N foreground, -n open the device now, -b read-only (no probe strings to the
        # "GPS"), -S port; no -G: listens on loopback only
        self.proc = subprocess.Popen(
            [GPSD, "-N", "-n", "-b", "-S", str(self.port), os.ttyname(self.slave)],
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.sock = self._connect()
        self.sock.sendall(b'?WATCH={"enable":true,"json":true};\n')
        self._buf = b""
        self.reports: list[dict] = []

    def _connect(self) -> socket.socket:
        end = time.monotonic() + 10.0
        while True:
            try:
                s = socket.create_connection(("127.0.0.1", self.port), timeout=0.2)
                s.settimeout(0.2)
                return s
            except OSError:
                if time.monotonic() > end or self.proc.poll() is not None:
                    raise
                time.sleep(0.1)

    def feed(self, data: bytes) -> None:
        os.write(self.master, data)

    def poll(self) -> None:
        try:
            self._buf += self.sock.recv(65536)
        except TimeoutError:
            return
        *lines, self._buf = self._buf.split(b"\n")
        for ln in lines:
            with contextlib.suppress(ValueError):
                self.reports.append(json.loads(ln))

    def headings(self) -> list[float]:
        return [r["heading"] for r in self.reports if r.get("class") == "ATT" and "heading" in r]

    def close(self) -> None:
        self.sock.close()
        self.proc.terminate()
        try:
            self.proc.wait(5)
        finally:  # gpsd ignoring SIGTERM fails the test (TimeoutExpired), but is not left behind
            if self.proc.poll() is None:
                self.proc.kill()
            self.log.close()
        for fd in (self.master, self.slave):
            os.close(fd)


@pytest.fixture
def gpsd(short_dir):
    if GPSD is None:
        missing_tool("gpsd is not installed (Debian: apt-get install gpsd)")
    g = Gpsd(short_dir)
    yield g
    g.close()


def run_through_gpsd(short_dir: Path, gpsd: Gpsd, talker: str, watch_s: float) -> tuple[DaemonCycle, dict]:
    cycle = DaemonCycle(short_dir, talker=talker, on_0183=gpsd.feed)
    try:
        status = cycle.run_to_outputs()
        end = time.monotonic() + watch_s
        while time.monotonic() < end and not gpsd.headings():
            gpsd.poll()
        for _ in range(5):
            gpsd.poll()
    finally:
        assert cycle.stop() == 0
    return cycle, status


@pytest.mark.parametrize("talker", ["IN", "HE"])
def test_gpsd_reads_the_heading(short_dir, gpsd, talker):
    version = gpsd_version()
    accepted = talker != "HE" or version >= HE_FROM_VERSION
    cycle, status = run_through_gpsd(short_dir, gpsd, talker, watch_s=6.0 if accepted else 3.0)
    hdt = cycle.hdt_deg()
    assert hdt and {m.group("talker") for m in HDT_RE.finditer(bytes(cycle.nmea0183))} == {talker.encode()}
    got = gpsd.headings()
    if accepted:
        assert got, f"gpsd {version} reported no ATT heading for ${talker}HDT; reports: {gpsd.reports[-5:]}"
        assert min(abs(h - d) for h in got[-3:] for d in hdt) <= 0.05  # the value written, as printed
        assert abs(got[-1] - TRUE_DEG[2]) <= 4 * status["heading_sigma_deg"] + 0.1
    else:
        # documented limitation: gpsd < 3.23.1 drops $HE sentences; use talker = "IN" there
        assert got == [], f"gpsd {version} now reads $HE: update docs/guide/nmea2000.md"
