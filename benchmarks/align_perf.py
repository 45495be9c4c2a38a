"""Offline alignment speed and memory: `gyroservice align` on a 120 s and a 1 h
FOG100-class CSV at 100 Hz, every method; wall time and peak RSS of the process.

Run:  .venv/bin/python benchmarks/align_perf.py   (writes docs/perf-align.md)
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = ["auto", "coarse", "coarse-direct", "differential", "fine"]


def run(cmd: list[str]) -> tuple[float, int]:
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}: {p.stderr.read().decode()}")
    return dt, ru.ru_maxrss  # KiB on Linux


def main() -> int:
    exe = [sys.executable, "-m", "gyroservice"]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        files = {}
        for label, dur in (("120 s", 120), ("1 h", 3600)):
            f = Path(td) / f"run_{dur}.csv"
            subprocess.run(exe + ["simulate", "--lat", "45", "--heading", "77", "--duration", str(dur), "--sensor", "fog100",
                                  "-o", str(f)], check=True, stdout=subprocess.DEVNULL)
            files[label] = f
        for m in METHODS:
            res = {}
            for label, f in files.items():
                best = min(run(exe + ["align", str(f), "--lat", "45", "--method", m, "--sensor", "fog100", "--json"]) for _ in range(3))
                res[label] = best
            rows.append((m, res))
        # two-position: its own recording (2 x 60 s, a 180 deg turn in 10 s between)
        tp = Path(td) / "two_position.csv"
        subprocess.run(exe + ["simulate", "--two-position", "--lat", "45", "--heading", "30", "--duration", "60",
                              "--turn-deg", "180", "--turn-s", "10", "--second-s", "60", "--sensor", "fog100",
                              "-o", str(tp)], check=True, stdout=subprocess.DEVNULL)
        tp_run = min(run(exe + ["align", str(tp), "--lat", "45", "--method", "two-position", "--sensor", "fog100",
                                "--json"]) for _ in range(3))
    lines = ["# Offline alignment: speed and memory\n",
             f"`benchmarks/align_perf.py`, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}. `gyroservice align FILE --method M --sensor fog100 --json` on simulated "
             "FOG100-class CSV at 100 Hz; whole process (interpreter start, imports, CSV parsing, alignment); best of 3.\n",
             "| method | 120 s file: wall (s) | 120 s: peak RSS (MiB) | 1 h file: wall (s) | 1 h: peak RSS (MiB) | RSS 1 h / 120 s |",
             "|---|---|---|---|---|---|"]
    for m, res in rows:
        a, b = res["120 s"], res["1 h"]
        lines.append(f"| {m} | {a[0]:.2f} | {a[1] / 1024:.1f} | {b[0]:.2f} | {b[1] / 1024:.1f} | {b[1] / a[1]:.3f} |")
    a, d = dict(rows)["auto"], dict(rows)["differential"]
    lines.append(f"\n`auto` is the default since issue 11 (before: `differential`, which it uses on a still base, to the "
                 f"same result). It runs differential, two-position and sway in parallel: sway must have seen the whole "
                 f"window to take over without a restart when the base starts swaying. Its extra cost over differential "
                 f"is mostly sway's: {a['120 s'][0] - d['120 s'][0]:.2f} s on the 120 s file (of which the scipy import of sway's "
                 f"filter is ~0.6 s, paid once) and {a['1 h'][0] - d['1 h'][0]:.1f} s on the 1 h file (its Kalman filter, "
                 f"one step per 1 s epoch: {3600 / max(a['1 h'][0] - d['1 h'][0], 1e-9):.0f}x real time at 100 Hz, "
                 f"i.e. {100 * (a['1 h'][0] - d['1 h'][0]) / 3600:.2f} % of a core in the daemon); "
                 f"+{(a['120 s'][1] - d['120 s'][1]) / 1024:.0f} MiB of RSS (scipy), flat with the file length.")
    lines.append(f"\n`two-position` on a 2 x 60 s recording with a 180 deg turn in 10 s between (130 s, 100 Hz): "
                 f"{tp_run[0]:.2f} s wall, peak RSS {tp_run[1] / 1024:.1f} MiB (best of 3).")
    text = "\n".join(lines) + "\n"
    (ROOT / "docs" / "perf-align.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
