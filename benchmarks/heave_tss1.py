"""What the heave filter and the TSS1 output cost, and how close the heave is to the truth.

* TSS1 at 100 Hz (and 10, 50): the writer driven as the daemon drives it (a new snapshot
  at each read, ``--update-hz`` 10 as the daemon's 0.1 s reads; a poll at each due time,
  sleeping in between) to a local UDP receiver; the cost is the CPU time of the thread
  inside ``update`` + ``poll`` (the sendto included) over the run's wall time, % of one
  core. Median of ``--runs``. ``--worst``: also a new snapshot at every poll.
* The daemon's poll task (``Outputs.poll_task``: asyncio's wake-ups, the line sender's
  thread for TSS1) with the 0183 writer at 20 Hz, without and with TSS1 at 100 Hz: the
  process's CPU time over the wall time; the difference is what TSS1 at 100 Hz costs there.
* ``--daemon``: the whole daemon (``gyroservice run`` at 1 kHz input, benchmarks/_line_daemon.py)
  without and with TSS1 at 100 Hz over UDP, alternating: the daemon process's CPU time per
  second of input; the difference is what TSS1 at 100 Hz costs the daemon.
* The heave filter at 100 Hz in the daemon's reads (``--read`` samples each): CPU time of
  ``HeaveFilter.process`` per second of data, % of one core. Median of ``--runs``.
* With ``--plot PNG``: a hull rolling and pitching on a random 5-20 s swell, the reference
  point 5 m from the IMU, FOG-class noise (python-ins truth, tests/helpers/heave_truth.py),
  through the filter; the heave against the truth once settled, and the RMS error.

    .venv/bin/python -m benchmarks.heave_tss1 [--seconds 3] [--runs 5] [--plot docs/guide/heave.png]
    .venv/bin/python -m benchmarks.heave_tss1 --daemon [--runs 5] [--daemon-seconds 10]

Prints a markdown table (docs/guide/outputs.md quotes it); writes only the plot.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
import signal
import socket
import statistics
import time

import numpy as np

from benchmarks import _line_daemon
from gyroservice.daemon.outputs import Outputs
from gyroservice.earth import Site
from gyroservice.engine.heave import HeaveFilter, HeaveOptions
from gyroservice.engine.mounting import Mounting
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.base import Output
from gyroservice.output.nmea0183_net import NetOptions, port_factory
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.output.tss1 import Tss1Options, tss1_writer
from gyroservice.snapshot import Motion, Snapshot
from gyroservice.state import DaemonState

VALID = Integrity(Verdict.VALID)
TSS1_TOML = '\n[output.tss1]\nenabled = true\nurl = "{udp}"\nrate_hz = 100\n'


def _snapshot(k: int) -> Snapshot:
    m = Motion(0.5 * math.sin(0.01 * k), 0.1, 0.0, 0.0, 0.2, 0.1, settled=True)
    return Snapshot(
        DaemonState.ALIGNED, heading_rad=1.0, roll_rad=0.03 * math.sin(0.007 * k), pitch_rad=-0.01, motion=m
    )


def tss1_cost(
    rate_hz: float, seconds: float, nmea0183: bool = False, update_hz: float | None = 10.0
) -> tuple[float, int]:
    """(% of a core, records sent) of TSS1 over UDP at ``rate_hz`` for ``seconds``, a new
    snapshot every ``1 / update_hz`` s (None: at every poll, the worst case); ``nmea0183``:
    the 0183 writer's THS+HDT+ROT instead, on the same port (the reference: what an output
    already in the daemon costs at the same rate on this machine)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    port = rx.getsockname()[1]
    url = f"udp://127.0.0.1:{port}"
    writer = (
        Nmea0183Writer(url, rate_hz=rate_hz, serial_factory=port_factory(NetOptions()))
        if nmea0183
        else tss1_writer(Tss1Options(enabled=True, url=url, rate_hz=rate_hz))
    )
    start = now = next_update_s = time.monotonic()
    cpu = 0.0
    k = sent = 0
    try:
        while now - start < seconds:
            snap = None
            if update_hz is None or now >= next_update_s:
                snap = _snapshot(k)
                next_update_s += 0.0 if update_hz is None else 1.0 / update_hz
            c0 = time.thread_time()
            if snap is not None:
                writer.update(snap, VALID)
            sent += writer.poll(now) > 0
            cpu += time.thread_time() - c0
            k += 1
            while True:  # drain the receiver (its CPU is not counted)
                try:
                    rx.recv(4096)
                except BlockingIOError:
                    break
            due = writer.next_due_s()
            if due is not None:
                time.sleep(max(0.0, due - time.monotonic()))
            now = time.monotonic()
    finally:
        writer.close()
        rx.close()
    return 100.0 * cpu / (now - start), sent


