"""Soak: the live daemon for an hour at 1 kHz with navigation and steady aiding; its CPU and
whether its memory grows.

    python -m benchmarks.soak [--duration 3600] [--warmup 300] [--src DIR] [--json FILE]
                              [--tracemalloc DIR]

The rig of :mod:`benchmarks.aiding_flood` (``gyroservice run`` as a subprocess, KVH 1750
Format A at 1 kHz into a pty, a 10 s differential alignment, navigation on, NMEA 2000 on
python-can's ``udp_multicast``, sd_notify with a 1 s watchdog), aided as a ship's GNSS does:
10 Hz of 129026 (SOG 0, COG 0 true) and 1 Hz of RMC + GGA (115200 Bd). Every ``--sample``
seconds (60) the daemon's CPU time (``/proc/PID/stat``) and VmRSS are sampled; after
``--warmup`` s the CPU is given as % of one core and the RSS growth as the slope of a
least-squares line through the samples (MiB per hour) and as last minus first.

``--tracemalloc DIR``: the daemon runs with ``tracemalloc`` (10 frames) and dumps a snapshot
into DIR at every sample; at the end the allocation sites that grew most between the first
snapshot after the warm-up and the last are printed (tracemalloc costs CPU: not for the CPU
figure).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.aiding_flood import ALIGN_S, Rig, n2k_sender, rmc_gga
from benchmarks.perf_daemon import cpu_s, loadavg, machine, vm

TRACEMALLOC_RUNNER = r"""
import os, sys, threading, time, tracemalloc
tracemalloc.start(10)
out, period = os.environ["SOAK_TM_DIR"], float(os.environ["SOAK_TM_PERIOD_S"])
def dump():
    k = 0
    while True:
        time.sleep(period)
        tracemalloc.take_snapshot().dump(os.path.join(out, f"snap-{k:04d}.tm"))
        k += 1
