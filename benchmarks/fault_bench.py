"""Bias-step detector (gyroservice.faults): false-alarm rate and detection delay, Monte Carlo.

Parts (each kept small by default; ``--runs`` scales the Monte Carlo):

1. false alarms on white noise, block level (1 s means of a FOG with ARW 0.001 deg/sqrt(h),
   VRW 10 ug/sqrt(Hz); the test is pivotal on white noise, so this is every white sensor):
   the largest threshold any test reached in each run (``max_level``), hence the false-alarm
   rate at ``Z_THRESHOLD`` per 300 s window and per hour, measured and from the Gaussian
   max model P = 1 - (1 - 2 Q(z))^N_eff fitted to the measured median (the far tail a small
   Monte Carlo cannot reach);
2. detection delay of gyro steps (0.02, 0.05, 0.1 deg/h at ARW 0.001 and 0.0005) and of a
   300 ug accelerometer step, step at 200 s (block level), with the bound of an ideal test
   (known pre-step mean, known axis): T_min = (z ARW / d)^2;
3. sample level at 100 Hz: integer-count quantisation with carried remainder (0.1 arcsec,
   125 ug*s), engine lines at 13-46 Hz: false alarms and the 300 ug step;
4. the real recording (PSINS lasergyro.csv, if present: ``GYROSERVICE_REALDATA_DIR`` or
   <repo>/../shared/realdata): false alarms, and injected steps.

    python -m benchmarks.fault_bench [--runs N] [--out docs/reports/bench/faults.md]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from gyroservice.constants import MPS2_PER_UG, RAD_S_PER_DPH
from gyroservice.faults import Z_THRESHOLD, BiasStepDetector
from gyroservice.samples import ImuBlock

DEG = math.pi / 180.0
ARW_1 = 0.001 * DEG / 60.0  # rad/sqrt(s)
ARW_05 = 0.0005 * DEG / 60.0
VRW = 10.0 * MPS2_PER_UG  # m/s^2/sqrt(Hz)
W0 = np.array([1.0e-5, 2.0e-5, -6.0e-5])  # a body-frame Earth rate, rad/s (any constant)
F0 = np.array([0.1, -0.2, -9.79])  # gravity in the body, m/s^2


def blocks(rng, T: int, arw: float, gyro_step=None, accel_step=None, t_step: int = 10**9):
    g = W0 + rng.standard_normal((T, 3)) * arw
    a = F0 + rng.standard_normal((T, 3)) * VRW
    if gyro_step is not None:
        g[t_step:] += gyro_step
    if accel_step is not None:
        a[t_step:] += accel_step
    return g, a


def white_profile(arw: float):
    """fog100 with the given ARW (rad/sqrt(s)), VRW 10 ug/sqrt(Hz) and no bias instability:
    the profile of the white sensor simulated here."""
    from gyroservice.config.profiles import load_sensor_profile

    return load_sensor_profile("fog100").model_copy(
        update={
            "gyro_arw_dpsh": arw / DEG * 60.0,
            "accel_vrw_mpsph": VRW * 60.0,
            "gyro_bias_instability_dph": 0.0,
            "accel_bias_instability_ug": 0.0,
        }
    )


def run_blocks(g, a, z_threshold=Z_THRESHOLD, track_level=False, profile=None):
    det = BiasStepDetector(100.0, profile, z_threshold=z_threshold)
    det.track_level = track_level
    first = None
    for k in range(len(g)):
        s = det.add_block_means(k + 1.0, g[k], a[k])
        if s is not None and first is None:
            first = s
    return det, first


def false_alarms(runs: int, T: int, seed: int, profile: bool) -> dict:
    levels = []
    prof = white_profile(ARW_1) if profile else None
    for r in range(runs):
        g, a = blocks(np.random.default_rng(seed + r), T, ARW_1)
        det, _ = run_blocks(g, a, z_threshold=1e9, track_level=True, profile=prof)
        levels.append(det.max_level)
    lv = np.sort(np.asarray(levels))
    med = float(np.median(lv))
    n_eff = math.log(2.0) / (2.0 * stats.norm.sf(med))  # P(max > median) = 1/2
    per_run = 1.0 - (1.0 - 2.0 * stats.norm.sf(Z_THRESHOLD)) ** n_eff
    per_hour = 1.0 - (1.0 - per_run) ** (3600.0 / T)
    z_01h = float(stats.norm.isf(0.5 * (1.0 - (1.0 - 1e-3) ** (T / 3600.0 / n_eff))))
    return {
        "runs": runs,
        "T_s": T,
        "profile": profile,
        "median_level": med,
        "max_level": float(lv[-1]),
        "measured_fa_per_run": float(np.mean(lv >= Z_THRESHOLD)),
        "n_eff": n_eff,
        "model_fa_per_run": per_run,
        "model_fa_per_hour": per_hour,
        "z_for_0.1pct_per_hour": z_01h,
    }


def delays(
    runs: int,
    seed: int,
    arw: float,
    gyro_dph: float | None,
    accel_ug: float | None,
    profile: bool = True,
    t_step: int = 200,
    T: int = 600,
) -> dict:
    d_list = []
    prof = white_profile(arw) if profile else None
    wrong = 0
    for r in range(runs):
        rng = np.random.default_rng(seed + 1000 + r)
        gs = None if gyro_dph is None else np.array([0.0, gyro_dph * RAD_S_PER_DPH, 0.0])
        ac = None if accel_ug is None else np.array([0.0, 0.0, accel_ug * MPS2_PER_UG])
        g, a = blocks(rng, T, arw, gs, ac, t_step)
        _, s = run_blocks(g, a, profile=prof)
        if s is None:
            d_list.append(math.inf)
            continue
        if s.t_detected_s < t_step or (s.sensor, s.axis) != (("gyro", "y") if gyro_dph else ("accel", "z")):
            wrong += 1
        d_list.append(s.t_detected_s - t_step)
    d = np.asarray(d_list)
    sigma1 = arw if gyro_dph is not None else VRW  # noise of a 1 s mean
    size = (gyro_dph * RAD_S_PER_DPH) if gyro_dph is not None else accel_ug * MPS2_PER_UG
    t_min = (Z_THRESHOLD * sigma1 / size) ** 2
    ideal60 = float(stats.norm.sf(Z_THRESHOLD - size * math.sqrt(60.0) / sigma1))
    fin = d[np.isfinite(d)]
    return {
        "runs": runs,
        "profile": profile,
        "arw_dpsh": arw / DEG * 60.0,
        "gyro_dph": gyro_dph,
        "accel_ug": accel_ug,
        "within_60s": float(np.mean(d <= 60.0)),
        "detected": float(np.mean(np.isfinite(d))),
        "median_delay_s": float(np.median(d)) if np.isfinite(np.median(d)) else None,
        "p90_delay_s": float(np.quantile(d, 0.9)) if np.isfinite(np.quantile(d, 0.9)) else None,
        "mean_delay_detected_s": float(fin.mean()) if fin.size else None,
        "wrong_or_early": wrong,
        "ideal_T_min_s": t_min,
        "ideal_p_within_60s": ideal60,
    }


def sample_level(runs: int, seed: int, T_s: float = 400.0) -> dict:
    """100 Hz: white noise + engine lines + carried integer counts, still base."""
    rate = 100.0
    lsb_g, lsb_a = 0.1 * DEG / 3600.0, 125.0 * MPS2_PER_UG
    n = int(T_s * rate)
    t = np.arange(1, n + 1) / rate
    vib_g = np.zeros((n, 3))
    vib_a = np.zeros((n, 3))
    for k, f in enumerate((13.0, 27.0, 46.0)):
        for ax in range(3):
            vib_g[:, ax] += 1.2e-4 * np.sin(2 * np.pi * f * t + k + ax)
            vib_a[:, ax] += 0.015 * np.sin(2 * np.pi * f * t + 2 * k + ax)

    def quant(x, lsb):
        cum = np.round(np.cumsum(x / rate, axis=0) / lsb)
        return np.diff(np.vstack([np.zeros((1, 3)), cum]), axis=0) * lsb * rate

    fa, det_d = 0, []
    for r in range(runs):
        rng = np.random.default_rng(seed + 5000 + r)
        g = W0 + rng.standard_normal((n, 3)) * ARW_1 * math.sqrt(rate) + vib_g
        a = F0 + rng.standard_normal((n, 3)) * VRW * math.sqrt(rate) + vib_a
        for step in (False, True):
            aa = a.copy()
            if step:
                aa[t > 200.0, 1] += 300.0 * MPS2_PER_UG
            b = ImuBlock.from_arrays(t, quant(g, lsb_g), quant(aa, lsb_a))
            det = BiasStepDetector(rate, None)
            found = []
            for k in range(0, n, 50):
                found += det.update(b.select(slice(k, k + 50)))
            if not step:
                fa += bool(found)
            else:
                ok = [s for s in found if (s.sensor, s.axis) == ("accel", "y")]
                det_d.append(ok[0].t_detected_s - 200.0 if ok else math.inf)
    d = np.asarray(det_d)
    return {
        "runs": runs,
        "T_s": T_s,
        "false_alarm_runs": fa,
        "accel300_within_60s": float(np.mean(d <= 60.0)),
        "accel300_median_delay_s": float(np.median(d)),
    }


def real_recording(path: Path) -> dict:
    x = np.loadtxt(path, delimiter=",", skiprows=1)
    t, g, a = x[:, 0], x[:, 1:4], x[:, 4:7]

    def go(acc):
        det = BiasStepDetector(100.0, None)
        found = []
        for k in range(0, len(t), 100):
            found += det.update(ImuBlock.from_arrays(t[k : k + 100], g[k : k + 100], acc[k : k + 100]))
        return det, found

    det, found = go(a)
    out: dict = {
        "duration_s": float(t[-1] - t[0]),
        "false_alarms": len(found),
        "tilts_explained": det.tilts,
        "injected": [],
    }
    for ax, size in ((2, 300.0), (0, 300.0), (1, 300.0), (0, 3000.0), (1, 3000.0)):
        for t0 in (400.0, 900.0, 1400.0):
            acc = a.copy()
            acc[t >= t0, ax] += size * MPS2_PER_UG
            _, f = go(acc)
            hit = [s for s in f if s.sensor == "accel" and s.axis == "xyz"[ax] and s.t_detected_s >= t0]
            out["injected"].append(
                {
                    "axis": "xyz"[ax],
                    "ug": size,
                    "t_s": t0,
                    "delay_s": None if not hit else hit[0].t_detected_s - t0,
                    "other_flags": len(f) - len(hit),
                }
            )
    return out


def realdata_path() -> Path | None:
    env = os.environ.get("GYROSERVICE_REALDATA_DIR")
    d = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
    p = d / "lasergyro.csv"
    return p if p.is_file() else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30, help="Monte Carlo runs per case (default 30)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, help="write the markdown table here (and a .json beside it)")
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    np.seterr(invalid="ignore")
    t0 = time.process_time()
    res: dict = {"z_threshold": Z_THRESHOLD}
    res["false_alarms"] = [
        false_alarms(args.runs * 3, 300, args.seed, True),
        false_alarms(max(4, args.runs // 3), 3600, args.seed + 777, True),
        false_alarms(args.runs * 3, 300, args.seed, False),
    ]
    res["delays"] = [
        delays(args.runs, args.seed, arw, gd, au, prof)
        for arw, gd, au, prof in (
            (ARW_1, 0.02, None, True),
            (ARW_1, 0.05, None, True),
            (ARW_1, 0.1, None, True),
            (ARW_05, 0.02, None, True),
            (ARW_05, 0.05, None, True),
            (ARW_1, None, 300.0, True),
            (ARW_1, 0.1, None, False),
            (ARW_05, 0.05, None, False),
            (ARW_1, None, 300.0, False),
        )
    ]
    res["sample_level"] = sample_level(max(3, args.runs // 5), args.seed)
    p = realdata_path()
    res["real_recording"] = real_recording(p) if p is not None else None
    res["cpu_s"] = time.process_time() - t0
    md = report(res)
    print(md)
    if args.out:
        args.out.write_text(md)
        args.out.with_suffix(".json").write_text(json.dumps(res, indent=1, allow_nan=False, default=_none))
    return 0


def _none(o):
    return None


def _f(x, fmt="{:.3g}"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def report(res: dict) -> str:
    L = [
        "# Bias-step detector: false alarms and detection delay (benchmarks/fault_bench.py)",
        "",
        f"Threshold z = {res['z_threshold']}; CPU {res['cpu_s']:.0f} s.",
        "",
        "## False alarms, white noise (block level, FOG ARW 0.001 deg/sqrt(h), VRW 10 ug/sqrt(Hz))",
        "",
        "| run | profile | runs | median max-z | largest | measured FA/run | N_eff | model FA/run "
        "| model FA/h | z for 0.1 %/h |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["false_alarms"]:
        L.append(
            f"| {r['T_s']} s | {'white' if r['profile'] else 'none'} | {r['runs']} | {r['median_level']:.2f} "
            f"| {r['max_level']:.2f} | "
            f"{r['measured_fa_per_run']:.3f} | {r['n_eff']:.0f} | {r['model_fa_per_run']:.2e} | "
            f"{r['model_fa_per_hour']:.2e} | {r['z_for_0.1pct_per_hour']:.2f} |"
        )
    L += [
        "",
        "## Detection delay (step at 200 s; block level; profile: the white sensor's, or none)",
        "",
        "| step | ARW deg/sqrt(h) | profile | runs | within 60 s | detected in 400 s | median delay s "
        "| 90 % delay s | wrong/early | ideal T_min s | ideal P(60 s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["delays"]:
        step = f"gyro {r['gyro_dph']} deg/h" if r["gyro_dph"] is not None else f"accel {r['accel_ug']:.0f} ug"
        L.append(
            f"| {step} | {r['arw_dpsh']:.4g} | {'white' if r['profile'] else 'none'} | {r['runs']} "
            f"| {r['within_60s']:.2f} | {r['detected']:.2f} | {_f(r['median_delay_s'], '{:.0f}')} "
            f"| {_f(r['p90_delay_s'], '{:.0f}')} | {r['wrong_or_early']} | {r['ideal_T_min_s']:.3g} "
            f"| {r['ideal_p_within_60s']:.2f} |"
        )
    s = res["sample_level"]
    L += [
        "",
        "## Sample level: 100 Hz, carried integer counts (0.1 arcsec, 125 ug*s), engine lines 13-46 Hz",
        "",
        f"{s['runs']} runs of {s['T_s']:.0f} s: false alarms in {s['false_alarm_runs']} runs; "
        f"300 ug accelerometer step flagged within 60 s in {s['accel300_within_60s']:.2f} of the runs "
        f"(median delay {s['accel300_median_delay_s']:.0f} s).",
    ]
    r = res["real_recording"]
    L += ["", "## Real recording (PSINS lasergyro.csv: parked vehicle, engine running, tilt steps)", ""]
    if r is None:
        L.append("Not present (set GYROSERVICE_REALDATA_DIR).")
    else:
        L += [
            f"{r['duration_s']:.0f} s: {r['false_alarms']} false alarms; {r['tilts_explained']} mean changes "
            "explained as tilts (the gyros saw the rotation).",
            "",
            "| injected accel step | at s | delay s | other flags |",
            "|---|---|---|---|",
        ]
        for j in r["injected"]:
            L.append(
                f"| {j['axis']} {j['ug']:.0f} ug | {j['t_s']:.0f} | {_f(j['delay_s'], '{:.0f}')} | "
                f"{j['other_flags']} |"
            )
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