def poll_task_cost(tss1_hz: float | None, seconds: float, update_hz: float = 10.0) -> float:
    """% of a core of the daemon's poll task (:meth:`Outputs.poll_task`, asyncio's wake-ups
    and the line sender's thread included) with the 0183 writer over UDP at 20 Hz and TSS1
    over UDP at ``tss1_hz`` (None: no TSS1), a new snapshot every ``1 / update_hz`` s: this
    process's CPU time (every thread) over the run's wall time (the receiver drains in a
    child process, not counted)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    url = f"udp://127.0.0.1:{rx.getsockname()[1]}"
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child drains the receiver until killed
        while True:
            rx.recv(4096)
    rx.close()

    sections: dict[str, Output] = {
        "output.nmea0183": Nmea0183Writer(url, rate_hz=20.0, serial_factory=port_factory(NetOptions()))
    }
    if tss1_hz is not None:
        sections["output.tss1"] = tss1_writer(Tss1Options(enabled=True, url=url, rate_hz=tss1_hz))
    outputs = Outputs()
    outputs._by_section = sections  # the built outputs, without a config file
    outputs.integrity = VALID
    k = 0
    next_update_s = -math.inf

    def on_tick(now_s: float) -> None:
        nonlocal k, next_update_s
        if now_s >= next_update_s:
            outputs.update(_snapshot(k))
            k += 1
            next_update_s = now_s + 1.0 / update_hz

    async def run() -> float:
        task = asyncio.create_task(outputs.poll_task(1.0, 10.0, on_tick))
        await asyncio.sleep(0.2)  # warmed up
        w0, c0 = time.monotonic(), time.process_time()
        await asyncio.sleep(seconds)
        cost = 100.0 * (time.process_time() - c0) / (time.monotonic() - w0)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return cost

    try:
        return asyncio.run(run())
    finally:
        outputs.close()
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


def send_floor(rate_hz: float, seconds: float) -> float:
    """% of a core of one bare 27-byte UDP send at ``rate_hz``, timed as the writers are:
    what the syscall alone costs on this machine."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setblocking(False)
    address = rx.getsockname()
    payload = b":000000  0000u 0150 -0070\r\n"
    start = now = next_s = time.monotonic()
    cpu = 0.0
    try:
        while now - start < seconds:
            c0 = time.thread_time()
            tx.sendto(payload, address)
            cpu += time.thread_time() - c0
            with contextlib.suppress(BlockingIOError):
                rx.recv(4096)
            next_s += 1.0 / rate_hz
            time.sleep(max(0.0, next_s - time.monotonic()))
            now = time.monotonic()
    finally:
        tx.close()
        rx.close()
    return 100.0 * cpu / (now - start)


def filter_cost(read: int, seconds: float, rate_hz: float = 100.0) -> float:
    """% of a core of the heave filter over ``seconds`` of 100 Hz data in reads of ``read``."""
    rng = np.random.default_rng(1)
    n = int(seconds * rate_hz)
    f = np.tile([0.0, 0.0, -9.81], (n, 1)) + 0.01 * rng.standard_normal((n, 3))
    w = 0.01 * rng.standard_normal((n, 3))
    hf = HeaveFilter(
        rate_hz, HeaveOptions(), Mounting.from_deg(0, 0, 0, (3.0, 4.0, 0.0)), Site.from_deg(45, 7)
    )
    C = np.eye(3)
    c0 = time.process_time()
    for k in range(0, n, read):
        hf.process(f[k : k + read], w[k : k + read], C)
    return 100.0 * (time.process_time() - c0) / seconds


