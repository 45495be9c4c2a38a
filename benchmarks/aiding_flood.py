"""Aiding flood: the live daemon under a flood of NMEA 2000 and NMEA 0183 aiding.

    python -m benchmarks.aiding_flood [--duration 60] [--n2k-hz 5000] [--nmea-bytes-hz 2000]
                                      [--src DIR] [--json FILE] [--floor]

``gyroservice run`` as a subprocess (the installed package, or ``--src DIR``'s
``gyroservice`` first on PYTHONPATH, e.g. an export of main for the "before" numbers):

- IMU: simulated KVH 1750 Format A frames at 1 kHz, real time, into a pty (as
  ``benchmarks.perf_daemon``); a 10 s differential alignment, navigation on (the default);
- NMEA 2000: the output's channel on python-can's ``udp_multicast`` interface (an IPv4 group
  of its own; python-can's ``virtual`` bus does not cross processes and this host has no
  vcan), which the daemon both publishes on and reads its aiding from; once the daemon is
  ALIGNED, ``--n2k-hz`` of 129026 (SOG 0, COG 0 true: records a still base makes true) for
  ``--duration`` s;
- NMEA 0183: ``--nmea-bytes-hz`` bytes/s of checksummed RMC + GGA (the site, SOG 0) into a
  second pty, 115200 Bd, over the same seconds;
- systemd's side: ``NOTIFY_SOCKET`` (a datagram socket here, every datagram timestamped on
  CLOCK_MONOTONIC, as tests/helpers/daemon_proc.py) and ``WATCHDOG_USEC`` = 1 s (a ping
  every 0.5 s; systemd would kill the unit after 1 s without one).

Measured over the flood: input-silence restarts (the daemon's log) and pipeline restarts
(status), the gaps between 127250 frames (the daemon's candump log, stamped right after each
send) and how many carried a heading, the longest interval between watchdog pings, the
daemon's CPU (``/proc/PID/stat``, all threads) as % of one core, the aiding counters; then
SIGTERM is sent *while the flood still runs* and the time to the process's exit is taken.
``--floor``: the same flood into a bare python-can ``udp_multicast`` reader (a Notifier on an
asyncio loop that drops every frame): what the transport alone costs on this machine.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.perf_daemon import blocks, config, cpu_s, loadavg, machine, profile, vm
from gyroservice.daemon.status import query_status
from gyroservice.sim.stream import emit
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.harness import PtyLink

IMU_HZ = 1000.0
ALIGN_S = 10.0
WATCHDOG_USEC = 1_000_000
PGN_129026_ID = 0x09F80203  # priority 2, PGN 129026, source 3
CANDUMP_RE = re.compile(r"^\((\d+\.\d+)\) \S+ ([0-9A-Fa-f]+)#([0-9A-Fa-f]*)")


# ---------------------------------------------------------------- the senders
def cog_sog_frame(sid: int, source: int = 3) -> Any:
    """A 129026 frame from ``source`` (address): SID, true COG 0 rad, SOG 0 m/s."""
    import can

    data = struct.pack("<BBHHH", sid & 0xFF, 0xFC, 0, 0, 0xFFFF)
    return can.Message(arbitration_id=(PGN_129026_ID & ~0xFF) | source, data=data, is_extended_id=True)


def rmc_gga(t_wall_s: float) -> bytes:
    """One RMC and one GGA at the benchmark site (45 N 7 E, 100 m), SOG 0."""
    hms = time.strftime("%H%M%S", time.gmtime(t_wall_s)) + f".{int(t_wall_s * 100) % 100:02d}"
    date = time.strftime("%d%m%y", time.gmtime(t_wall_s))
    rmc = sentence(f"GPRMC,{hms},A,4500.0000,N,00700.0000,E,0.0,0.0,{date},,,A")
    gga = sentence(f"GPGGA,{hms},4500.0000,N,00700.0000,E,1,08,0.9,100.0,M,0.0,M,,")
    return (rmc + gga).encode()


class Paced(threading.Thread):
    """Calls ``send(n)`` every ``tick_s`` with the number of items due since the start at
    ``rate_hz``, until ``stop``; counts what it sent."""

    def __init__(self, name: str, rate_hz: float, send: Any, stop: threading.Event, tick_s: float = 0.01):
        super().__init__(name=name, daemon=True)
        self.rate_hz, self.send, self.stop_evt, self.tick_s = rate_hz, send, stop, tick_s
        self.sent = 0
        self.t0 = self.t1 = 0.0
        self.error: BaseException | None = None

    def run(self) -> None:
        self.t0 = time.monotonic()
        try:
            while not self.stop_evt.is_set():
                due = int((time.monotonic() - self.t0) * self.rate_hz) - self.sent
                if due > 0:
                    self.sent += self.send(due)
                time.sleep(self.tick_s)
        except BaseException as exc:  # pragma: no cover - reported in the result
            self.error = exc
        self.t1 = time.monotonic()

    @property
    def rate(self) -> float:
        t1 = self.t1 or time.monotonic()  # (while it runs)
        return self.sent / max(t1 - self.t0, 1e-9)


def n2k_sender(bus: Any, rate_hz: float, stop: threading.Event, sources: int = 1) -> Paced:
    """129026 at ``rate_hz``, the frames spread over ``sources`` source addresses (3, 4, ...):
    each is a sender of its own to a per-sender rate limit."""
    sid = [0]

    def send(n: int) -> int:
        for _ in range(n):
            k = sid[0]
            bus.send(cog_sog_frame(k // sources, 3 + k % sources))
            sid[0] += 1
        return n

    return Paced("n2k-flood", rate_hz, send, stop)


def nmea_sender(link: PtyLink, bytes_hz: float, stop: threading.Event) -> Paced:
    """``bytes_hz`` bytes/s of RMC + GGA, written as they are due (a sentence pair may be cut
    between two writes, as a UART delivers it)."""
    pending = bytearray()

    def send(n: int) -> int:
        while len(pending) < n:
            pending.extend(rmc_gga(time.time()))
        chunk = bytes(pending[:n])
        del pending[:n]
        with contextlib.suppress(OSError):
            link.write(chunk)
        return n

    return Paced("nmea0183-flood", bytes_hz, send, stop)


class NotifyListener:
    """An sd_notify datagram socket; every datagram with its CLOCK_MONOTONIC arrival."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.2)
        self.got: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, name="notify", daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            self.got.append((time.monotonic(), data.decode("utf-8", "replace")))

    def pings(self, t0: float, t1: float) -> list[float]:
        return [t for t, m in self.got if "WATCHDOG=1" in m.split("\n") and t0 <= t <= t1]

    def close(self) -> None:
        self._stop.set()
        self._th.join(1.0)
        self.sock.close()


