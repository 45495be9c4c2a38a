"""Offline alignment speed and memory: `gyroservice align` on a 120 s and a 1 h
FOG100-class CSV at 100 Hz, every method; CPU time (user + system), wall time and peak RSS
of the process. The methods are interleaved (each repetition runs every method once), so
that a shared machine's load hits them alike; the load average is reported.

Run:  .venv/bin/python -m benchmarks.align_perf   (writes docs/reports/perf-align.md)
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


REPS = 5


def run(cmd: list[str]) -> tuple[float, int, float]:
    """(CPU s, peak RSS KiB, wall s) of the process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}: {p.stderr.read().decode()}")
    return ru.ru_utime + ru.ru_stime, ru.ru_maxrss, dt  # KiB on Linux


def loadavg() -> str:
    return " ".join(open("/proc/loadavg").read().split()[:3])


def main() -> int:
    exe = [sys.executable, "-m", "gyroservice"]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        files = {}
        for label, dur in (("120 s", 120), ("1 h", 3600)):
            f = Path(td) / f"run_{dur}.csv"
            subprocess.run(
                exe
                + [
                    "simulate",
                    "--lat",
                    "45",
                    "--heading",
                    "77",
                    "--duration",
                    str(dur),
                    "--sensor",
                    "fog100",
                    "-o",
                    str(f),
                ],
                check=True,
                stdout=subprocess.DEVNULL,
            )
            files[label] = f
        runs: dict[str, dict[str, list]] = {m: {label: [] for label in files} for m in METHODS}
        load = [loadavg()]
        for _ in range(REPS):
            for m in METHODS:
                for label, f in files.items():
                    runs[m][label].append(
                        run(
                            exe
                            + ["align", str(f), "--lat", "45", "--method", m, "--sensor", "fog100", "--json"]
                        )
                    )
        load.append(loadavg())
        for m in METHODS:
            rows.append((m, {label: min(r) for label, r in runs[m].items()}))
        # two-position: its own recording (2 x 60 s, a 180 deg turn in 10 s between)
        tp = Path(td) / "two_position.csv"
        subprocess.run(
            exe
            + [
                "simulate",
                "--two-position",
                "--lat",
                "45",
                "--heading",
                "30",
                "--duration",
                "60",
                "--turn-deg",
                "180",
                "--turn-s",
                "10",
                "--second-s",
                "60",
                "--sensor",
                "fog100",
                "-o",
                str(tp),
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        tp_run = min(
            run(
                exe
                + [
                    "align",
                    str(tp),
                    "--lat",
                    "45",
                    "--method",
                    "two-position",
                    "--sensor",
                    "fog100",
                    "--json",
                ]
            )
            for _ in range(REPS)
        )
    lines = [
        "# Offline alignment: speed and memory\n",
        f"`benchmarks/align_perf.py`, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} "
        f"cores, Python {platform.python_version()}. `gyroservice align FILE --method M --sensor fog100 "
        "--json` on simulated FOG100-class CSV at 100 Hz; whole process (interpreter start, imports, CSV "
        f"parsing, alignment); CPU time (user + system) and wall time, the least of {REPS} runs, the "
        f"methods interleaved; load average {load[0]} before, {load[1]} after (2 cores shared).\n",
        "| method | 120 s file: CPU (s) | wall (s) | peak RSS (MiB) | 1 h file: CPU (s) | wall (s) "
        "| peak RSS (MiB) | RSS 1 h / 120 s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, res in rows:
        a, b = res["120 s"], res["1 h"]
        lines.append(
            f"| {m} | {a[0]:.2f} | {a[2]:.2f} | {a[1] / 1024:.1f} | {b[0]:.2f} | {b[2]:.2f} "
            f"| {b[1] / 1024:.1f} | {b[1] / a[1]:.3f} |"
        )
    a, d = dict(rows)["auto"], dict(rows)["differential"]
    lines.append(
        "\n`auto` is the default since the swaying-base work (before: `differential`, which it uses on a "
        "still base: the "
        f"same result to the bit, its still part gets the same CSV blocks). On a still base it also feeds "
        "two-position, in runs of still windows (its motion tests vectorised over a run, its position's "
        "means "
        f"in 8 k-sample batches), and keeps a bounded look-back for sway (`sway_lookback_s`, 300 s), which "
        f"gets it only when a window is not still. auto / differential CPU: "
        f"{a['120 s'][0] / d['120 s'][0]:.3f} on the 120 s file, {a['1 h'][0] / d['1 h'][0]:.3f} on the 1 h "
        f"file; {(a['1 h'][1] - d['1 h'][1]) / 1024:+.1f} MiB of peak RSS on the 1 h file (bounded: the "
        "look-back, "
        f"1.7 MB at 100 Hz, and the runs in flight; as before this change). What is left offline is "
        f"two-position's own means of its position (the same samples as differential's: offline they are not "
        "shared, so that the still part gets the caller's blocks and stays bit-identical) and its motion "
        "tests "
        f'(docs/reports/perf.md, "auto on a still base").'
    )
    lines.append(
        f"\n`two-position` on a 2 x 60 s recording with a 180 deg turn in 10 s between (130 s, 100 Hz): "
        f"{tp_run[0]:.2f} s CPU, {tp_run[2]:.2f} s wall, peak RSS {tp_run[1] / 1024:.1f} MiB (least of "
        f"{REPS})."
    )
    text = "\n".join(lines) + "\n"
    (ROOT / "docs" / "reports" / "perf-align.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
