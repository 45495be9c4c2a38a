"""The daemon as a real process, for the supervision / exit-code / instance tests.

:class:`DaemonProc` starts ``gyroservice run`` in a subprocess (optionally with a fault
injected, see :data:`RUNNER`), listens on an sd_notify socket of its own (every
datagram timestamped on CLOCK_MONOTONIC, which child and parent share) and collects
stderr. :class:`FogFeeder` streams simulated FOG100 frames into a pty.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from gyroservice.daemon.status import query_status
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit

from .harness import PortAdapter, PtyLink, write_config

RATE_HZ = 100.0

# Runs `gyroservice run` after patching in the fault named by $GYRO_INJECT. The injected
# code prints FAULT_AT=<monotonic s> to stdout just before it raises.
RUNNER = r"""
import os, sys, time
kind = os.environ.get("GYRO_INJECT", "")
calls = {"n": 0}

def boom(*args, after=0, **kwargs):
    calls["n"] += 1
    if calls["n"] > after:
        print(f"FAULT_AT={time.monotonic():.6f}", flush=True)
        raise RuntimeError(f"injected fault ({kind})")

def after(n, real):
    def f(*args, **kwargs):
        if calls["n"] < n:
            calls["n"] += 1
            return real(*args, **kwargs)
        boom()
    return f

if kind == "publisher":
    from gyroservice.output.publisher import Nmea2000Publisher as P
    P.poll = after(20, P.poll)
elif kind == "nmea0183":
    from gyroservice.output.publisher import Nmea0183Writer as W
    W.poll = after(20, W.poll)
elif kind == "status":
    from gyroservice.daemon.service import GyroService as S
    S.status_dict = boom
elif kind == "watchdog":
    from gyroservice.daemon import notify
    notify.watchdog = after(3, notify.watchdog)
elif kind == "recorder":
    from gyroservice.daemon.recorder import RawRecorder as R
    R._write_bytes = boom
elif kind:
    raise SystemExit(f"unknown injection {kind!r}")

from gyroservice.cli import main
sys.exit(main(sys.argv[1:]))
"""


def fog_config(
    d: Path,
    url: str,
    *,
    channel: str,
    extra: str = "",
    socket_path: str | None = None,
    duration_s: float = 5.0,
    input_extra: str = "",
) -> Path:
    """A FOG100-over-serial daemon config in ``d`` (status socket ``d/status.sock``)."""
    p = write_config(
        d,
        driver="fog100",
        url=url,
        rate_hz=RATE_HZ,
        channel=channel,
        duration_s=duration_s,
        sensor="fog100",
        level="INFO",
        socket_path=socket_path,
        extra=extra,
    )
    if input_extra:
        p.write_text(p.read_text().replace("[input]\n", f"[input]\n{input_extra}\n", 1))
    return p


class Notifications:
    """An sd_notify socket: (monotonic s, datagram text) for every message received."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.05)
        self.messages: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                return
            self.messages.append((time.monotonic(), data.decode("utf-8", "replace")))

    def times(self, key: str) -> list[float]:
        return [t for t, m in list(self.messages) if key in m.split("\n")]

    def texts(self) -> list[str]:
        return [m for _, m in list(self.messages)]

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.sock.close()


class DaemonProc:
    """``gyroservice run --config cfg`` as a subprocess (stdout/stderr collected)."""

    def __init__(
        self, cfg_path: Path, d: Path, *, inject: str = "", watchdog_usec: int = 200_000, name: str = "notify"
    ) -> None:
        self.notes = Notifications(d / f"{name}.sock")
        env = dict(
            os.environ,
            NOTIFY_SOCKET=self.notes.path,
            WATCHDOG_USEC=str(watchdog_usec),
            PYTHONUNBUFFERED="1",
            GYRO_INJECT=inject,
        )
        env.pop("WATCHDOG_PID", None)
        self.t_start = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", RUNNER, "run", "--config", str(cfg_path)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.t_exit: float | None = None
        self.stdout = self.stderr = ""

    def wait(self, timeout_s: float = 10.0) -> int:
        end = time.monotonic() + timeout_s
        while self.proc.poll() is None and time.monotonic() < end:
            time.sleep(0.005)
        if self.proc.poll() is None:
            self.kill()
            raise AssertionError(
                f"daemon still running after {timeout_s} s; stderr: {self.proc.stderr.read()}"
            )
        self.t_exit = time.monotonic()
        self.stdout, self.stderr = self.proc.communicate()
        return self.proc.returncode

    def fault_at(self) -> float:
        line = next(ln for ln in self.stdout.splitlines() if ln.startswith("FAULT_AT="))
        return float(line.split("=", 1)[1])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def close(self) -> None:
        self.kill()
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None and not f.closed:
                f.close()
        self.notes.close()


def wait_status(path, pred, timeout_s: float = 30.0, proc=None) -> dict:
    """The first status from ``path`` satisfying ``pred``; fails early when ``proc`` (a
    DaemonProc or a Popen) has exited."""
    popen = getattr(proc, "proc", proc)
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        if popen is not None and popen.poll() is not None:
            raise AssertionError(f"daemon exited early with {popen.returncode}: {popen.stderr.read()}")
        try:
            last = query_status(str(path))
            if pred(last):
                return last
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"status condition not met; last status {last}")


class FogFeeder:
    """Stationary FOG100 frames into ``link`` at ``speed`` x real time until halted (or
    ``duration_s`` of data, 24 s at the default speed: short, to keep the test process
    from competing for the CPU with the daemon it measures)."""

    def __init__(self, link: PtyLink, speed: float = 5.0, seed: int = 1, duration_s: float = 120.0) -> None:
        from gyroservice.config import load_sensor_profile

        pose = Pose(Site.from_deg(45.0, 7.0, 100.0), 0.0, 0.0, 1.0)
        errors = ImuErrors.from_profile(load_sensor_profile("fog100"), None)
        blocks = simulate_static(pose, errors, RATE_HZ, duration_s, seed=seed, block_s=0.1)
        self.stop = threading.Event()
        self.t = threading.Thread(target=self._run, args=(blocks, link, speed), daemon=True)
        self.t.start()

    def _run(self, blocks, link, speed) -> None:
        with contextlib.suppress(OSError):  # the pty went away
            emit(blocks, "fog100", RATE_HZ, port=PortAdapter(link), speed=speed, stop=self.stop)

    def halt(self) -> None:
        self.stop.set()
        self.t.join(5.0)