# ---------------------------------------------------------------- the daemon
def group_for(pid: int) -> str:
    """An IPv4 multicast group of this run (239/8: administratively scoped)."""
    return f"239.77.{(pid >> 8) & 0xFF}.{pid & 0xFF}"


def aiding_toml(nmea_url: str, lost_after_s: float = 3600.0) -> str:
    return f"""
[aiding]
lost_after_s = {lost_after_s}
[aiding.nmea2000]
enabled = true
[aiding.nmea0183]
enabled = true
url = "{nmea_url}"
baudrate = 115200
"""


def daemon_env(src: str | None, notify_path: str) -> dict[str, str]:
    env = dict(os.environ)
    env["NOTIFY_SOCKET"] = notify_path
    env["WATCHDOG_USEC"] = str(WATCHDOG_USEC)
    env.pop("WATCHDOG_PID", None)
    if src:
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


class Rig:
    """The daemon with its IMU pty, NMEA 0183 pty, CAN channel (udp_multicast) and notify
    socket, in a temporary directory; the IMU streams from :meth:`start`."""

    def __init__(
        self,
        src: str | None,
        imu_hz: float = IMU_HZ,
        align_s: float = ALIGN_S,
        total_s: float = 3600.0,
        profile_to: str | None = None,
        runner: list[str] | None = None,
        env: dict[str, str] | None = None,
        daemon_nice: int | None = 0,
    ) -> None:
        import can

        self.d = Path(tempfile.mkdtemp(prefix="gsflood-", dir="/tmp"))
        self.imu = PtyLink(str(self.d / "imu"))
        self.gnss = PtyLink(str(self.d / "gnss"))
        self.channel = group_for(os.getpid())
        self.n2k_log = self.d / "n2k.candump"
        self.sock = str(self.d / "status.sock")
        self.notify = NotifyListener(str(self.d / "notify.sock"))
        cfg = config(
            self.d,
            rate=imu_hz,
            url=self.imu.path,
            channel=self.channel,
            duration_s=align_s,
            n2k_log=str(self.n2k_log),
            extra_toml=aiding_toml(self.gnss.path),
        )
        cfg.write_text(cfg.read_text().replace('interface = "virtual"', 'interface = "udp_multicast"', 1))
        self.cfg = cfg
        self.imu_hz = imu_hz
        self.total_s = total_s
        self.bus = can.Bus(interface="udp_multicast", channel=self.channel)
        self.stop_imu = threading.Event()
        self.log_path = self.d / "daemon.log"
        self._log = open(self.log_path, "wb")  # closed in close()
        # runner: what runs the command line instead of ``-m gyroservice`` (soak's tracemalloc)
        prefix = runner or [
            *(["-m", "cProfile", "-o", profile_to] if profile_to else []),
            "-m",
            "gyroservice",
        ]
        self.p = subprocess.Popen(
            [sys.executable, *prefix, "run", "--config", str(cfg), "--log-level", "WARNING"],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env={**daemon_env(src, self.notify.path), **(env or {})},
            cwd="/",
        )
        if daemon_nice is not None:  # before its threads start (they inherit it)
            os.setpriority(os.PRIO_PROCESS, self.p.pid, daemon_nice)
        self._imu_th: threading.Thread | None = None

    def status(self, timeout_s: float = 2.0) -> dict[str, Any]:
        return query_status(self.sock, timeout_s=timeout_s)

    def wait(self, pred: Any, timeout_s: float = 60.0) -> dict[str, Any]:
        end = time.monotonic() + timeout_s
        last: dict[str, Any] = {}
        while time.monotonic() < end:
            if self.p.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.p.returncode}: {self.log_tail()}")
            with contextlib.suppress(OSError, ValueError):
                last = self.status()
                if pred(last):
                    return last
            time.sleep(0.1)
        state = {k: last.get(k) for k in ("state", "state_reason", "samples", "progress")}
        raise TimeoutError(f"daemon did not reach the expected state ({state}): {self.log_tail()}")

    def start_imu(self) -> None:
        def run() -> None:
            emit(
                blocks(profile(), self.imu_hz, self.total_s),
                "kvh1750",
                self.imu_hz,
                port=_Port(self.imu),
                speed=1.0,
                stop=self.stop_imu,
            )

        self._imu_th = threading.Thread(target=run, name="imu", daemon=True)
        self._imu_th.start()

    def log_tail(self, n: int = 600) -> str:
        with contextlib.suppress(OSError):
            return self.log_path.read_text(errors="replace")[-n:]
        return ""

    def events(self) -> dict[str, int]:
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        return {
            "input_silent": text.count("input silent for") - text.count("restarting the alignment"),
            "input_silence_restarts": text.count("restarting the alignment"),
            "tracebacks": text.count("Traceback"),
        }

    def terminate(self, timeout_s: float = 10.0) -> float | None:
        """SIGTERM; seconds to the exit (None: killed after ``timeout_s``)."""
        t0 = time.monotonic()
        self.p.send_signal(signal.SIGTERM)
        try:
            self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            return None
        return time.monotonic() - t0

    def close(self) -> None:
        self.stop_imu.set()
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()
        self._log.close()
        with contextlib.suppress(Exception):
            self.bus.shutdown()
        self.notify.close()
        self.imu.close()
        self.gnss.close()
        shutil.rmtree(self.d, ignore_errors=True)


