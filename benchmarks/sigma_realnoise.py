"""Does the heading sigma hold on the noise of a real unit on a real base? A small Monte Carlo
(CI-sized by default; pass --runs for more) of the static methods and of ``sway`` on:

- white noise (FOG class: ARW 0.001 deg/sqrt(h), VRW 10 ug/sqrt(Hz));
- the same low-passed at 2 Hz (an IMU's internal filter);
- integer-count quantisation with the remainder carried, at the counts of the PSINS laser-gyro
  recording (0.1 arcsec per gyro count, 125 ug s per accelerometer count, 100 Hz): the noise is
  far below one count (0.06 LSB rms gyro), Earth rate is 1.5 counts per sample;
- engine-like vibration: lines at 13, 23, 31 and 46 Hz, 2 arcsec of angle and 5 mg of specific
  force per line and axis (random phases), on top of the quantised data;
- a rocking base (1.8 Hz, 0.05 deg, the static methods: PyPI python-ins coning truth; ``sway``:
  the project simulator's roll/pitch at 0.55-0.6 s with 2 mm heave) with the vibration and the
  quantisation;
- ``sway`` also on the moored-ship motions (quay, quay-random) with the quantisation.

Truth: python-ins (tests/helpers/imu_errors.py) for the static methods, the project simulator (its
increments are checked against python-ins) for ``sway``. The sensor profile given to the
aligners carries the true noise and no biases (the sigma is then the noise part only, the part
this checks). Prints coverage (|err| < 2 sigma) and error/sigma RMS per case and method.

Run:  .venv/bin/python -m benchmarks.sigma_realnoise [--runs 40] [--sway-runs 12]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from gyroservice.aligners.sway import SwayAligner
from gyroservice.attitude import attitude_error_ned
from gyroservice.constants import RAD_PER_ARCSEC
from gyroservice.earth import Site
from gyroservice.samples import ImuBlock
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import (
    Motion,
    Sinusoid,
    Trajectory,
    named_motion,
    narrow_band,
    simulate_trajectory,
)
from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, UG, make_case, quantise
from tests.helpers.robust_common import coverage, run

GYRO_COUNT_RAD = 0.1 * RAD_PER_ARCSEC
ACCEL_COUNT_MPS = 125.0 * UG  # 125 ug s per count: a velocity increment
VIB_LINES_HZ = (13.0, 23.0, 31.0, 46.0)
VIB_ANGLE_RAD = 2.0 * RAD_PER_ARCSEC
VIB_ACCEL_MPS2 = 5e-3 * 9.80665
ROCK_HZ, ROCK_DEG = 1.8, 0.05
NOISE_ONLY = SimpleNamespace(
    gyro_arw_rad_sqrt_s=FOG_ARW_RAD_SQRT_S,
    accel_vrw_mps_sqrt_s=FOG_VRW_MPS_SQRT_S,
    gyro_bias_sigma_rad_s=1e-12,
    accel_bias_sigma_mps2=1e-12,
    gyro_bias_instability_rad_s=0.0,
    accel_bias_instability_mps2=0.0,
    gyro_scale_factor_sigma_ppm=None,
    gyro_misalignment_sigma_arcsec=None,
    accel_scale_factor_sigma_ppm=None,
    accel_misalignment_sigma_arcsec=None,
)
STATIC_METHODS = ("differential", "fine")


def vibration(rng: np.random.Generator, t_end_s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Interval-mean gyro and specific-force addends (n, 3) of engine lines: an angle
    a sin(w t + p) about one random axis per line (its interval-mean rate is the exact
    increment / dt, bounded: it returns; per-axis angles with different phases would cone, a
    real rotation the truth does not have) and a specific force b sin(w t + q) per axis (a
    linear vibration of micrometres)."""
    g = np.zeros((len(t_end_s), 3))
    f = np.zeros((len(t_end_s), 3))
    for hz in VIB_LINES_HZ:
        w = 2 * np.pi * hz
        # a rotation about one fixed axis per line (rotations about one axis commute: no coning,
        # so the attitude truly returns and the truth needs no correction)
        u = rng.standard_normal(3)
        u *= np.sqrt(3.0) / np.linalg.norm(u)  # the same rms per axis as a per-axis angle of VIB_ANGLE_RAD
        p = rng.uniform(0, 2 * np.pi)
        q = rng.uniform(0, 2 * np.pi, 3)
        g += VIB_ANGLE_RAD * np.outer(np.sin(w * t_end_s + p) - np.sin(w * (t_end_s - dt) + p), u) / dt
        f += VIB_ACCEL_MPS2 * np.sin(w * t_end_s[:, None] + q)
    return g, f


