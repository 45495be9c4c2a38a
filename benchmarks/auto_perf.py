"""Method ``auto`` against ``differential`` on a still base in the daemon: `gyroservice replay` of
still KVH 1750 data at 1 kHz (perf_daemon.py's `gen_log` and `config`, the `kvh1750` profile,
NMEA 2000 to `--out`), `[navigation] enabled = false`, alignment `duration_s` 120 s (the shipped
default; `--duration-s`). CPU time
(user + system) of the process, the two methods interleaved, and the load average.
(`gyroservice align`: benchmarks/align_perf.py.)

Run:  .venv/bin/python -m benchmarks.auto_perf [--minutes 60] [--reps 3] [--duration-s 120]
      (numbers by hand into docs/reports/perf.md, "auto on a still base")
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
from pathlib import Path

from benchmarks import perf_daemon as pd

METHODS = ("differential", "auto")


def replay_cpu_s(log: Path, cfg: Path, out: Path) -> tuple[float, dict]:
    """CPU s (user + system, from the child's rusage) and the status JSON of one replay."""
    out.unlink(missing_ok=True)
    err = out.with_suffix(".stderr")
    with open(err, "wb") as ferr:
        p = subprocess.Popen(
            [*pd.EXE, "replay", str(log), "--config", str(cfg), "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=ferr,
        )
        assert p.stdout is not None
        stdout = p.stdout.read()
        _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(err.read_text()[-2000:])
    return ru.ru_utime + ru.ru_stime, json.loads(stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=120.0, help="[alignment] duration_s")
    args = ap.parse_args(argv)
    seconds = 60.0 * args.minutes
    with pd.generated_log(lambda p: pd.gen_log(p, seconds=seconds), "still.bin", prefix="gsperf-auto-") as (
        work,
        log,
    ):
        cfgs = {}
        for m in METHODS:
            p = pd.config(
                work,
                rate=1000.0,
                url=str(log),
                channel="unused",
                duration_s=args.duration_s,
                transport="file",
                method=m,
                name=f"{m}.toml",
            )
            p.write_text(p.read_text() + "\n[navigation]\nenabled = false\n")
            cfgs[m] = p
        cpu: dict[str, list[float]] = {m: [] for m in METHODS}
        outs = {}
        for r in range(args.reps):
            for m in METHODS:
                load = pd.loadavg()
                c, j = replay_cpu_s(log, cfgs[m], work / f"{m}.log")
                cpu[m].append(c)
                outs[m] = (work / f"{m}.log").read_bytes()
                used = (j.get("solution") or {}).get("method_used")
                print(
                    f"rep {r} {m}: CPU {c:.2f} s ({seconds / c:.0f}x), {j['state']}, method_used {used}, "
                    f"load {load}",
                    flush=True,
                )
        same = outs["auto"] == outs["differential"]
    best = {m: min(v) for m, v in cpu.items()}
    ratio = best["auto"] / best["differential"]
    pairs = " / ".join(f"{a / d:.2f}" for a, d in zip(cpu["auto"], cpu["differential"], strict=False))
    print(
        f"least CPU: differential {best['differential']:.2f} s, auto {best['auto']:.2f} s, auto / "
        f"differential {ratio:.3f} (per run: {pairs}); NMEA 2000 out of the two byte-identical: {same}; "
        f"load {pd.loadavg()}"
    )
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