class _Port:
    def __init__(self, link: PtyLink) -> None:
        self.link = link

    def write(self, data: bytes) -> int:
        try:
            return self.link.write(data)
        except OSError:
            return len(data)


def heading_frames(path: Path, t0_wall: float, t1_wall: float) -> tuple[list[float], int]:
    """Wall times of the 127250 frames the daemon sent in [t0, t1] and how many carried a
    heading (not 0xFFFF)."""
    times, valid = [], 0
    with open(path, errors="replace") as f:
        for line in f:
            m = CANDUMP_RE.match(line)
            if not m:
                continue
            t = float(m.group(1))
            can_id = int(m.group(2), 16)
            pgn = (can_id >> 8) & 0x3FFFF
            if (pgn >> 8) & 0xFF < 240:
                pgn &= 0x3FF00
            if pgn != 127250 or not t0_wall <= t <= t1_wall:
                continue
            times.append(t)
            data = bytes.fromhex(m.group(3))
            if len(data) >= 3 and int.from_bytes(data[1:3], "little") != 0xFFFF:
                valid += 1
    return times, valid


def gaps_ms(times: list[float]) -> np.ndarray:
    return np.diff(np.asarray(sorted(times))) * 1e3 if len(times) > 1 else np.zeros(0)


# ---------------------------------------------------------------- the flood
def flood(
    duration_s: float,
    n2k_hz: float,
    nmea_bytes_hz: float,
    src: str | None,
    n2k_sources: int = 1,
    profile_to: str | None = None,
    daemon_nice: int | None = 0,
) -> dict[str, Any]:
    rig = Rig(src, total_s=ALIGN_S + duration_s + 120.0, profile_to=profile_to, daemon_nice=daemon_nice)
    try:
        rig.wait(lambda s: s["connected"] and s["aiding"]["nmea2000"]["connected"])
        rig.start_imu()
        st0 = rig.wait(lambda s: s["heading_deg"] is not None, timeout_s=ALIGN_S + 60.0)
        time.sleep(1.0)
        st0 = rig.status()
        stop = threading.Event()
        senders = [n2k_sender(rig.bus, n2k_hz, stop, n2k_sources), nmea_sender(rig.gnss, nmea_bytes_hz, stop)]
        ev0 = rig.events()
        c0, m0, w0, l0 = cpu_s(rig.p.pid), time.monotonic(), time.time(), loadavg()
        rss0 = vm(rig.p.pid)
        for s in senders:
            s.start()
        time.sleep(duration_s)
        c1, m1, w1 = cpu_s(rig.p.pid), time.monotonic(), time.time()
        rss1 = vm(rig.p.pid)
        st1 = rig.status()
        ev1 = rig.events()
        term_s = rig.terminate()  # the flood still runs
        stop.set()
        for s in senders:
            s.join(2.0)
        times, valid = heading_frames(rig.n2k_log, w0, w1)
        g = gaps_ms(times)
        pings = rig.notify.pings(m0, m1)
        ping_gaps = np.diff(np.asarray([m0, *pings, m1])) if pings else np.asarray([m1 - m0])
        a1 = st1["aiding"]
        return {
            "duration_s": duration_s,
            "n2k_sources": n2k_sources,
            "n2k_hz_sent": round(senders[0].rate, 1),
            "nmea_bytes_hz_sent": round(senders[1].rate, 1),
            "sender_errors": [repr(s.error) for s in senders if s.error],
            "cpu_pct_core": round(100.0 * (c1 - c0) / (m1 - m0), 1),
            "rss_mib": [round(rss0.get("VmRSS", 0), 1), round(rss1.get("VmRSS", 0), 1)],
            "samples_in_flood": st1["samples"] - st0["samples"],
            "samples_expected": round((m1 - m0) * IMU_HZ),
            "restarts": st1["restarts"] - st0["restarts"],
            "input_silence_restarts": ev1["input_silence_restarts"] - ev0["input_silence_restarts"],
            "input_silent_warnings": ev1["input_silent"] - ev0["input_silent"],
            "tracebacks": ev1["tracebacks"],
            "state_after": st1["state"],
            "heading_frames": len(times),
            "heading_frames_valid": valid,
            "gap_ms_p50": round(float(np.percentile(g, 50)), 1) if g.size else None,
            "gap_ms_p99": round(float(np.percentile(g, 99)), 1) if g.size else None,
            "gap_ms_max": round(float(g.max()), 1) if g.size else None,
            "watchdog_pings": len(pings),
            "watchdog_max_interval_s": round(float(ping_gaps.max()), 3),
            "watchdog_limit_s": WATCHDOG_USEC / 1e6,
            "sigterm_exit_s": None if term_s is None else round(term_s, 3),
            "exit_code": rig.p.returncode,
            "aiding_nmea2000": {k: a1["nmea2000"].get(k) for k in a1["nmea2000"] if k != "error"},
            "aiding_nmea0183": {k: a1["nmea0183"].get(k) for k in a1["nmea0183"] if k != "error"},
            "navigation": st1.get("navigation"),
            "load": f"{l0} / {loadavg()}",
        }
    finally:
        rig.close()