def plot(path: str) -> dict[str, float]:
    """The random-swell case through the filter, its plot at ``path``; the RMS numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tests.helpers.heave_truth import ARM_V_M, LAT_DEG, LON_DEG, RATE, hull, swell

    duration_s = 1200.0
    t_grid = np.arange(int(duration_s * RATE) + 1) / RATE
    h = swell(np.random.default_rng(7), t_grid, 0.6, (5.0, 20.0))
    t, truth, g, a, C = hull(duration_s, lambda tt: np.interp(tt, t_grid, h), seed=3)
    hf = HeaveFilter(
        RATE, HeaveOptions(), Mounting.from_deg(0, 0, 0, ARM_V_M), Site.from_deg(LAT_DEG, LON_DEG)
    )
    blocks = [hf.process(a[i : i + 10], g[i : i + 10], C[i]) for i in range(0, len(a), 10)]
    heave = np.concatenate([b.heave_m for b in blocks])
    after = t > hf.settle_s
    err = heave[after] - truth["heave_m"][after]
    out = {
        "settle_s": hf.settle_s,
        "rms_truth_m": float(np.sqrt(np.mean(truth["heave_m"][after] ** 2))),
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "max_error_m": float(np.max(np.abs(err))),
    }
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 4.6), sharex=True, dpi=90)
    sel = (t > hf.settle_s) & (t < hf.settle_s + 120.0)
    ax1.plot(t[sel], truth["heave_m"][sel], "k-", lw=1.2, label="truth (python-ins)")
    ax1.plot(t[sel], heave[sel], "C1--", lw=1.0, label="heave filter")
    ax1.set_ylabel("heave, m (up)")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(
        f"random 5-20 s swell, reference point 5 m from the IMU; RMS error {100 * out['rms_error_m']:.1f} cm"
        f" of {100 * out['rms_truth_m']:.0f} cm",
        fontsize=9,
    )
    ax2.plot(t[sel], 100 * (heave[sel] - truth["heave_m"][sel]), "C3-", lw=0.8)
    ax2.set_ylabel("error, cm")
    ax2.set_xlabel(f"time, s (settled from {hf.settle_s:.0f} s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--read", type=int, default=10, help="samples a daemon read (100 Hz)")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--update-hz", type=float, default=10.0, help="snapshots a second (the daemon's reads)")
    p.add_argument("--worst", action="store_true", help="also TSS1 at 100 Hz with a new snapshot every poll")
    p.add_argument("--daemon", action="store_true", help="the whole daemon without / with TSS1 100 Hz")
    p.add_argument("--daemon-seconds", type=float, default=10.0, help="s of input measured per daemon run")
    args = p.parse_args()
    if args.daemon:
        cases = {"without": "", "TSS1 over UDP at 100 Hz": TSS1_TOML}
        warmup_s = _line_daemon.TSS1_WARMUP_S  # the records flow from the first alignment
        costs, gaps = _line_daemon.alternate(cases, args.runs, args.daemon_seconds, warmup_s)
        print("\n".join(_line_daemon.table(costs, "without", gaps)))
        return
    cases: list[tuple[str, float, bool, float | None]] = [
        (f"TSS1 over UDP at {rate:g} Hz", rate, False, args.update_hz) for rate in (10.0, 50.0, 100.0)
    ]
    if args.worst:
        cases.append(("TSS1 over UDP at 100 Hz, a new snapshot every poll", 100.0, False, None))
    cases += [
        (f"0183 THS+HDT+ROT over UDP at {rate:g} Hz", rate, True, args.update_hz) for rate in (10.0, 20.0)
    ]
    results: list[list[tuple[float, int]]] = [[] for _ in cases]
    for _ in range(args.runs):  # alternating: one run of every case, then the next round
        for i, (_, rate, nmea0183, update_hz) in enumerate(cases):
            results[i].append(tss1_cost(rate, args.seconds, nmea0183, update_hz))
    task: list[list[float]] = [[], []]
    for _ in range(args.runs):
        task[0].append(poll_task_cost(None, args.seconds, args.update_hz))
        task[1].append(poll_task_cost(100.0, args.seconds, args.update_hz))
    rows = []
    for (label, *_), runs in zip(cases, results, strict=True):
        costs = sorted(r[0] for r in runs)
        sent = statistics.median(r[1] for r in runs) / args.seconds
        rows.append(
            (label, statistics.median(costs), f"{costs[0]:.3f}..{costs[-1]:.3f}; {sent:.0f} blocks/s")
        )
    for label, runs in (
        ("the daemon's poll task, 0183 at 20 Hz", task[0]),
        ("the daemon's poll task, 0183 at 20 Hz and TSS1 at 100 Hz", task[1]),
    ):
        costs = sorted(runs)
        rows.append((label, statistics.median(costs), f"{costs[0]:.3f}..{costs[-1]:.3f}"))
    floor = sorted(send_floor(100.0, args.seconds) for _ in range(args.runs))
    rows.append(("a bare UDP send at 100 Hz (the syscall's floor)", statistics.median(floor), ""))
    for read in sorted({1, args.read}):
        runs = sorted(filter_cost(read, max(args.seconds, 10.0)) for _ in range(args.runs))
        rows.append(
            (
                f"heave filter, 100 Hz in reads of {read}",
                statistics.median(runs),
                f"{runs[0]:.3f}..{runs[-1]:.3f}",
            )
        )
    print("| what | % of a core (median) | range; rate |")
    print("|---|---|---|")
    for what, cost, note in rows:
        print(f"| {what} | {cost:.3f} | {note} |")
    if args.plot:
        numbers = plot(args.plot)
        print()
        print(", ".join(f"{k} = {v:.4g}" for k, v in numbers.items()))


if __name__ == "__main__":
    main()
