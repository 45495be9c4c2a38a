"""Replay of 1 h of KVH 1750 data at 1 kHz: the shipped defaults (method ``auto``,
navigation on) against the same with navigation off and against the configuration of
docs/reports/perf.md's still-base tables (``differential``, navigation off). CPU time (user +
system) of the process, and its peak RSS from /usr/bin/time (a child's rusage carries the
generating parent's high-water mark).

Run:  .venv/bin/python -m benchmarks.replay_defaults [--reps 2]            (still, ~3 min)
      .venv/bin/python -m benchmarks.replay_defaults --data moving         (perf_nav.py's hour under way)
      .venv/bin/python -m benchmarks.replay_defaults --reference /tmp/main (the same runs of another
                                                      source tree, interleaved: PYTHONPATH=that tree)

Numbers by hand into docs/reports/perf.md ("Still base with the new defaults", "Navigation mode").
The machine is shared: compare runs interleaved in the same invocation, and read the load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
from pathlib import Path

import numpy as np

from benchmarks import perf_daemon as pd
from benchmarks import perf_nav as pn

NAV_OFF = "\n[navigation]\nenabled = false\n"
CONFIGS = {
    "differential, navigation off": ("differential", NAV_OFF),
    "auto, navigation off": ("auto", NAV_OFF),
    "auto, navigation on (shipped)": ("auto", ""),
}
DATA = {"still": (pd.gen_log, "still_1h_1khz.bin"), "moving": (pn.gen_log, "moving_1h_1khz.bin")}


def run(log: Path, cfg: Path, out: Path, tree: str | None = None) -> dict:
    """One ``replay --out`` of ``log``; ``tree``: a source tree to run instead of the installed package
    (run outside the checkout: ``python -m`` puts the working directory first on the path)."""
    out.unlink(missing_ok=True)
    env = dict(os.environ)
    if tree:
        env["PYTHONPATH"] = tree
    p = subprocess.run(
        [
            "/usr/bin/time",
            "-f",
            "%U %S %M",
            *pd.EXE,
            "replay",
            str(log),
            "--config",
            str(cfg),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=out.parent,
        check=False,
    )
    if p.returncode != 0:
        raise SystemExit(p.stderr[-2000:])
    user_s, sys_s, rss_kib = p.stderr.strip().splitlines()[-1].split()
    j = json.loads(p.stdout)
    return {
        "cpu_s": float(user_s) + float(sys_s),
        "rss_mib": int(rss_kib) / 1024.0,
        "state": j["state"],
        "samples": j["samples"],
        "load": pd.loadavg(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--data", choices=sorted(DATA), default="still")
    ap.add_argument(
        "--reference", default=None, help="a source tree (e.g. an archive of main) run interleaved"
    )
    ap.add_argument(
        "--configs", default=";".join(CONFIGS), help="a ';'-separated subset of: " + "; ".join(CONFIGS)
    )
    args = ap.parse_args(argv)
    chosen = [c.strip() for c in args.configs.split(";")]
    trees = {"this": None} | ({"reference": args.reference} if args.reference else {})
    cpu: dict[tuple[str, str], list[float]] = {}
    gen, name = DATA[args.data]
    with pd.generated_log(gen, name, prefix="gsperf-defaults-") as (work, log):
        for r in range(args.reps):
            for label in chosen:
                method, extra = CONFIGS[label]
                p = pd.config(
                    work,
                    rate=1000.0,
                    url=str(log),
                    channel="unused",
                    duration_s=60.0,
                    transport="file",
                    method=method,
                    name=f"{method}.toml",
                )
                p.write_text(p.read_text() + extra)
                for tree_name, tree in trees.items():
                    res = run(log, p, work / "out.log", tree)
                    cpu.setdefault((tree_name, label), []).append(res["cpu_s"])
                    print(
                        f"rep {r} [{tree_name}] {label}: CPU {res['cpu_s']:.2f} s = "
                        f"{3600 / res['cpu_s']:.0f}x, peak RSS {res['rss_mib']:.0f} MiB, {res['state']}, "
                        f"{res['samples']} samples, load {res['load']}",
                        flush=True,
                    )
    for (tree_name, label), xs in cpu.items():
        print(f"[{tree_name}] {label}: median CPU {np.median(xs):.2f} s of {len(xs)} (min {min(xs):.2f})")
    for tree_name in trees:
        on, off = (
            cpu.get((tree_name, "auto, navigation on (shipped)")),
            cpu.get((tree_name, "auto, navigation off")),
        )
        if on and off:
            print(
                f"[{tree_name}] navigation on minus off: {np.median(on) - np.median(off):.2f} s per hour "
                "(medians)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