FLOOR_READER = r"""
import asyncio, sys, time, can
bus = can.Bus(interface="udp_multicast", channel=sys.argv[1])
n = [0]
def on(msg):
    n[0] += 1
async def main():
    loop = asyncio.get_running_loop()
    notifier = can.Notifier(bus, [on], loop=loop)
    print("ready", flush=True)
    await asyncio.sleep(float(sys.argv[2]))
    notifier.stop()
    print(n[0], flush=True)
asyncio.run(main())
bus.shutdown()
"""


def transport_floor(duration_s: float, n2k_hz: float) -> dict[str, Any]:
    """The flood's frames into a bare python-can reader (no gyroservice): its CPU."""
    import can

    group = group_for(os.getpid() + 1)
    p = subprocess.Popen(
        [sys.executable, "-c", FLOOR_READER, group, str(duration_s + 2.0)], stdout=subprocess.PIPE, text=True
    )
    assert p.stdout is not None
    p.stdout.readline()
    bus = can.Bus(interface="udp_multicast", channel=group)
    stop = threading.Event()
    s = n2k_sender(bus, n2k_hz, stop)
    try:
        time.sleep(0.5)
        c0, m0 = cpu_s(p.pid), time.monotonic()
        s.start()
        time.sleep(duration_s)
        c1, m1 = cpu_s(p.pid), time.monotonic()
        stop.set()
        s.join(2.0)
        got = int(p.stdout.readline() or 0)
        p.wait(10)
    finally:
        bus.shutdown()
        if p.poll() is None:
            p.kill()
    return {
        "cpu_pct_core": round(100.0 * (c1 - c0) / (m1 - m0), 1),
        "sent_hz": round(s.rate, 1),
        "received": got,
        "sent": s.sent,
    }


