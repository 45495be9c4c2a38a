"""Replay of 1 h of KVH 1750 data at 1 kHz with the shipped defaults (method ``auto``, 60 s
window, navigation on) and, on request, with other configurations; each run is reported as CPU
time (user + system of the whole process, interpreter start, imports and config included), its
real-time factor (3600 s of data / CPU s), and its ratio to the *floor* measured in the same
run: a plain numpy read of the same file in 1 MiB chunks plus the CRC-32/MPEG-2 check of every
frame (the least any replay must do). Every configuration runs with the machine's OpenBLAS
variables (``OPENBLAS_CORETYPE=Haswell OPENBLAS_L2_SIZE=512``) set and unset, alternating, so a
dependence of the hot path on the BLAS build or its settings shows as a difference between the
two columns. Peak RSS from /usr/bin/time (a child's rusage carries the generating parent's
high-water mark).

Run:  .venv/bin/python -m benchmarks.replay_defaults [--reps 5]              (still hour)
      .venv/bin/python -m benchmarks.replay_defaults --data moving           (perf_nav.py's hour under way)
      .venv/bin/python -m benchmarks.replay_defaults --reference ../other-checkout/.venv/bin/python
                     (another checkout's interpreter, its editable install with its own drivers, run in
                     alternation with this one; a directory instead: that source tree on PYTHONPATH,
                     with the drivers this interpreter has installed unless the tree has a
                     gyroservice_drivers link to its drivers/)
      --cache DIR: keep the generated hour in DIR (reused when it is there; /tmp/perf by habit)

Numbers by hand into docs/reports/perf.md. The machine is shared: compare runs made in
alternation in the same invocation (the ratio to the floor of the same repetition first), and
read the load averages printed beside each run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from benchmarks import perf_daemon as pd
from benchmarks import perf_nav as pn

NAV_OFF = "\n[navigation]\nenabled = false\n"
SHIPPED = "auto, navigation on (shipped)"
CONFIGS = {
    SHIPPED: ("auto", ""),
    "auto, navigation off": ("auto", NAV_OFF),
    "differential, navigation off": ("differential", NAV_OFF),
}
DATA = {"still": (pd.gen_log, "still_1h_1khz.bin"), "moving": (pn.gen_log, "moving_1h_1khz.bin")}
#: the machines' settings for older OpenBLAS builds, which the hot path must not depend on
OPENBLAS_VARS = {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"}
BLAS_MODES = ("set", "unset")
DATA_S = 3600.0

#: the floor: read the file as replay does (1 MiB chunks) and check every frame's CRC in bulk
FLOOR_CODE = """
import sys, time
import numpy as np
from gyroservice_drivers.crc import CRC32_MPEG2
t0 = time.process_time()
ok = n = 0
with open(sys.argv[1], "rb", buffering=0) as f:
    tail = b""
    while chunk := f.read(1 << 20):
        buf = tail + chunk
        k = len(buf) // 36
        rows = np.frombuffer(buf, dtype=np.uint8, count=k * 36).reshape(k, 36)
        ok += int((CRC32_MPEG2.rows(rows[:, :32]) == rows[:, 32:].copy().view(">u4")[:, 0]).sum())
        n += k
        tail = buf[k * 36 :]
