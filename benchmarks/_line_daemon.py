"""The whole daemon's CPU with and without a line output (TSS1, NMEA 0183 over UDP / TCP).

``gyroservice run`` as ``benchmarks.perf_daemon`` runs it (a 1 kHz KVH 1750 stream on a pty
at real time, NMEA 2000 to a python-can ``virtual`` bus, the heave filter on), once without
and once with the output's table, alternating; the cost is the daemon process's CPU time
(``/proc/PID/stat`` utime + stime, every thread) per second of input it counted, % of one
core. The readers of the output (a UDP socket, ``clients`` TCP connections) are drained by a
thread of this process, whose CPU is not counted. ``exe``: the daemon's command (another
tree's interpreter for an A/B; default this one's).
"""

from __future__ import annotations

import contextlib
import itertools
import socket
import statistics
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

from benchmarks import perf_daemon

HEAVE_TOML = "\n[heave]\nenabled = true\n"


@dataclass
class UdpReader:
    """A local UDP receiver: its ``url`` and the arrival times (monotonic s) of the
    datagrams starting with ``prefix``."""

    url: str
    prefix: bytes = b":"
    arrivals_s: list[float] = field(default_factory=list)

    def intervals_ms(self) -> list[float]:
        """The gaps between arrivals, ms."""
        t = self.arrivals_s
        return [1e3 * (b - a) for a, b in itertools.pairwise(t)]


@contextlib.contextmanager
def udp_reader(prefix: bytes = b":") -> Iterator[UdpReader]:
    """A local UDP socket drained by a thread, timing what starts with ``prefix``."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    rx.settimeout(0.2)
    reader = UdpReader(f"udp://127.0.0.1:{rx.getsockname()[1]}", prefix)
    running = True

    def drain() -> None:
        while running:
            with contextlib.suppress(OSError):
                data = rx.recv(65536)
                if data.startswith(reader.prefix):
                    reader.arrivals_s.append(time.monotonic())

    th = threading.Thread(target=drain, daemon=True)
    th.start()
    try:
        yield reader
    finally:
        running = False
        th.join()
        rx.close()


@contextlib.contextmanager
def tcp_readers(port: int, clients: int) -> Iterator[list[socket.socket]]:
    """``clients`` connections to the daemon's TCP server on ``port`` (retried until it
    listens), drained by a thread."""
    socks: list[socket.socket] = []
    running = True

    def drain() -> None:
        deadline = time.monotonic() + 30.0
        while running and len(socks) < clients and time.monotonic() < deadline:
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=1.0)
            except OSError:
                time.sleep(0.1)
                continue
            s.settimeout(0.02)
            socks.append(s)
        while running:
            for s in list(socks):
                with contextlib.suppress(TimeoutError):
                    if not s.recv(65536):
                        socks.remove(s)
            if not socks:
                time.sleep(0.05)

    th = threading.Thread(target=drain, daemon=True)
    th.start()
    try:
        yield socks
    finally:
        running = False
        th.join()
        for s in socks:
            s.close()


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: s of input before the measurement for TSS1: its records start with roll and pitch, after
#: the daemon's first alignment (10 s in benchmarks.perf_daemon's config) and its start
TSS1_WARMUP_S = 14.0


def daemon_cost(extra_toml: str, seconds: float, warmup_s: float, exe: Sequence[str] | None = None) -> float:
    """% of a core of the whole daemon at 1 kHz input with ``extra_toml`` (the heave filter
    on), measured over ``seconds`` after ``warmup_s`` of input."""
    key = "line-bench"
    perf_daemon.PATHS[key] = list(exe) if exe else perf_daemon.EXE
    x = perf_daemon.live_once(key, 1000.0, seconds, warmup_s, extra_toml=HEAVE_TOML + extra_toml)
    return 100.0 * float(x["frac"])


def alternate(
    cases: dict[str, str],
    runs: int,
    seconds: float,
    warmup_s: float,
    exe: Sequence[str] | None = None,
    clients: int = 0,
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """``cases``: label -> extra TOML (``{udp}`` / ``{tcp_port}`` filled per run, a
    ``{tcp_port}`` case read by ``clients`` TCP readers); each case once per round, ``runs``
    rounds. Returns the costs by label and the UDP arrival intervals (ms) by label."""
    out: dict[str, list[float]] = {k: [] for k in cases}
    gaps: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(runs):
        for label, toml in cases.items():
            prefix = b"UdPbC" if "iec61162_450 = true" in toml else b"$" if "nmea0183" in toml else b":"
            with udp_reader(prefix) as udp:
                port = free_tcp_port()
                text = toml.format(udp=udp.url, tcp_port=port)
                tcp = "{tcp_port}" in toml and clients > 0
                with tcp_readers(port, clients) if tcp else contextlib.nullcontext():
                    out[label].append(daemon_cost(text, seconds, warmup_s, exe))
                gaps[label] += udp.intervals_ms()[20:]  # after the start
    return out, gaps


def table(
    results: dict[str, list[float]], base: str, gaps: dict[str, list[float]] | None = None
) -> list[str]:
    """Markdown rows: each case's median (range), its median minus the ``base`` case's, and
    (UDP cases) the arrival intervals' median and 99th percentile, ms."""
    b = statistics.median(results[base])
    rows = [
        "| daemon at 1 kHz input | % of a core, median (range) | minus without "
        "| UDP interval ms, p50 / p99 |",
        "|---|---|---|---|",
    ]
    for label, v in results.items():
        m = statistics.median(v)
        g = sorted((gaps or {}).get(label, []))
        iv = f"{g[len(g) // 2]:.1f} / {g[int(0.99 * (len(g) - 1))]:.1f}" if len(g) > 10 else ""
        rows.append(f"| {label} | {m:.2f} ({min(v):.2f}..{max(v):.2f}) | {m - b:+.2f} | {iv} |")
    return rows
