"""127250/127251 send-interval jitter of the live daemon (R-INTEROP).

Run:  .venv/bin/python -m benchmarks.n2k_jitter [--seconds 60] [--exe /path/to/gyroservice]

``gyroservice run`` as a subprocess (``perf_daemon.Daemon``) reads simulated KVH 1750
Format A frames from a pty, written here at real time (200 Hz, 5 s alignment), and
publishes on a python-can ``virtual`` bus with ``[output.nmea2000] log``: the candump log
stamps every frame with ``time.time()`` right after its ``bus.send``. Once ALIGNED,
``--seconds`` of frames are kept; reported per PGN: mean interval, the jitter
|interval - 100 ms| (max, p99, p50) and the share of intervals off by more than 1 ms.
``--exe`` runs another build (e.g. main's venv, for the numbers before the change);
``--nice N`` runs the daemon at that nice value (negative needs root; the unit's
``Nice=`` does the same): on a loaded machine the remaining jitter is the daemon waiting
for a CPU, which priority removes and the schedule cannot.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from benchmarks.perf_daemon import EXE, Daemon, Port, blocks, config, profile
from gyroservice.output.candump import CandumpReader
from gyroservice.sim.stream import emit
from gyroservice.wire import nmea2000 as n2k
from tests.helpers.harness import PtyLink

RATE_HZ = 200.0
PERIOD_S = 0.1


def jitter_report(stamps_s: list[float]) -> dict[str, float]:
    iv = np.diff(np.asarray(stamps_s))
    jit_ms = np.abs(iv - PERIOD_S) * 1e3
    return {
        "n": int(iv.size),
        "mean_ms": float(iv.mean() * 1e3),
        "max_ms": float(jit_ms.max()),
        "p99_ms": float(np.percentile(jit_ms, 99)),
        "p50_ms": float(np.percentile(jit_ms, 50)),
        "over_1ms_pct": float(100.0 * np.mean(jit_ms > 1.0)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--exe", help="gyroservice console script to run (default: this checkout)")
    ap.add_argument("--nice", type=int, help="run the daemon at this nice value")
    args = ap.parse_args(argv)
    cmd = [args.exe] if args.exe else EXE
    if args.nice is not None:
        cmd = ["nice", "-n", str(args.nice), *cmd]
    with tempfile.TemporaryDirectory(prefix="jit") as tmp:
        d = Path(tmp)
        link = PtyLink(str(d / "tty"))
        n2k_log = d / "n2k.log"
        cfg = config(
            d,
            rate=RATE_HZ,
            url=link.path,
            channel=f"jitter-{uuid.uuid4().hex[:8]}",
            duration_s=5.0,
            n2k_log=n2k_log,
        )
        stop = threading.Event()
        data = blocks(profile(), RATE_HZ, args.seconds + 60.0, block_s=0.1)
        daemon = Daemon(cmd, cfg, str(d / "status.sock"), d / "daemon.log")
        tx = threading.Thread(
            target=lambda: emit(data, "kvh1750", RATE_HZ, port=Port(link), speed=1.0, stop=stop), daemon=True
        )
        tx.start()
        try:
            daemon.wait(lambda st: st["state"] == "ALIGNED", timeout_s=60.0)
            t_from = time.time() + 1.0  # past the send_fix_now() restart of the grid at alignment
            time.sleep(1.0 + args.seconds)
        finally:
            stop.set()
            daemon.stop()
            tx.join(5.0)
            link.close()
        stamps: dict[int, list[float]] = {n2k.PGN_VESSEL_HEADING: [], n2k.PGN_RATE_OF_TURN: []}
        for msg in CandumpReader(n2k_log):
            pgn = n2k.parse_can_id(msg.arbitration_id).pgn
            if pgn in stamps and t_from <= msg.timestamp <= t_from + args.seconds:
                stamps[pgn].append(msg.timestamp)
    build = (args.exe or "this checkout") + ("" if args.nice is None else f", nice {args.nice}")
    with open("/proc/loadavg") as f:
        print(f"load average at the end: {f.read().split()[0]} on {os.cpu_count()} CPUs")
    for pgn, ts in stamps.items():
        r = jitter_report(ts)
        print(
            f"{pgn} [{build}] {r['n']} intervals over {args.seconds:.0f} s: mean {r['mean_ms']:.3f} ms, "
            f"jitter max {r['max_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, p50 {r['p50_ms']:.3f} ms, "
            f"{r['over_1ms_pct']:.1f} % of intervals off by > 1 ms"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