def count_quantise(g: np.ndarray, a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    return quantise(g, GYRO_COUNT_RAD, dt, True), quantise(a, ACCEL_COUNT_MPS, dt, True)


def static_case(rng: np.random.Generator, name: str, duration_s: float):
    if name == "white":
        return make_case(rng, duration_s=duration_s)
    if name == "lowpass-2Hz":
        return make_case(rng, duration_s=duration_s, noise="lowpass")
    coning = (np.radians(ROCK_DEG) * 2 * np.pi * ROCK_HZ, ROCK_HZ) if name == "rocking+vib+counts" else None
    case = make_case(rng, duration_s=duration_s, coning=coning)
    b = case.block
    dt = float(b.t_s[1] - b.t_s[0])
    g, a = b.gyro_rad_s, b.accel_mps2
    if name != "counts":
        vg, va = vibration(rng, b.t_s, dt)
        g, a = g + vg, a + va
    g, a = count_quantise(g, a, dt)
    case.block = ImuBlock.from_arrays(b.t_s, g, a)
    return case


STATIC_CASES = ("white", "lowpass-2Hz", "counts", "vib+counts", "rocking+vib+counts")

ROCKING = Motion(
    roll=(Sinusoid(np.radians(ROCK_DEG), 1 / ROCK_HZ, 0.0),),
    pitch=(Sinusoid(np.radians(0.6 * ROCK_DEG), 0.6, 1.0),),
    heave=(Sinusoid(0.002, 0.5, 2.0),),
)
SWAY_CASES = {
    "rocking+vib+counts": (ROCKING, True),
    "rocking-random+vib+counts": (
        Motion(
            *(
                tuple(c for t in getattr(ROCKING, k) for c in narrow_band(t))
                for k in ("roll", "pitch", "yaw", "heave", "surge", "sway")
            )
        ),
        True,
    ),
    "quay+counts": (named_motion("quay"), False),
    "quay-random+counts": (named_motion("quay-random"), False),
}


def sway_run(
    rng: np.random.Generator, seed: int, motion: Motion, vib: bool, times=(120, 300)
) -> dict[int, tuple[float, float, float]]:
    site = Site.from_deg(45.0)
    traj = Trajectory(
        site, rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0, 2 * np.pi), motion.with_phases(rng)
    )
    errors = ImuErrors(gyro_arw_rad_sqrt_s=FOG_ARW_RAD_SQRT_S, accel_vrw_mps_sqrt_s=FOG_VRW_MPS_SQRT_S)
    blk = ImuBlock.concat(list(simulate_trajectory(traj, errors, 100.0, max(times), seed=seed, block_s=10.0)))
    dt = 0.01
    g, a = blk.gyro_rad_s, blk.accel_mps2
    if vib:
        vg, va = vibration(rng, blk.t_s, dt)
        g, a = g + vg, a + va
    g, a = count_quantise(g, a, dt)
    blk = ImuBlock.from_arrays(blk.t_s, g, a)
    al = SwayAligner(site, NOISE_ONLY)
    out = {}
    for i in range(0, len(blk), 1000):
        al.update(blk.select(slice(i, i + 1000)))
        T = int(round(al.t_last))
        if T in times:
            s = al.solution()
            out[T] = (
                float(attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2]),
                float(np.radians(s.heading_sigma_deg)),
                float(s.details.get("white_noise_used", {}).get("scale_of_measured", 1.0)),
            )
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--sway-runs", type=int, default=12)
    ap.add_argument("--duration", type=float, default=120.0)
    args = ap.parse_args()
    t0 = time.process_time()
    print(
        f"static methods, {args.runs} runs of {args.duration:g} s, 100 Hz, 45 deg N, profile = true noise, "
        "no biases"
    )
    print("| case | method | coverage 2 sigma | err/sigma RMS | sigma mean (deg) |")
    print("|---|---|---|---|---|")
    for name in STATIC_CASES:
        res: dict[str, list[tuple[float, float]]] = {m: [] for m in STATIC_METHODS}
        for k in range(args.runs):
            case = static_case(np.random.default_rng(5000 + k), name, args.duration)
            for m in STATIC_METHODS:
                e, s, _ = run(m, case, profile=NOISE_ONLY)
                res[m].append((e, s))
        for m in STATIC_METHODS:
            r = np.array(res[m])
            cov, rms = coverage(r[:, 0] / r[:, 1])
            print(f"| {name} | {m} | {cov:.3f} | {rms:.2f} | {np.degrees(r[:, 1].mean()):.4f} |")
    print(f"\nsway, {args.sway_runs} runs, at 120 / 300 s")
    print(
        "| case | T (s) | coverage 2 sigma | err/sigma RMS | err RMS (deg) | sigma mean (deg) "
        "| scale of measured noise (median) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, (motion, vib) in SWAY_CASES.items():
        rows: dict[int, list[tuple[float, float, float]]] = {120: [], 300: []}
        for k in range(args.sway_runs):
            out = sway_run(np.random.default_rng(7000 + k), k, motion, vib)
            for T, runs in rows.items():
                runs.append(out[T])
        for T, v in rows.items():
            r = np.array(v)
            cov, rms = coverage(r[:, 0] / r[:, 1])
            print(
                f"| {name} | {T} | {cov:.3f} | {rms:.2f} | {np.degrees(np.sqrt(np.mean(r[:, 0] ** 2))):.4f} "
                "| "
                f"{np.degrees(r[:, 1].mean()):.4f} | {np.median(r[:, 2]):.3g} |"
            )
    print(f"\nCPU {time.process_time() - t0:.0f} s")


if __name__ == "__main__":
    main()
