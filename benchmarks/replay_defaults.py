"""Replay of 1 h of still KVH 1750 data at 1 kHz: the shipped defaults (method ``auto``,
navigation on) against the configuration of docs/perf.md's still-base tables
(``differential``, navigation off). CPU time (user + system) of the process, and its peak
RSS from /usr/bin/time (a child's rusage carries the generating parent's high-water mark).

Run:  .venv/bin/python benchmarks/replay_defaults.py [--reps 2]   (~2 min; numbers by hand
      into docs/perf.md, "Still base with the new defaults")
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import perf_daemon as pd  # noqa: E402

CONFIGS = {"differential, navigation off": ("differential", "\n[navigation]\nenabled = false\n"),
           "auto, navigation on (shipped)": ("auto", "")}


def run(log: Path, cfg: Path, out: Path) -> dict:
    out.unlink(missing_ok=True)
    p = subprocess.run(["/usr/bin/time", "-f", "%U %S %M", *pd.EXE, "replay", str(log), "--config", str(cfg),
                        "--out", str(out)], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(p.stderr[-2000:])
    user_s, sys_s, rss_kib = p.stderr.strip().splitlines()[-1].split()
    j = json.loads(p.stdout)
    return {"cpu_s": float(user_s) + float(sys_s), "rss_mib": int(rss_kib) / 1024.0, "state": j["state"],
            "samples": j["samples"], "load": pd.loadavg()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=2)
    args = ap.parse_args(argv)
    with pd.generated_log(pd.gen_log, "still_1h_1khz.bin", prefix="gsperf-defaults-") as (work, log):
        for r in range(args.reps):
            for label, (method, extra) in CONFIGS.items():
                p = pd.config(work, rate=1000.0, url=str(log), channel="unused", duration_s=60.0, transport="file",
                              method=method, name=f"{method}.toml")
                p.write_text(p.read_text() + extra)
                res = run(log, p, work / "out.log")
                print(f"rep {r} {label}: CPU {res['cpu_s']:.2f} s = {3600 / res['cpu_s']:.0f}x, "
                      f"peak RSS {res['rss_mib']:.0f} MiB, {res['state']}, {res['samples']} samples, "
                      f"load {res['load']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