print(ok, n, time.process_time() - t0)
"""


def blas_env(mode: str, tree: str | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in OPENBLAS_VARS}
    if mode == "set":
        env |= OPENBLAS_VARS
    if tree and Path(tree).is_dir():
        env["PYTHONPATH"] = tree
    return env


def exe(tree: str | None) -> list[str]:
    """The command that runs the package: this interpreter's, or a reference interpreter's."""
    if tree and not Path(tree).is_dir():
        return [tree, *pd.EXE[1:]]
    return list(pd.EXE)


def timed(cmd: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float, str]:
    """(CPU s, peak RSS MiB, stdout) of ``cmd`` under /usr/bin/time."""
    p = subprocess.run(
        ["/usr/bin/time", "-f", "%U %S %M", *cmd],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        check=False,
    )
    if p.returncode != 0:
        raise SystemExit(p.stderr[-2000:])
    user_s, sys_s, rss_kib = p.stderr.strip().splitlines()[-1].split()
    return float(user_s) + float(sys_s), int(rss_kib) / 1024.0, p.stdout


def floor(log: Path, env: dict[str, str], cwd: Path) -> float:
    """CPU s of the whole floor process (interpreter, numpy import, read and CRC)."""
    cpu, _, out = timed([sys.executable, "-c", FLOOR_CODE, str(log)], env, cwd)
    ok, n, _ = out.split()
    if ok != n:
        raise SystemExit(f"floor: {n} frames, {ok} with a good CRC: not a clean KVH 1750 hour")
    return cpu


def replay(log: Path, cfg: Path, out: Path, env: dict[str, str], cmd: list[str]) -> dict:
    """One ``replay --out`` of ``log`` (run outside the checkout: ``python -m`` puts the working
    directory first on the path)."""
    out.unlink(missing_ok=True)
    cpu, rss, stdout = timed(
        [*cmd, "replay", str(log), "--config", str(cfg), "--out", str(out)], env, out.parent
    )
    j = json.loads(stdout)
    return {"cpu_s": cpu, "rss_mib": rss, "state": j["state"], "samples": j["samples"]}


@contextlib.contextmanager
def data_hour(which: str, cache: str | None) -> Iterator[tuple[Path, Path]]:
    gen, name = DATA[which]
    if cache is None:
        with pd.generated_log(gen, name, prefix="gsperf-defaults-") as got:
            yield got
        return
    work = Path(cache)
    work.mkdir(parents=True, exist_ok=True)
    log = work / name
    if not log.exists():
        print(f"generated {log} in {gen(log):.1f} s", flush=True)
    yield work, log


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--data", choices=sorted(DATA), default="still")
    ap.add_argument("--cache", default=None, help="directory to keep (and reuse) the generated hour in")
    ap.add_argument(
        "--reference",
        default=None,
        help="another checkout's python (or a source tree for PYTHONPATH) run in alternation",
    )
    ap.add_argument("--configs", default=SHIPPED, help="a ';'-separated subset of: " + "; ".join(CONFIGS))
    ap.add_argument("--blas", default="set,unset", help="OpenBLAS variables: 'set', 'unset' or both")
    args = ap.parse_args(argv)
    chosen = [c.strip() for c in args.configs.split(";")]
    modes = [m.strip() for m in args.blas.split(",")]
    if bad := [c for c in chosen if c not in CONFIGS] + [m for m in modes if m not in BLAS_MODES]:
        ap.error(f"unknown: {bad}")
    trees = {"this": None} | ({"reference": args.reference} if args.reference else {})
    m = pd.machine()
    print(f"machine: {m['nproc']} cores, {m['cpu']}, Python {m['python']}, numpy {m['numpy']}", flush=True)
    cpu: dict[tuple[str, str, str], list[float]] = {}
    ratio: dict[tuple[str, str, str], list[float]] = {}
    floors: dict[str, list[float]] = {}
    with data_hour(args.data, args.cache) as (work, log):
        cfgs = {}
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
                name=f"replay-defaults-{method}-{'off' if extra else 'on'}.toml",
            )
            p.write_text(p.read_text() + extra)
            cfgs[label] = p
        for r in range(args.reps):
            # alternate the order of the BLAS settings between repetitions
            for mode in modes if r % 2 == 0 else modes[::-1]:
                fl = floor(log, blas_env(mode, None), work)
                floors.setdefault(mode, []).append(fl)
                print(f"rep {r} floor, OpenBLAS vars {mode}: CPU {fl:.2f} s, load {pd.loadavg()}", flush=True)
                for label, p in cfgs.items():
                    for tree_name, tree in trees.items():
                        out = work / "replay-defaults-out.log"
                        res = replay(log, p, out, blas_env(mode, tree), exe(tree))
                        key = (tree_name, label, mode)
                        cpu.setdefault(key, []).append(res["cpu_s"])
                        ratio.setdefault(key, []).append(res["cpu_s"] / fl)
                        print(
                            f"rep {r} [{tree_name}] {label}, OpenBLAS vars {mode}: "
                            f"CPU {res['cpu_s']:.2f} s = {DATA_S / res['cpu_s']:.0f}x = "
                            f"{res['cpu_s'] / fl:.2f} floors, peak RSS "
                            f"{res['rss_mib']:.0f} MiB, {res['state']}, {res['samples']} samples, "
                            f"load {pd.loadavg()}",
                            flush=True,
                        )
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"\n{args.data} hour, medians of {args.reps} ({when}):")
    print("| tree | config | OpenBLAS vars | floor CPU s | replay CPU s | x real time | replay / floor |")
    print("|---|---|---|---|---|---|---|")
    for (tree_name, label, mode), xs in cpu.items():
        med = float(np.median(xs))
        r_med = float(np.median(ratio[(tree_name, label, mode)]))
        print(
            f"| {tree_name} | {label} | {mode} | {np.median(floors[mode]):.2f} | {med:.2f} "
            f"({min(xs):.2f}-{max(xs):.2f}) | {DATA_S / med:.0f}x | {r_med:.2f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
