"""Time and peak memory of the CLI on hostile inputs (numbers for docs/guide/reliability.md).

    python -m benchmarks.hostile_inputs [--line-mb 512] [--src DIR]

Runs, each in a fresh process under ``/usr/bin/time -v`` (peak RSS, wall time) and a
4 GiB address-space limit (so an unbounded read fails instead of eating the machine):

- ``check-config /dev/zero``
- ``check-config`` of a 100 MB file
- ``replay`` of a candump log holding one ``--line-mb`` MB line between valid lines
  (can-imu driver, ``--no-publish``)

``--src`` puts another checkout's ``gyroservice`` first on PYTHONPATH (e.g. an export of
main, for the "before" numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

LIMIT_BYTES = 4 << 30


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_BYTES, LIMIT_BYTES))


def run(argv: list[str], env: dict) -> dict:
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "gyroservice", *argv]
    r = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        env=env,
        preexec_fn=_limit,
        timeout=600,
        cwd="/",
        stdin=subprocess.DEVNULL,
        check=False,
    )
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr).group(1))
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", r.stderr).group(1)
    secs = sum(float(x) * 60**i for i, x in enumerate(reversed(wall.split(":"))))
    err = [ln for ln in r.stderr.splitlines() if not ln.startswith("\t") and "Command" not in ln]
    return {
        "rc": r.returncode,
        "peak_rss_mb": rss_kb / 1024,
        "wall_s": secs,
        "traceback": "Traceback" in r.stderr,
        "stderr": " | ".join(err)[-300:],
        "skipped": _skipped(r.stdout),
    }


def _skipped(stdout: str) -> str:
    """replay's JSON result: the skipped-line counts and the state."""
    try:
        res = json.loads(stdout)
    except ValueError:
        return ""
    return (
        f"state {res.get('state')}, samples {res.get('samples')}, skipped lines "
        f"{res.get('log_lines_skipped')}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--line-mb", type=int, default=512)
    ap.add_argument("--src", default=None)
    args = ap.parse_args()
    env = dict(os.environ)
    if args.src:
        env["PYTHONPATH"] = args.src + os.pathsep + env.get("PYTHONPATH", "")
    from gyroservice.drivers import make_driver
    from gyroservice.earth import Site
    from gyroservice.sim import ImuErrors, Pose, simulate_static
    from gyroservice.wire.candump import format_line
    from tests.helpers.harness import write_config

    with tempfile.TemporaryDirectory(prefix="gs-hostile-") as tmp_s:
        tmp = Path(tmp_s)
        big = tmp / "big.toml"
        with open(big, "wb") as f:
            f.truncate(100 * 1024 * 1024)
        log = tmp / "imu.log"
        drv = make_driver("can-imu", 100.0, {})
        pose = Pose(Site.from_deg(45.0, 7.0, 100.0), 0.01, -0.02, 1.0)
        lines = [
            format_line(m, "can0", 1.7e9 + m.timestamp)
            for b in simulate_static(pose, ImuErrors(), 100.0, 2.0, block_s=1.0)
            for m in drv.encode_can(b)
        ]
        with open(log, "w") as f:
            f.write("\n".join(lines[: len(lines) // 2]) + "\n")
            chunk = "A" * (1 << 20)
            for _ in range(args.line_mb):
                f.write(chunk)
            f.write("\n" + "\n".join(lines[len(lines) // 2 :]) + "\n")
        cfg = write_config(
            tmp,
            driver="can-imu",
            url=str(log),
            rate_hz=100.0,
            channel="x",
            duration_s=1.0,
            transport="can",
            level="WARNING",
            extra='[input.can]\ninterface = "virtual"\nchannel = "imu-unused"\n',
        )
        cases = {
            "check-config /dev/zero": ["check-config", "/dev/zero"],
            "check-config 100 MB file": ["check-config", str(big)],
            f"replay, one {args.line_mb} MB line": ["replay", str(log), "--config", str(cfg), "--no-publish"],
        }
        for name, argv in cases.items():
            r = run(argv, env)
            print(
                f"{name:32s} rc={r['rc']} peak RSS {r['peak_rss_mb']:8.1f} MB  wall {r['wall_s']:6.2f} s  "
                f"traceback={r['traceback']}  {r['skipped']} {r['stderr'][:160]}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
