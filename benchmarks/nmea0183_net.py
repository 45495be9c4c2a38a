"""What NMEA 0183 over UDP and over the TCP server costs: % of one core at 10-50 Hz.

The writer is driven as the daemon's poll task drives it (a new solution, then a poll at each
due time, sleeping in between); the cost is the CPU time of the thread inside ``update`` +
``poll`` (user + system: the sendto / send syscalls included) over the wall time of the run.
The serial writer on a pty at the same rate is the reference (what main has). UDP goes to a
local receiver; the TCP server has ``--clients`` readers in another process (their CPU is not
counted). Runs alternate between the ports; each figure is the median of ``--runs``.

    .venv/bin/python -m benchmarks.nmea0183_net [--seconds 3] [--runs 5] [--clients 5]
    .venv/bin/python -m benchmarks.nmea0183_net --daemon [--runs 5] [--daemon-seconds 10]

``--daemon``: the whole daemon instead (``gyroservice run`` at 1 kHz input,
benchmarks/_line_daemon.py) without the 0183 output, with it over TCP at 50 Hz to
``--clients`` readers and over UDP (IEC 61162-450) at 50 Hz, alternating: the daemon
process's CPU time per second of input; the difference is what the output costs the daemon.

Prints a markdown table (docs/guide/outputs.md quotes it); writes nothing.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import pty
import socket
import statistics
import time
from collections.abc import Callable

from benchmarks import _line_daemon
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.nmea0183_net import NetOptions, TcpServer, UdpSender
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState

RATES_HZ = (10.0, 20.0, 50.0)
VALID = Integrity(Verdict.VALID)


def _snapshot(k: int) -> Snapshot:
    return Snapshot(state=DaemonState.ALIGNED, heading_rad=math.radians(100.0 + 0.01 * k), rate_rad_s=1e-3)


def _drive(writer: Nmea0183Writer, seconds: float) -> tuple[float, int]:
    """(% of a core in update + poll, blocks sent) over ``seconds`` of real time."""
    start = time.monotonic()
    cpu = 0.0
    k = sent = 0
    now = start
    while now - start < seconds:
        snap = _snapshot(k)  # the engine's, not the output's
        c0 = time.thread_time()
        writer.update(snap, VALID)
        sent += writer.poll(now) > 0
        cpu += time.thread_time() - c0
        k += 1
        due = writer.next_due_s()
        if due is not None:
            time.sleep(max(0.0, due - time.monotonic()))
        now = time.monotonic()
    return 100.0 * cpu / (now - start), sent


def _readers(address: tuple[str, int], n: int, seconds: float, ready: mp.synchronize.Event) -> None:
    socks = [socket.create_connection(address) for _ in range(n)]
    ready.set()
    end = time.monotonic() + seconds + 2.0
    for s in socks:
        s.settimeout(0.05)
    while time.monotonic() < end:
        for s in socks:
            try:
                if not s.recv(65536):
                    return
            except TimeoutError:
                pass
            except OSError:
                return


def run_udp(rate_hz: float, seconds: float, _clients: int) -> float:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    host, port = rx.getsockname()
    opts = NetOptions(iec61162_450=True, source="HE0001")
    writer = Nmea0183Writer(
        f"udp://{host}:{port}", rate_hz=rate_hz, serial_factory=lambda *a, **k: UdpSender(host, port, opts)
    )
    try:
        pct, sent = _drive(writer, seconds)
    finally:
        writer.close()
        rx.close()
    assert sent >= 0.9 * rate_hz * seconds, sent
    return pct


def run_tcp(rate_hz: float, seconds: float, clients: int) -> float:
    server = TcpServer("127.0.0.1", 0)
    ready = mp.get_context("fork").Event()
    proc = mp.get_context("fork").Process(target=_readers, args=(server.address, clients, seconds, ready))
    proc.start()
    ready.wait(5.0)
    deadline = time.monotonic() + 5.0
    while server.clients < clients and time.monotonic() < deadline:
        server.accept()
        time.sleep(0.01)
    writer = Nmea0183Writer("tcp://", rate_hz=rate_hz, serial_factory=lambda *a, **k: server)
    try:
        pct, sent = _drive(writer, seconds)
        assert server.clients == clients and server.clients_dropped == 0, server.clients
    finally:
        writer.close()
        proc.join(10.0)
    assert sent >= 0.9 * rate_hz * seconds, sent
    return pct


def run_serial(rate_hz: float, seconds: float, _clients: int) -> float:
    """The reference: the serial writer on a pty (38400 Bd), the far end drained by a child."""
    master, slave = pty.openpty()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child drains the pty
        os.close(slave)
        end = time.monotonic() + seconds + 2.0
        while time.monotonic() < end:
            try:
                os.read(master, 65536)
            except OSError:
                break
        os._exit(0)
    os.close(master)
    writer = Nmea0183Writer(os.ttyname(slave), 38400, rate_hz=rate_hz)
    try:
        pct, _ = _drive(writer, seconds)
    finally:
        writer.close()
        os.close(slave)
        os.waitpid(pid, 0)
    return pct


PORTS: dict[str, Callable[[float, float, int], float]] = {
    "serial (pty)": run_serial,
    "udp": run_udp,
    "tcp": run_tcp,
}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0, help="real time per run, s")
    ap.add_argument("--runs", type=int, default=5, help="runs per port and rate (median)")
    ap.add_argument("--clients", type=int, default=5, help="TCP clients reading")
    ap.add_argument("--daemon", action="store_true", help="the whole daemon without / with the output")
    ap.add_argument("--daemon-seconds", type=float, default=10.0, help="s of input measured per daemon run")
    args = ap.parse_args(argv)
    if args.daemon:
        table = "\n[output.nmea0183]\nenabled = true\nrate_hz = 50\n"
        cases = {
            "without": "",
            f"0183 over TCP at 50 Hz, {args.clients} clients": table + 'url = "tcp://127.0.0.1:{tcp_port}"\n',
            "0183 over UDP at 50 Hz (IEC 61162-450)": table + 'url = "{udp}"\niec61162_450 = true\n',
        }
        costs, gaps = _line_daemon.alternate(cases, args.runs, args.daemon_seconds, 4.0, clients=args.clients)
        print("\n".join(_line_daemon.table(costs, "without", gaps)))
        return
    results: dict[tuple[str, float], list[float]] = {}
    for rate in RATES_HZ:
        for _ in range(args.runs):  # alternate the ports within each round
            for name, run in PORTS.items():
                results.setdefault((name, rate), []).append(run(rate, args.seconds, args.clients))
    print(f"% of one core in update + poll (median of {args.runs} x {args.seconds:g} s; min..max)\n")
    print("| port | " + " | ".join(f"{r:g} Hz" for r in RATES_HZ) + " |")
    print("|---|" + "---|" * len(RATES_HZ))
    for name in PORTS:
        cells = []
        for rate in RATES_HZ:
            v = results[(name, rate)]
            cells.append(f"{statistics.median(v):.3f} ({min(v):.3f}..{max(v):.3f})")
        label = f"tcp, {args.clients} clients" if name == "tcp" else name
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
