"""Cost of method ``sway`` in the daemon (issue 11): live CPU at 1 kHz, ``replay`` of 1 h
of swaying KVH 1750 delta-angle frames at 1 kHz, and RSS over that hour.

Run:  .venv/bin/python benchmarks/perf_sway.py                 (everything, ~10 min)
      .venv/bin/python benchmarks/perf_sway.py replay --replay-reps 2

The methods are those of ``benchmarks/perf_daemon.py`` (whose helpers this uses), with
swaying data: the ``quay`` trajectory (gyroservice.sim.trajectory) about perf_daemon's
pose, the ``kvh1750`` profile's noise, frames with ``gyro_output = "delta"``, and
``[alignment] method = "sway"``. The stationarity gate is loosened (LOOSE_GATE) until the
monitor has a SWAYING verdict: with the shipped limits every swaying window is MOVING.
The numbers go into docs/perf.md by hand (this prints them).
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

import perf_daemon as pd  # noqa: E402
from gyroservice.sim import ImuErrors  # noqa: E402
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory  # noqa: E402

DELTA = {"format": "A", "gyro_output": "delta"}
EXTRA = 'gyro_output = "delta"\n\n[stationarity]\nmax_rate_dps = 20.0\nmax_vibration_mg = 300.0\n'


def sway_blocks(cfg_profile, rate, seconds, seed=1, block_s=1.0):
    p = pd.pose()
    traj = Trajectory(p.site, p.roll_rad, p.pitch_rad, p.yaw_rad, named_motion("quay"))
    return simulate_trajectory(traj, ImuErrors.from_profile(cfg_profile, None), rate, seconds, seed=seed,
                               block_s=block_s)


def gen_log(path, rate=1000.0, seconds=3600.0):
    enc = pd.make_driver("kvh1750", rate, DELTA)
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        for b in sway_blocks(pd.profile(), rate, seconds, seed=3, block_s=60.0):
            f.write(enc.encode(b))
    return time.perf_counter() - t0


def bench_replay(reps, log, workdir, rate=1000.0):
    cfg = pd.config(workdir, rate=rate, url=str(log), channel="unused", duration_s=60.0, transport="file",
                    method="sway", name="replay-sway.toml", extra_toml=EXTRA)
    out = workdir / "replay_n2k.log"
    res = {"batch": [], "batch_nopub": []}
    for _ in range(reps):
        if out.exists():
            out.unlink()
        dt, rss, j = pd.timed(pd.EXE + ["replay", str(log), "--config", str(cfg), "--out", str(out)])
        res["batch"].append({"wall_s": dt, "rss_mib": rss, "samples": j["samples"], "state": j["state"],
                             "frames_sent": j["nmea2000_frames_sent"], "load": pd.loadavg()})
        dt, rss, j = pd.timed(pd.EXE + ["replay", str(log), "--config", str(cfg), "--no-publish"])
        res["batch_nopub"].append({"wall_s": dt, "rss_mib": rss, "samples": j["samples"], "load": pd.loadavg()})
        print(f"replay sway: {res['batch'][-1]}, no-publish {res['batch_nopub'][-1]}", flush=True)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", nargs="*", default=["live", "replay", "rss"])
    ap.add_argument("--reps", type=int, default=1, help="live repetitions")
    ap.add_argument("--seconds", type=float, default=30.0, help="live: measured seconds of input per run")
    ap.add_argument("--warmup", type=float, default=25.0, help="live: seconds of input before measuring "
                    "(sway's fine filter starts after coarse_s = 20 s)")
    ap.add_argument("--replay-reps", type=int, default=2)
    ap.add_argument("--json", default=None, help="dump the raw results here")
    a = ap.parse_args(argv)
    res = {"machine": pd.machine(), "live": [], "replay": None, "rss": None}
    print(f"machine: {res['machine']}; load {pd.loadavg()}", flush=True)
    if "live" in a.what:
        for _ in range(a.reps):
            x = pd.live_once("batch", 1000.0, a.seconds, a.warmup, method="sway", extra_toml=EXTRA,
                             source=sway_blocks, emit_options=DELTA)
            print(f"live sway 1 kHz: {100 * x['frac']:.2f} % of a core ({x['cpu_s']:.2f} CPU-s / "
                  f"{x['data_s']:.1f} s data, state {x['state']}, load {x['load']})", flush=True)
            res["live"].append(x)
    if "replay" in a.what or "rss" in a.what:
        work = Path(tempfile.mkdtemp(prefix="gsperf-sway-", dir="/tmp"))
        try:
            log = work / "kvh_sway_1h_1khz.bin"
            g = gen_log(log)
            print(f"generated {log} ({os.path.getsize(log) / 1e6:.0f} MB) in {g:.1f} s", flush=True)
            if "replay" in a.what:
                res["replay"] = bench_replay(a.replay_reps, log, work)
            if "rss" in a.what:
                res["rss"] = pd.bench_rss(log, work, copies=1, marks_s=(600.0,), method="sway", extra_toml=EXTRA)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=str))
    walls = [r["wall_s"] for r in (res["replay"] or {}).get("batch", [])]
    if walls:
        med = float(np.median(walls))
        print(f"replay 1 h with NMEA 2000 to --out: median {med:.2f} s = {3600 / med:.0f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
