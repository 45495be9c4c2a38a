"""Spot check for changes that must not move method ``sway``'s results beyond rounding
(the speed work of issue 11): heading error and reported sigma per run, same seeds
(8 runs per motion, 150 s at 1 kHz, ARW 0.001 deg/sqrt(h), VRW 10 ug/sqrt(Hz), 45 deg N),
written to a JSON file; ``--compare OLD.json`` prints the largest change against an
earlier run (of the code before the change). The numbers are in docs/perf.md.

Run:  .venv/bin/python benchmarks/sway_speed_check.py --out /tmp/after.json --compare /tmp/before.json  (~1 min)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sway_two_rate_check import ARW, NOISE_ONLY as PROFILE, SITE, VRW  # the same case, in the benchmarks directory

from gyroservice.aligners import sway
from gyroservice.attitude import attitude_error_ned
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory


def run(motions: tuple[str, ...], runs: int, seconds: float) -> dict[str, list[list[float]]]:
    """{motion: [[heading error rad, heading sigma rad], ...]} per seed."""
    out: dict[str, list[list[float]]] = {}
    for motion in motions:
        rows = []
        for r in range(runs):
            rng = np.random.default_rng(1000 + r)
            traj = Trajectory(SITE, rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0, 2 * np.pi),
                              named_motion(motion).with_phases(rng))
            errors = ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW)
            al = sway.SwayAligner(SITE, PROFILE)
            for b in simulate_trajectory(traj, errors, 1000.0, seconds, seed=r, block_s=1.0):
                al.update(b)
            sol = al.solution()
            rows.append([float(attitude_error_ned(sol.C_bn, traj.C_bn(al.t_last))[2]),
                         float(np.radians(sol.heading_sigma_deg))])
        out[motion] = rows
        a = np.array(rows)
        print(f"{motion}: heading RMS {np.degrees(np.sqrt(np.mean(a[:, 0] ** 2))):.6f} deg, "
              f"sigma RMS {np.degrees(np.sqrt(np.mean(a[:, 1] ** 2))):.6f} deg", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--compare", type=Path, default=None)
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=150.0)
    a = ap.parse_args()
    res = run(("quay", "settle", "quay-surge-random"), a.runs, a.seconds)
    a.out.write_text(json.dumps(res))
    if a.compare is not None:
        old = json.loads(a.compare.read_text())
        for motion, rows in res.items():
            d = np.abs(np.array(rows) - np.array(old[motion]))
            print(f"{motion}: largest |change| heading {d[:, 0].max():.2e} rad, sigma {d[:, 1].max():.2e} rad")


if __name__ == "__main__":
    main()
