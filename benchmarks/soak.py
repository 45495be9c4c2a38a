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

``--no-own-frames``: python-can's ``udp_multicast`` delivers every frame a bus sends back to
that bus (its ``receive_own_messages`` is not implemented: False is ignored, True refused),
~22 frames/s of the daemon's own output that SocketCAN never delivers to the sending
socket. With this flag the daemon runs with ``IP_MULTICAST_LOOP`` off on its multicast
sockets (set in the runner, the daemon's code unchanged): its own frames are no longer
looped back to it (nor to any other socket on the host; the soak does not read them), the
rig's 129026 still reach it. The difference is what the rig's artefact costs.

The CPU and the voluntary context switches (wake-ups) of the event loop's thread and of the
daemon's other threads over the measurement are given too (``threads``; a thread that ended
in between is missing there, not in the total).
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
from benchmarks.perf_daemon import CLK_TCK, cpu_s, loadavg, machine, vm

NO_OWN_FRAMES = r"""
import socket
from can.interfaces.udp_multicast import bus as _udp
_create = _udp.GeneralPurposeUdpMulticastBus._create_socket
def _no_loop(self, family):
    sock = _create(self, family)
    if family == socket.AF_INET:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 0)
    else:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 0)
    return sock
_udp.GeneralPurposeUdpMulticastBus._create_socket = _no_loop
"""

MAIN = r"""
import sys
from gyroservice.cli import main
sys.exit(main(sys.argv[1:]))
"""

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


def threads(pid: int) -> dict[int, tuple[float, int]]:
    """(CPU s, voluntary context switches) of each of the process's live threads, by id."""
    out: dict[int, tuple[float, int]] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
            status = (task / "status").read_text()
        except OSError:  # the thread ended
            continue
        rest = stat[stat.rindex(")") + 2 :].split()
        ctx = next(int(x.split()[1]) for x in status.splitlines() if x.startswith("voluntary_ctxt"))
        out[int(task.name)] = ((int(rest[11]) + int(rest[12])) / CLK_TCK, ctx)
    return out


def per_thread(
    pid: int, a: dict[int, tuple[float, int]], b: dict[int, tuple[float, int]], span_s: float
) -> dict:
    """% of a core and wake-ups/s from ``a`` to ``b`` (``span_s`` apart) of the event loop's
    thread (the main one, ``pid``) and of the other threads alive at the end (those started
    in between counted whole)."""
    out = {}
    for name, tids in (("loop", [pid]), ("other threads", [t for t in b if t != pid])):
        cpu = sum(b[t][0] - a.get(t, (0.0, 0))[0] for t in tids if t in b)
        ctx = sum(b[t][1] - a.get(t, (0.0, 0))[1] for t in tids if t in b)
        out[name] = {
            "cpu_pct_core": round(100.0 * cpu / span_s, 2),
            "wakeups_per_s": round(ctx / span_s, 1),
            "threads": len([t for t in tids if t in b]),
            "started": len([t for t in tids if t in b and t not in a]),
        }
    return out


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
    duration_s: float,
    warmup_s: float,
    sample_s: float,
    src: str | None,
    tm_dir: str | None,
    own_frames: bool = True,
) -> dict[str, Any]:
    runner = env = None
    prelude = "" if own_frames else NO_OWN_FRAMES
    if tm_dir:
        Path(tm_dir).mkdir(parents=True, exist_ok=True)
        prelude += TRACEMALLOC_RUNNER
        env = {"SOAK_TM_DIR": str(Path(tm_dir).resolve()), "SOAK_TM_PERIOD_S": str(sample_s)}
    if prelude:
        runner = ["-c", prelude + MAIN]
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
        th0: tuple[float, dict[int, tuple[float, int]]] | None = None
        while True:
            t = time.monotonic() - t0
            samples.append((t, cpu_s(rig.p.pid), vm(rig.p.pid)["VmRSS"]))
            if th0 is None and t >= warmup_s - 1e-6:
                th0 = (t, threads(rig.p.pid))
            if t >= warmup_s + duration_s:
                break
            # samples at 0, at the end of the warm-up, then every sample_s to the end
            if t < warmup_s:
                t_next = warmup_s
            else:
                k = 1 + int((t - warmup_s) // sample_s)
                t_next = min(warmup_s + sample_s * k, warmup_s + duration_s)
            time.sleep(max(0.01, t_next - t))
            if rig.p.poll() is not None:
                raise RuntimeError(f"daemon exited with {rig.p.returncode}: {rig.log_tail()}")
        th1 = threads(rig.p.pid)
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
            "own_frames_looped_back": own_frames,
            "threads": per_thread(rig.p.pid, th0[1], th1, samples[-1][0] - th0[0]) if th0 else None,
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
    ap.add_argument(
        "--no-own-frames",
        action="store_true",
        help="the daemon's own frames not looped back to it by udp_multicast (as on SocketCAN)",
    )
    ap.add_argument("--json", help="write the result here")
    a = ap.parse_args(argv)
    src = str(Path(a.src).resolve()) if a.src else None
    res: dict[str, Any] = {"machine": machine(), "src": src or "installed"}
    res["soak"] = s = soak(a.duration, a.warmup, a.sample, src, a.tracemalloc, not a.no_own_frames)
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
