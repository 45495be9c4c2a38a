"""Spot check: method ``sway`` at 1 kHz with the two-rate strapdown (20 ms major
intervals) against the single-rate form (one sample per major interval, the former
integration), same seeds: heading error per run (8 runs per motion, 120 s, ARW 0.001
deg/sqrt(h), VRW 10 ug/sqrt(Hz), 45 deg N). The numbers are in docs/perf.md.

Run:  .venv/bin/python benchmarks/sway_two_rate_check.py      (~20 s)
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

import gyroservice.config  # noqa: F401  (the aligner registry loads before the sway module)
from gyroservice.aligners import sway
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

DEG = np.pi / 180.0
ARW = 0.001 * DEG / 60.0  # rad/sqrt(s)
VRW = 10e-6 * 9.80665  # m/s/sqrt(s)
SITE = Site.from_deg(45.0)
NOISE_ONLY = SimpleNamespace(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW, gyro_bias_sigma_rad_s=1e-12,
                             accel_bias_sigma_mps2=1e-12, gyro_bias_instability_rad_s=0.0,
                             accel_bias_instability_mps2=0.0)


def main() -> None:
    two_rate = sway.major_interval
    for motion in ("quay", "settle"):
        rows = []
        for r in range(8):
            rng = np.random.default_rng(1000 + r)
            traj = Trajectory(SITE, rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0, 2 * np.pi),
                              named_motion(motion).with_phases(rng))
            errors = ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW)
            blocks = list(simulate_trajectory(traj, errors, 1000.0, 120.0, seed=r, block_s=1.0))
            row = []
            for major in (lambda *a: 1, two_rate):
                sway.major_interval = major
                al = sway.SwayAligner(SITE, NOISE_ONLY)
                for b in blocks:
                    al.update(b)
                row.append(attitude_error_ned(al.solution().C_bn, traj.C_bn(al.t_last))[2])
            rows.append(row)
        sway.major_interval = two_rate
        a = np.array(rows)
        print(f"{motion}: heading error deg per seed (single-rate, two-rate): {np.round(np.degrees(a), 5).tolist()}")
        print(f"{motion}: RMS deg {np.degrees(np.sqrt((a**2).mean(0)))}; "
              f"largest |difference| {np.abs(a[:, 0] - a[:, 1]).max():.2e} rad")


if __name__ == "__main__":
    main()
