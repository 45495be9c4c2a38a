"""Cost of navigation mode in the daemon (R-NAV): live CPU at 1 kHz, ``replay`` of 1 h
of moving KVH 1750 frames at 1 kHz, and RSS over that hour.

Run:  .venv/bin/python -m benchmarks.perf_nav                 (everything, ~10 min)
      .venv/bin/python -m benchmarks.perf_nav replay --replay-reps 2

The methods are those of ``benchmarks/perf_daemon.py`` (whose helpers this uses), with
moving data: ``STILL_S`` still (the alignment, method ``auto`` as shipped), then the
project's trajectory simulator with a hull that turns and surges all the time (yaw
+-60 deg over 240 s, surge +-400 m over 500 s: up to 5 m/s and 1.6 deg/s, roll 3 deg /
10 s, pitch 1 deg / 6.7 s) and the ``kvh1750`` profile's noise, so that every window after
the alignment goes to the navigator as moving. The numbers go into docs/reports/perf.md by hand
(this prints them).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import perf_daemon as pd
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors
from gyroservice.sim.trajectory import Motion, Sinusoid, Trajectory, simulate_trajectory

STILL_S = 75.0  # > the 60 s alignment of perf_daemon.bench_rss's config
UNDER_WAY = Motion(
    roll=(Sinusoid(np.radians(3.0), 10.0, 0.0),),
    pitch=(Sinusoid(np.radians(1.0), 6.7, 0.7),),
    yaw=(Sinusoid(np.radians(60.0), 240.0, np.pi / 2),),
    surge=(Sinusoid(400.0, 500.0, np.pi / 2),),
)


def moving_blocks(cfg_profile, rate, seconds, seed=1, block_s=1.0):
    """Still for STILL_S, then under way (UNDER_WAY, time shifted)."""
    yield from pd.blocks(cfg_profile, rate, min(STILL_S, seconds), seed=seed, block_s=block_s)
    if seconds <= STILL_S:
        return
    p = pd.pose()
    traj = Trajectory(p.site, p.roll_rad, p.pitch_rad, p.yaw_rad, UNDER_WAY)
    for b in simulate_trajectory(
        traj,
        ImuErrors.from_profile(cfg_profile, None),
        rate,
        seconds - STILL_S,
        seed=seed + 1,
        block_s=block_s,
    ):
        yield ImuBlock.from_arrays(b.t_s + STILL_S, b.gyro_rad_s, b.accel_mps2)


def gen_log(path, rate=1000.0, seconds=3600.0):
    enc = pd.make_driver("kvh1750", rate, {"format": "A"})
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        for b in moving_blocks(pd.profile(), rate, seconds, seed=3, block_s=60.0):
            f.write(enc.encode(b))
    return time.perf_counter() - t0


def bench_replay(reps, log, workdir, rate=1000.0, extra_toml=""):
    """``reps`` x (replay with NMEA 2000 to --out, replay --no-publish) of ``log``."""
    cfg = pd.config(
        workdir,
        rate=rate,
        url=str(log),
        channel="unused",
        duration_s=60.0,
        transport="file",
        method="auto",
        name="replay-nav.toml",
        extra_toml=extra_toml,
    )
    out = workdir / "replay_n2k.log"
    modes = {"batch": ["--out", str(out)], "batch_nopub": ["--no-publish"]}
    res: dict = {mode: [] for mode in modes}
    for _ in range(reps):
        for mode, args in modes.items():
            out.unlink(missing_ok=True)
            wall_s, rss_mib, j = pd.timed(pd.EXE + ["replay", str(log), "--config", str(cfg), *args])
            res[mode].append(
                {
                    "wall_s": wall_s,
                    "rss_mib": rss_mib,
                    "samples": j["samples"],
                    "state": j["state"],
                    "frames_sent": j.get("nmea2000_frames_sent"),
                    "load": pd.loadavg(),
                }
            )
            print(f"replay {mode}{' (navigation off)' if extra_toml else ''}: {res[mode][-1]}", flush=True)
    return res


NAV_OFF = "\n[navigation]\nenabled = false\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", nargs="*", default=["live", "replay", "rss"])
    ap.add_argument("--reps", type=int, default=1, help="live repetitions")
    ap.add_argument("--seconds", type=float, default=30.0, help="live: measured seconds of input per run")
    ap.add_argument(
        "--warmup",
        type=float,
        default=90.0,
        help="live: seconds of input before measuring (the 10 s alignment on the STILL_S still start)",
    )
    ap.add_argument("--replay-reps", type=int, default=2)
    ap.add_argument("--off", action="store_true", help="also the same runs with [navigation] enabled = false")
    ap.add_argument("--json", default=None, help="dump the raw results here")
    a = ap.parse_args(argv)
    res = {"machine": pd.machine(), "live": [], "replay": None, "rss": None}
    print(f"machine: {res['machine']}; load {pd.loadavg()}", flush=True)
    for extra in ([""] + ([NAV_OFF] if a.off else [])) if "live" in a.what else []:
        for _ in range(a.reps):
            x = pd.live_once(
                "batch", 1000.0, a.seconds, a.warmup, method="auto", extra_toml=extra, source=moving_blocks
            )
            print(
                f"live nav{' off' if extra else ''} 1 kHz: {100 * x['frac']:.2f} % of a core "
                f"({x['cpu_s']:.2f} CPU-s / {x['data_s']:.1f} s data, state {x['state']}, load {x['load']})",
                flush=True,
            )
            res["live"].append(x)
    if {"replay", "rss"} & set(a.what):
        _replay_and_rss(a, res)
    for key in ("replay", "replay_off"):
        runs = (res.get(key) or {}).get("batch") or []
        if runs:
            wall_s = float(np.median([r["wall_s"] for r in runs]))
            print(
                f"{key}: 1 h at 1 kHz, NMEA 2000 to --out, median of {len(runs)}: {wall_s:.2f} s = "
                f"{3600.0 / wall_s:.0f}x real time"
            )
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=str))
    return 0


def _replay_and_rss(a, res) -> None:
    """The 1 h moving capture made once, then replayed and streamed for the RSS."""
    work = Path(tempfile.mkdtemp(prefix="gsperf-nav-", dir="/tmp"))
    log = work / "kvh_moving_1h_1khz.bin"
    try:
        made_s = gen_log(log)
        print(f"{log}: {os.path.getsize(log) / 1e6:.0f} MB, made in {made_s:.1f} s", flush=True)
        if "replay" in a.what:
            res["replay"] = bench_replay(a.replay_reps, log, work)
            if a.off:
                res["replay_off"] = bench_replay(1, log, work, extra_toml=NAV_OFF)
        if "rss" in a.what:
            res["rss"] = pd.bench_rss(log, work, copies=1, marks_s=(600.0,), method="auto")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
