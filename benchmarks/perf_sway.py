"""Cost of method ``sway`` in the daemon (R-SWAY): live CPU at 1 kHz, ``replay`` of 1 h
of swaying KVH 1750 delta-angle frames at 1 kHz, and RSS over that hour.

Run:  .venv/bin/python -m benchmarks.perf_sway                 (everything, ~10 min)
      .venv/bin/python -m benchmarks.perf_sway replay --replay-reps 3 --still-log generate
      (--navigation on: with the navigator, the shipped default; --log FILE: reuse a swaying log)

The methods are those of ``benchmarks/perf_daemon.py`` (whose helpers this uses), with
swaying data: the ``quay`` trajectory (gyroservice.sim.trajectory) about perf_daemon's
pose, the ``kvh1750`` profile's noise, frames with ``gyro_output = "delta"``, and
``[alignment] method = "sway"``. The stationarity gate is loosened (LOOSE_GATE) until the
monitor has a SWAYING verdict: with the shipped limits every swaying window is MOVING.
The numbers go into docs/reports/perf.md by hand (this prints them).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import perf_daemon as pd
from gyroservice.sim import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

DELTA = {"format": "A", "gyro_output": "delta"}
EXTRA = 'gyro_output = "delta"\n\n[stationarity]\nmax_rate_dps = 20.0\nmax_vibration_mg = 300.0\n'


def sway_blocks(cfg_profile, rate, seconds, seed=1, block_s=1.0):
    p = pd.pose()
    traj = Trajectory(p.site, p.roll_rad, p.pitch_rad, p.yaw_rad, named_motion("quay"))
    return simulate_trajectory(
        traj, ImuErrors.from_profile(cfg_profile, None), rate, seconds, seed=seed, block_s=block_s
    )


def gen_log(path, rate=1000.0, seconds=3600.0):
    enc = pd.make_driver("kvh1750", rate, DELTA)
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        for b in sway_blocks(pd.profile(), rate, seconds, seed=3, block_s=60.0):
            f.write(enc.encode(b))
    return time.perf_counter() - t0


def timed(cmd, workdir):
    """Wall s, CPU s (user + system) and peak RSS (MiB) of ``cmd`` as a whole process.
    The peak RSS comes from /usr/bin/time: a child's own ru_maxrss starts from the
    forking parent's RSS (Linux carries it over at exec), which here holds the 1 h log's
    generator."""
    rss_file = workdir / "maxrss.txt"
    wrap = ["/usr/bin/time", "-f", "%M", "-o", str(rss_file)] if os.path.exists("/usr/bin/time") else []
    t0 = time.perf_counter()
    p = subprocess.Popen(wrap + cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = p.communicate()
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}: {err.decode()[-2000:]}")
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    rss = int(rss_file.read_text().split()[-1]) / 1024.0 if wrap else float("nan")
    return dt, ru, rss, json.loads(out.decode())


#: R-SWAY's replay target is for the method itself: navigation mode (on by default since
#: it came) runs the navigator on every window as well (``--navigation on`` measures that)
NAV_OFF = "\n[navigation]\nenabled = false\n"


def bench_replay(reps, log, workdir, rate=1000.0, navigation=False, still_log=None):
    """``still_log``: a still-base log replayed with ``differential`` (navigation off) between
    the swaying runs, as the reference on a shared machine."""
    cfg = pd.config(
        workdir,
        rate=rate,
        url=str(log),
        channel="unused",
        duration_s=60.0,
        transport="file",
        method="sway",
        name="replay-sway.toml",
        extra_toml=EXTRA + ("" if navigation else NAV_OFF),
    )
    ref_cfg = None
    if still_log is not None:
        ref_cfg = pd.config(
            workdir,
            rate=rate,
            url=str(still_log),
            channel="unused",
            duration_s=60.0,
            transport="file",
            name="replay-still.toml",
            extra_toml=NAV_OFF,
        )
    out = workdir / "replay_n2k.log"
    res = {"batch": [], "batch_nopub": [], "still_reference": []}
    for _ in range(reps):
        runs = [("batch", cfg, ["--out", str(out)]), ("batch_nopub", cfg, ["--no-publish"])]
        if ref_cfg is not None:
            runs.insert(1, ("still_reference", ref_cfg, ["--out", str(out)]))
        for key, c, extra in runs:
            if out.exists():
                out.unlink()
            load0 = pd.loadavg()
            ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            dt, ru, rss, j = timed(
                pd.EXE
                + ["replay", str(still_log if key == "still_reference" else log), "--config", str(c)]
                + extra,
                workdir,
            )
            cpu = ru.ru_utime + ru.ru_stime - ru0.ru_utime - ru0.ru_stime
            res[key].append(
                {
                    "wall_s": dt,
                    "cpu_s": cpu,
                    "rss_mib": rss,
                    "samples": j["samples"],
                    "state": j["state"],
                    "frames_sent": j.get("nmea2000_frames_sent"),
                    "load": load0 + " / " + pd.loadavg(),
                }
            )
            print(f"replay sway {key}: {res[key][-1]}", flush=True)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", nargs="*", default=["live", "replay", "rss"])
    ap.add_argument("--reps", type=int, default=1, help="live repetitions")
    ap.add_argument("--seconds", type=float, default=30.0, help="live: measured seconds of input per run")
    ap.add_argument(
        "--warmup",
        type=float,
        default=25.0,
        help="live: seconds of input before measuring (sway's fine filter starts after coarse_s = 20 s)",
    )
    ap.add_argument("--replay-reps", type=int, default=2)
    ap.add_argument("--json", default=None, help="dump the raw results here")
    ap.add_argument(
        "--navigation",
        choices=("off", "on"),
        default="off",
        help="replay with [navigation] enabled (default off: the method's own cost, R-SWAY)",
    )
    ap.add_argument(
        "--log",
        default=None,
        help="replay this swaying log (made by an earlier run) instead of generating it",
    )
    ap.add_argument(
        "--still-log",
        default=None,
        help="a still-base KVH 1750 log (perf_daemon.gen_log) replayed "
        "with differential between the swaying runs as the reference; 'generate' makes one",
    )
    a = ap.parse_args(argv)
    res = {"machine": pd.machine(), "live": [], "replay": None, "rss": None}
    print(f"machine: {res['machine']}; load {pd.loadavg()}", flush=True)
    if "live" in a.what:
        for _ in range(a.reps):
            x = pd.live_once(
                "batch",
                1000.0,
                a.seconds,
                a.warmup,
                method="sway",
                extra_toml=EXTRA,
                source=sway_blocks,
                emit_options=DELTA,
            )
            print(
                f"live sway 1 kHz: {100 * x['frac']:.2f} % of a core ({x['cpu_s']:.2f} CPU-s / "
                f"{x['data_s']:.1f} s data, state {x['state']}, load {x['load']})",
                flush=True,
            )
            res["live"].append(x)
    if "replay" in a.what or "rss" in a.what:

        def link_log(path: Path) -> float:
            path.symlink_to(Path(a.log).resolve())
            return 0.0  # seconds spent generating: none

        gen = link_log if a.log else gen_log
        with pd.generated_log(gen, "kvh_sway_1h_1khz.bin", prefix="gsperf-sway-") as (work, log):
            still = a.still_log
            if still == "generate":
                still = work / "kvh_still_1h_1khz.bin"
                print(f"generated still log in {pd.gen_log(still):.1f} s", flush=True)
            if "replay" in a.what:
                res["replay"] = bench_replay(
                    a.replay_reps, log, work, navigation=a.navigation == "on", still_log=still
                )
            if "rss" in a.what:
                res["rss"] = pd.bench_rss(
                    log, work, copies=1, marks_s=(600.0,), method="sway", extra_toml=EXTRA
                )
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=str))
    walls = [r["wall_s"] for r in (res["replay"] or {}).get("batch", [])]
    if walls:
        med = float(np.median(walls))
        cpu = float(np.median([r["cpu_s"] for r in res["replay"]["batch"]]))
        print(
            f"replay 1 h with NMEA 2000 to --out: median {med:.2f} s wall = {3600 / med:.0f}x real time; "
            f"CPU {cpu:.2f} s = {3600 / cpu:.0f}x"
        )
        ref = [r["cpu_s"] for r in res["replay"]["still_reference"]]
        if ref:
            print(f"still-base reference (differential, navigation off): CPU {np.median(ref):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