READER_COST = r"""
import asyncio, sys, time
from gyroservice.config import load_config
from gyroservice.daemon.aiding import AidingReaders

class Pipe:  # the data clock runs with the wall clock; records are dropped
    t0 = time.monotonic()
    @property
    def last_t_s(self):
        return time.monotonic() - self.t0
    def aid(self, record):
        pass

readers = AidingReaders(load_config(sys.argv[1]), Pipe)
async def main():
    task = asyncio.create_task(readers.tasks()["aiding-nmea0183"])
    print("ready", flush=True)
    await asyncio.sleep(float(sys.argv[2]))
    task.cancel()
asyncio.run(main())
print(readers.sources["nmea0183"].status(), file=sys.stderr)
"""


def reader_cost(seconds: float, bytes_hz: float, src: str | None, noise: bool) -> dict[str, Any]:
    """The NMEA 0183 reader alone (a child process running the daemon's reader task, records
    dropped) fed ``bytes_hz`` bytes/s into a pty (RMC + GGA, or random bytes with ``noise``):
    its CPU per byte (the child's whole CPU, interpreter idle included, over the bytes)."""
    from tests.helpers.harness import write_config

    d = Path(tempfile.mkdtemp(prefix="gsreader-", dir="/tmp"))
    link = PtyLink(str(d / "gnss"))
    cfg = write_config(
        d,
        driver="fog100",
        url="/nonexistent",
        rate_hz=100.0,
        channel="rc",
        duration_s=5.0,
        n2k_enabled=False,
        extra=aiding_toml(link.path).replace("[aiding.nmea2000]\nenabled = true\n", ""),
    )
    env = daemon_env(src, "")
    env.pop("NOTIFY_SOCKET", None)
    p = subprocess.Popen(
        [sys.executable, "-c", READER_COST, str(cfg), str(seconds + 3.0)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd="/",
    )
    assert p.stdout is not None
    rng = np.random.default_rng(1)
    stop = threading.Event()
    if noise:

        def send(n: int) -> int:
            with contextlib.suppress(OSError):
                link.write(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
            return n

        sender = Paced("noise", bytes_hz, send, stop)
    else:
        sender = nmea_sender(link, bytes_hz, stop)
    try:
        p.stdout.readline()
        time.sleep(1.0)
        sender.start()
        time.sleep(1.0)
        c0, m0, n0 = cpu_s(p.pid), time.monotonic(), sender.sent
        time.sleep(seconds)
        c1, m1, n1 = cpu_s(p.pid), time.monotonic(), sender.sent
        stop.set()
        sender.join(2.0)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
        link.close()
        shutil.rmtree(d, ignore_errors=True)
    return {
        "bytes_hz": round((n1 - n0) / (m1 - m0)),
        "cpu_pct_core": round(100 * (c1 - c0) / (m1 - m0), 2),
        "us_per_byte": round(1e6 * (c1 - c0) / max(n1 - n0, 1), 3),
        "noise": noise,
        "status": err.strip().splitlines()[-1][:300] if err.strip() else "",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="flood seconds (60)")
    ap.add_argument("--n2k-hz", type=float, default=5000.0, help="129026 frames per s (5000)")
    ap.add_argument("--nmea-bytes-hz", type=float, default=2000.0, help="NMEA 0183 bytes per s (2000)")
    ap.add_argument("--n2k-sources", type=int, default=1, help="source addresses the 129026 come from (1)")
    ap.add_argument("--profile", help="run the daemon under cProfile, its stats to this file")
    ap.add_argument(
        "--daemon-nice",
        type=int,
        default=0,
        help="the daemon's niceness, whatever this script's (0: as a service runs; a niced daemon on a "
        "busy host measures the host's scheduler, not the daemon)",
    )
    ap.add_argument("--src", help="a checkout whose gyroservice the daemon runs (PYTHONPATH)")
    ap.add_argument("--floor", action="store_true", help="also the transport's own cost")
    ap.add_argument("--json", help="write the result here")
    ap.add_argument(
        "--reader-cost",
        action="store_true",
        help="only the NMEA 0183 reader's CPU per byte at 115200 Bd (11520 bytes/s)",
    )
    ap.add_argument("--noise", action="store_true", help="--reader-cost with random bytes")
    a = ap.parse_args(argv)
    src = str(Path(a.src).resolve()) if a.src else None
    if a.reader_cost:
        out = reader_cost(min(a.duration, 20.0), 11520.0, src, a.noise)
        print(json.dumps(out))
        if a.json:
            Path(a.json).write_text(json.dumps(out) + "\n")
        return 0
    res: dict[str, Any] = {"machine": machine(), "src": src or "installed"}
    res["flood"] = flood(a.duration, a.n2k_hz, a.nmea_bytes_hz, src, a.n2k_sources, a.profile, a.daemon_nice)
    if a.floor:
        res["floor"] = transport_floor(min(a.duration, 20.0), a.n2k_hz)
    f = res["flood"]
    ok = {
        "no input-silence restart": f["input_silence_restarts"] == 0 and f["restarts"] == 0,
        "127250 gap p99 <= 150 ms": f["gap_ms_p99"] is not None and f["gap_ms_p99"] <= 150.0,
        "watchdog on time": f["watchdog_max_interval_s"] <= f["watchdog_limit_s"],
        "SIGTERM within 1 s": f["sigterm_exit_s"] is not None and f["sigterm_exit_s"] <= 1.0,
        "CPU <= 25 % of a core": f["cpu_pct_core"] <= 25.0,
    }
    res["verdict"] = ok
    print(json.dumps(res, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
