"""A real gpsd reads the NMEA 0183 output over UDP (gpsd listens on ``udp://127.0.0.1:PORT``)
and over the TCP server (gpsd connects to ``tcp://127.0.0.1:PORT``).

gpsd (Debian's package) runs in the foreground, read-only, listening for its JSON clients on
loopback; it turns HDT into an ``ATT`` report with ``heading``. Talker ``IN``: gpsd before
3.23.1 drops ``$HE`` (tests/test_gpsd.py). Without gpsd the tests skip on a developer machine
and fail when CI=true."""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.nmea0183_net import port_factory
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from tests.helpers.daemon_cycle import missing_tool

GPSD = shutil.which("gpsd") or ("/usr/sbin/gpsd" if Path("/usr/sbin/gpsd").exists() else None)
HEADING_DEG = 217.3


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Gpsd:
    def __init__(self, tmp: Path, source: str) -> None:
        assert GPSD is not None
        self.port = _free_port()
        self.log = open(tmp / "gpsd.log", "wb")  # closed in close()
        # -N foreground, -n open the source now, -b read-only; no -G: JSON on loopback only
        self.proc = subprocess.Popen(
            [GPSD, "-N", "-n", "-b", "-S", str(self.port), source], stdout=self.log, stderr=subprocess.STDOUT
        )
        end = time.monotonic() + 10.0
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", self.port), timeout=0.1)
                break
            except OSError:
                if time.monotonic() > end or self.proc.poll() is not None:
                    self.close()
                    raise
                time.sleep(0.1)
        self.sock.settimeout(0.05)
        self.sock.sendall(b'?WATCH={"enable":true,"json":true};\n')
        self._buf = b""
        self.reports: list[dict] = []

    def poll(self) -> None:
        with contextlib.suppress(TimeoutError):
            self._buf += self.sock.recv(65536)
        *lines, self._buf = self._buf.split(b"\n")
        for ln in lines:
            with contextlib.suppress(ValueError):
                self.reports.append(json.loads(ln))

    def headings(self) -> list[float]:
        return [r["heading"] for r in self.reports if r.get("class") == "ATT" and "heading" in r]

    def close(self) -> None:
        with contextlib.suppress(AttributeError):
            self.sock.close()
        self.proc.terminate()
        try:
            self.proc.wait(5)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self.log.close()


def _feed_until_heading(writer: Nmea0183Writer, gpsd: _Gpsd, watch_s: float) -> list[float]:
    snap = Snapshot(state=DaemonState.ALIGNED, heading_rad=math.radians(HEADING_DEG), rate_rad_s=0.0)
    end = time.monotonic() + watch_s
    while time.monotonic() < end and not gpsd.headings():
        writer.update(snap, Integrity(Verdict.VALID))
        writer.poll(time.monotonic())
        gpsd.poll()
    return gpsd.headings()


@pytest.fixture
def need_gpsd():
    if GPSD is None:
        missing_tool("gpsd is not installed (Debian: apt-get install gpsd)")


def test_gpsd_reads_the_heading_over_udp(tmp_path, need_gpsd):
    port = _free_port(socket.SOCK_DGRAM)
    gpsd = _Gpsd(tmp_path, f"udp://127.0.0.1:{port}")
    writer = Nmea0183Writer(f"udp://127.0.0.1:{port}", rate_hz=10, talker="IN", serial_factory=port_factory())
    try:
        got = _feed_until_heading(writer, gpsd, 8.0)
    finally:
        writer.close()
        gpsd.close()
    assert got, f"gpsd reported no ATT heading; reports: {gpsd.reports[-5:]}"
    assert got[-1] == pytest.approx(HEADING_DEG, abs=0.05)


def test_gpsd_reads_the_heading_from_the_tcp_server(tmp_path, need_gpsd):
    port = _free_port()
    writer = Nmea0183Writer(f"tcp://127.0.0.1:{port}", rate_hz=10, talker="IN", serial_factory=port_factory())
    gpsd = _Gpsd(tmp_path, f"tcp://127.0.0.1:{port}")
    try:
        got = _feed_until_heading(writer, gpsd, 8.0)
    finally:
        writer.close()
        gpsd.close()
    assert got, f"gpsd reported no ATT heading; reports: {gpsd.reports[-5:]}"
    assert got[-1] == pytest.approx(HEADING_DEG, abs=0.05)
