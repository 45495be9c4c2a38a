"""A full daemon cycle as a subprocess, for checks from outside the process (hardening,
gpsd): ``gyroservice run`` reads simulated KVH 1750 Format A frames from a pty, aligns,
publishes NMEA 2000 on a python-can ``virtual`` bus with a candump log, answers on its
status socket and writes NMEA 0183 to a second pty read here.

``prefix`` runs the daemon under something (``strace -f -o ...``, the seccomp wrapper).
``on_0183`` receives every chunk of NMEA 0183 bytes (e.g. to forward it to gpsd's pty);
``extra`` is appended to the config (after its ``[output.nmea0183]`` table, whose keys it
may continue); ``stop_feed()`` silences the IMU.
"""

from __future__ import annotations

import contextlib
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
import tty
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gyroservice.daemon.status import query_status
from gyroservice.earth import Site
from gyroservice.output.candump import CandumpReader
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from gyroservice.wire import nmea2000 as n2k

from .harness import PortAdapter, PtyLink, write_config

RATE_HZ = 200.0
DURATION_S = 5.0  # alignment window, s of data
SPEED = 4.0  # x real time
TRUE_DEG = (0.8, -1.2, 147.5)  # roll, pitch, heading
HDT_RE = re.compile(rb"\$(?P<talker>[A-Z]{2})HDT,(?P<deg>\d+\.\d+),T\*")


def missing_tool(reason: str) -> None:
    """A system tool a check needs is absent: skip on a developer machine, fail in CI
    (CI=true; the Makefile's system-deps target installs it there)."""
    import pytest

    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI=true: `make system-deps` should have installed it)")
    pytest.skip(reason)


class DaemonCycle:
    def __init__(
        self,
        tmp: Path,
        *,
        prefix: list[str] | None = None,
        talker: str = "HE",
        on_0183: Callable[[bytes], None] | None = None,
        umask: int = -1,
        extra: str = "",
    ) -> None:
        self.tmp = tmp
        self.umask = umask
        self.prefix = prefix or []
        self.on_0183 = on_0183
        self.link = PtyLink(str(tmp / "ttyKVH"))
        self.out_master, self.out_slave = os.openpty()
        tty.setraw(self.out_slave)
        self.n2k_log = tmp / "n2k.log"
        self.socket = str(tmp / "status.sock")
        extra = (
            '[input.kvh1750]\nformat = "A"\n\n[output.nmea0183]\nenabled = true\n'
            f'url = "{os.ttyname(self.out_slave)}"\nbaudrate = 38400\nrate_hz = 5\ntalker = "{talker}"\n'
            + extra
        )
        cfg = write_config(
            tmp,
            driver="kvh1750",
            url=self.link.path,
            rate_hz=RATE_HZ,
            channel=f"cycle-{uuid.uuid4().hex[:8]}",
            duration_s=DURATION_S,
            sensor="kvh1750",
            socket_path=self.socket,
            level="WARNING",
            extra=extra,
        )
        cfg.write_text(
            cfg.read_text().replace("bitrate = 250000\n", f'bitrate = 250000\nlog = "{self.n2k_log}"\n', 1)
        )
        self.config = cfg
        self.nmea0183 = bytearray()
        self._stop = threading.Event()
        self._feed_stop = threading.Event()  # the IMU falls silent (stop_feed)
        self.stderr_path = tmp / "daemon.err"
        self.proc: subprocess.Popen | None = None
        self.daemon_pid: int | None = None
        self._threads: list[threading.Thread] = []

    # -------------------------------------------------------------- run
    def start(self) -> DaemonCycle:
        cmd = [*self.prefix, sys.executable, "-m", "gyroservice", "run", "--config", str(self.config)]
        with open(self.stderr_path, "wb") as err:
            self.proc = subprocess.Popen(
                cmd, stdout=err, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, umask=self.umask
            )
        pose = Pose(Site.from_deg(45.0, 7.0, 100.0), *np.radians(TRUE_DEG))
        from gyroservice.config import load_sensor_profile

        blocks = simulate_static(
            pose,
            ImuErrors.from_profile(load_sensor_profile("kvh1750"), None),
            RATE_HZ,
            600.0,
            seed=3,
            block_s=0.1,
        )
        self._spawn(
            lambda: emit(
                blocks, "kvh1750", RATE_HZ, port=PortAdapter(self.link), speed=SPEED, stop=self._feed_stop
            )
        )
        self._spawn(self._read_0183)
        return self

    def _spawn(self, fn) -> None:
        def run():
            with contextlib.suppress(OSError):  # pty closed at the end
                fn()

        t = threading.Thread(target=run, daemon=True)
        t.start()
        self._threads.append(t)

    def _read_0183(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.out_master], [], [], 0.05)
            if r:
                data = os.read(self.out_master, 4096)
                self.nmea0183 += data
                if self.on_0183 is not None:
                    self.on_0183(data)

    def stop_feed(self) -> None:
        """The simulated IMU stops sending (the port stays open: a silent input)."""
        self._feed_stop.set()

    def status(self) -> dict:
        return query_status(self.socket, timeout_s=5.0)

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"daemon exited with {self.proc.returncode} while waiting for {what}:\n"
                    + self.stderr_path.read_text(errors="replace")[-3000:]
                )
            try:
                if pred():
                    return
            except (OSError, ValueError):
                pass
            time.sleep(0.1)
        raise AssertionError(
            f"timed out waiting for {what}:\n" + self.stderr_path.read_text(errors="replace")[-3000:]
        )

    def valid_headings_rad(self) -> list[float]:
        """Valid 127250 headings in the candump log so far."""
        out = []
        if self.n2k_log.exists():
            for msg in CandumpReader(self.n2k_log):
                fix = n2k.decode_fix(msg.arbitration_id, bytes(msg.data))
                if (
                    fix is not None
                    and fix.pgn == n2k.PGN_VESSEL_HEADING
                    and fix.values["heading"] is not None
                ):
                    out.append(fix.values["heading"])
        return out

    def hdt_deg(self) -> list[float]:
        return [float(m.group("deg")) for m in HDT_RE.finditer(bytes(self.nmea0183))]

    def run_to_outputs(self, timeout_s: float = 90.0) -> dict:
        """Start, wait for ALIGNED, a valid heading on NMEA 2000 and in HDT; return the status."""
        self.start()
        # navigation mode: the shipped KVH 1750 profile's 10.8 deg floor is above
        # [navigation] degraded_sigma_deg, so its heading is published as DEGRADED
        self.wait(
            lambda: self.status()["state"] in ("ALIGNED", "NAVIGATING", "DEGRADED"),
            timeout_s,
            "a published heading (ALIGNED / DEGRADED) on the status socket",
        )
        self.wait(lambda: bool(self.valid_headings_rad()), 10.0, "a valid 127250 in the candump log")
        self.wait(lambda: bool(self.hdt_deg()), 10.0, "a valid HDT on the NMEA 0183 pty")
        st = self.status()
        self.daemon_pid = int(st["pid"])
        return st

    def stop(self, timeout_s: float = 20.0) -> int:
        """SIGTERM to the daemon (not to a wrapper such as strace); its exit code."""
        pid = self.daemon_pid or (self.proc.pid if self.proc else None)
        if self.proc is not None and self.proc.poll() is None and pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._stop.set()
        self._feed_stop.set()
        for t in self._threads:
            t.join(2.0)
        self.link.close()
        for fd in (self.out_master, self.out_slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        return self.proc.returncode if self.proc is not None else -1