threading.Thread(target=dump, name="tracemalloc", daemon=True).start()
from gyroservice.cli import main
sys.exit(main(sys.argv[1:]))
"""


def nmea_1hz(rig: Rig, stop: threading.Event) -> threading.Thread:
    def run() -> None:
        t_next = time.monotonic()
        while not stop.is_set():
            try:
                rig.gnss.write(rmc_gga(time.time()))
            except OSError:
                pass
            t_next += 1.0
            stop.wait(max(0.0, t_next - time.monotonic()))

    th = threading.Thread(target=run, name="nmea0183-1hz", daemon=True)
    th.start()
    return th


def grew(tm_dir: Path, first: int, top: int = 15) -> list[str]:
    snaps = sorted(tm_dir.glob("snap-*.tm"))
    if len(snaps) <= first + 1:
        return []
    a = tracemalloc.Snapshot.load(str(snaps[first]))
    b = tracemalloc.Snapshot.load(str(snaps[-1]))
    filt = [
        tracemalloc.Filter(False, tracemalloc.__file__),
        tracemalloc.Filter(False, "<frozen importlib._bootstrap*>"),
    ]
    stats = b.filter_traces(filt).compare_to(a.filter_traces(filt), "traceback")
    out = []
    for st in stats[:top]:
        frames = " <- ".join(f"{Path(f.filename).name}:{f.lineno}" for f in list(st.traceback)[::-1][:5])
        out.append(f"{st.size_diff / 1024:+9.1f} KiB {st.count_diff:+7d} blocks  {frames}")
    return out


def soak(
    duration_s: float, warmup_s: float, sample_s: float, src: str | None, tm_dir: str | None
) -> dict[str, Any]:
    runner = env = None
    if tm_dir:
        Path(tm_dir).mkdir(parents=True, exist_ok=True)
        runner = ["-c", TRACEMALLOC_RUNNER]
        env = {"SOAK_TM_DIR": str(Path(tm_dir).resolve()), "SOAK_TM_PERIOD_S": str(sample_s)}
    rig = Rig(src, total_s=ALIGN_S + warmup_s + duration_s + 300.0, runner=runner, env=env)
    try:
        rig.wait(lambda s: s["connected"] and s["aiding"]["nmea2000"]["connected"])
        rig.start_imu()
        rig.wait(lambda s: s["heading_deg"] is not None, timeout_s=ALIGN_S + 60.0)
        stop = threading.Event()
        n2k = n2k_sender(rig.bus, 10.0, stop)
        n2k.start()
        nmea = nmea_1hz(rig, stop)
        t0 = time.monotonic()
        samples: list[tuple[float, float, float]] = []  # (s since start, CPU s, VmRSS MiB)
        load0 = loadavg()
        while True:
            t = time.monotonic() - t0
            samples.append((t, cpu_s(rig.p.pid), vm(rig.p.pid)["VmRSS"]))
            if t >= warmup_s + duration_s:
                break
            time.sleep(min(sample_s, warmup_s + duration_s - t) or 0.01)
            if rig.p.poll() is not None:
                raise RuntimeError(f"daemon exited with {rig.p.returncode}: {rig.log_tail()}")
        st = rig.status()
        ev = rig.events()
        term_s = rig.terminate()
        stop.set()
        n2k.join(2.0)
        nmea.join(2.0)
        arr = np.asarray(samples)
        keep = arr[arr[:, 0] >= warmup_s - 1e-6]
        if len(keep) < 2:
            keep = arr[-2:]
        cpu_pct = 100.0 * (keep[-1, 1] - keep[0, 1]) / (keep[-1, 0] - keep[0, 0])
        hours = (keep[:, 0] - keep[0, 0]) / 3600.0
        slope = float(np.polyfit(hours, keep[:, 2], 1)[0]) if len(keep) >= 3 else float("nan")
        a = st["aiding"]
        first_snap = max(0, int(round(warmup_s / sample_s)) - 1)
        return {
            "duration_s": duration_s,
            "warmup_s": warmup_s,
            "samples": len(samples),
            "cpu_pct_core": round(float(cpu_pct), 2),
            "rss_mib_first_last": [round(float(keep[0, 2]), 2), round(float(keep[-1, 2]), 2)],
            "rss_growth_mib": round(float(keep[-1, 2] - keep[0, 2]), 3),
            "rss_slope_mib_per_h": round(slope, 3),
            "rss_series_mib": [round(float(x), 2) for x in arr[:, 2]],
            "state": st["state"],
            "restarts": st["restarts"],
            "events": ev,
            "n2k_hz_sent": round(n2k.rate, 2),
            "aiding_nmea2000": {k: v for k, v in a["nmea2000"].items() if k != "error"},
            "aiding_nmea0183": {k: v for k, v in a["nmea0183"].items() if k != "error"},
            "sigterm_exit_s": None if term_s is None else round(term_s, 3),
            "exit_code": rig.p.returncode,
            "load": f"{load0} / {loadavg()}",
            "tracemalloc_grew": grew(Path(tm_dir), first_snap) if tm_dir else None,
        }
    finally:
        rig.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--duration", type=float, default=3600.0, help="seconds measured after the warm-up (3600)"
    )
    ap.add_argument("--warmup", type=float, default=300.0, help="seconds before the measurement (300)")
    ap.add_argument("--sample", type=float, default=60.0, help="seconds between samples (60)")
    ap.add_argument("--src", help="a checkout whose gyroservice the daemon runs (PYTHONPATH)")
    ap.add_argument("--tracemalloc", metavar="DIR", help="snapshots of the daemon's allocations into DIR")
    ap.add_argument("--json", help="write the result here")
    a = ap.parse_args(argv)
    src = str(Path(a.src).resolve()) if a.src else None
    res: dict[str, Any] = {"machine": machine(), "src": src or "installed"}
    res["soak"] = s = soak(a.duration, a.warmup, a.sample, src, a.tracemalloc)
    res["verdict"] = {
        "CPU <= 5 % of a core": s["cpu_pct_core"] <= 5.0,
        "RSS growth <= 1 MB over the hour": s["rss_slope_mib_per_h"] * 1.048576 <= 1.0,
    }
    print(json.dumps(res, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
