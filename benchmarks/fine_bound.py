"""The `fine` method against the heading noise bound ARW / (W cos L sqrt T), and its sigma
coverage with bias drift.

1. Noise part: white gyro noise at ARW 0.0005, 0.001, 0.01 deg/sqrt(h) and FOG100-class
   accelerometer noise (10 ug/sqrt(Hz)), no biases, 45 deg N, random heading, 100 Hz:
   RMS heading error / bound over ``--runs`` runs at T = 10, 30, 60, 120, 300 s (coarse for
   reference).
2. Drift: FOG100 turn-on biases and bias instability (the simulator's flicker bank), the
   profile given, random latitude and attitude: fraction |error| < 2 sigma, error/sigma RMS.

Run:  .venv/bin/python -m benchmarks.fine_bound            (writes docs/reports/fine-bound.md + .png)
      .venv/bin/python -m benchmarks.fine_bound --json before.json --runs 50 --no-drift
          (numbers only, e.g. with PYTHONPATH set to an older checkout)
      .venv/bin/python -m benchmarks.fine_bound --before before.json   (adds those as a column;
          default docs/reports/fine-bound-before.json: the INS error-state filter of commit 48423f1)
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

from gyroservice.aligners.base import make_aligner
from gyroservice.config.profiles import load_sensor_profile
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.sim import ImuErrors, Pose, simulate_static

ROOT = Path(__file__).resolve().parent.parent
TIMES_S = (10.0, 30.0, 60.0, 120.0, 300.0)
ARWS_DPSH = (0.0005, 0.001, 0.01)
RATE_HZ = 100.0
LAT_DEG = 45.0


def noise_part(method: str, arw_dpsh: float, duration_s: float, runs: int, seed0: int) -> dict:
    fog = load_sensor_profile("fog100")
    site = Site.from_deg(LAT_DEG)
    arw = np.radians(arw_dpsh) / 60.0
    errors = ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=fog.accel_vrw_mps_sqrt_s)
    e = np.zeros(runs)
    s = np.zeros(runs)
    for k in range(runs):
        rng = np.random.default_rng(seed0 + k)
        pose = Pose(site, rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0, 2 * np.pi))
        al = make_aligner(method, site, None)
        for b in simulate_static(pose, errors, RATE_HZ, duration_s, seed=seed0 + 100_000 + k, block_s=10.0):
            al.update(b)
        sol = al.solution()
        e[k] = sol.error_ned_rad(pose.C_bn)[2]
        s[k] = np.radians(sol.heading_sigma_deg)
    bound = arw / (OMEGA_IE_RAD_S * np.cos(site.latitude_rad) * np.sqrt(duration_s))
    rms = float(np.sqrt(np.mean(e**2)))
    return {
        "rms_over_bound": rms / bound,
        "sigma_over_bound": float(np.median(s)) / bound,
        "rms_ci95": [rms / bound * np.sqrt(runs / c) for c in _chi2_bounds(runs)],
    }


def _chi2_bounds(runs: int) -> tuple[float, float]:
    from scipy.stats import chi2

    return float(chi2.ppf(0.975, runs)), float(chi2.ppf(0.025, runs))


def drift_coverage(duration_s: float, runs: int, seed0: int) -> dict:
    fog = load_sensor_profile("fog100")
    rng = np.random.default_rng(seed0)
    z = np.zeros(runs)
    for k in range(runs):
        site = Site.from_deg(rng.uniform(-60, 60))
        pose = Pose(site, rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 2 * np.pi))
        errors = ImuErrors.from_profile(fog, rng)
        al = make_aligner("fine", site, fog)
        for b in simulate_static(pose, errors, RATE_HZ, duration_s, seed=seed0 + 1000 + k, block_s=10.0):
            al.update(b)
        sol = al.solution()
        z[k] = sol.error_ned_rad(pose.C_bn)[2] / np.radians(sol.heading_sigma_deg)
    return {
        "coverage_2sigma": float(np.mean(np.abs(z) < 2)),
        "normalised_error_rms": float(np.sqrt(np.mean(z**2))),
    }


def plot(res: dict, before: dict | None, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for i, arw in enumerate(ARWS_DPSH):
        key = f"{arw:g}"
        y = [res["noise"][key][f"{t:g}"]["fine"]["rms_over_bound"] for t in TIMES_S]
        lo = [res["noise"][key][f"{t:g}"]["fine"]["rms_ci95"][0] for t in TIMES_S]
        hi = [res["noise"][key][f"{t:g}"]["fine"]["rms_ci95"][1] for t in TIMES_S]
        ax.errorbar(
            TIMES_S,
            y,
            yerr=[np.subtract(y, lo), np.subtract(hi, y)],
            marker="o",
            capsize=3,
            color=f"C{i}",
            label=f"fine, ARW {arw:g} deg/sqrt(h)",
        )
        if before and key in before["noise"]:
            yb = [
                before["noise"][key][f"{t:g}"]["fine"]["rms_over_bound"]
                for t in TIMES_S
                if f"{t:g}" in before["noise"][key]
            ]
            ax.plot(
                TIMES_S[: len(yb)],
                yb,
                ls="--",
                marker="x",
                color=f"C{i}",
                label=f"before (INS error-state KF), ARW {arw:g}",
            )
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(1.2, color="r", lw=0.8, ls=":", label="target 1.2x")
    ax.set_xscale("log")
    ax.set_xticks(TIMES_S, [f"{t:g}" for t in TIMES_S])
    ax.set_xlabel("alignment time T, s")
    ax.set_ylabel("RMS heading error / (ARW / (W cos L sqrt T))")
    ax.set_title(f"fine: noise part against the bound ({res['runs']} runs per point, 95 % CI)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def report(res: dict, before: dict | None) -> str:
    m = res["meta"]
    L = [
        "# Fine alignment at the heading noise bound\n",
        f"Generated on {m['date']} ({m['machine']}, CPython {m['python']}) by `python -m "
        f"benchmarks.fine_bound` in {m['elapsed_s']:.0f} s. Noise only (biases removed): white gyro noise "
        f"at the ARW given, FOG100-class accelerometer noise (10 ug/sqrt(Hz)), {LAT_DEG:g} deg N, random "
        f"heading, roll and pitch within 11 deg, {RATE_HZ:g} Hz, no sensor profile, {res['runs']} runs per "
        "point. The bound is ARW / (W cos L sqrt T); the accelerometer term VRW tan L / (g sqrt T) is "
        "below 0.2 % of it here.\n",
        "![fine noise part against the bound](fine-bound.png)\n",
        "| ARW deg/sqrt(h) | T s | fine RMS / bound (95 % CI) | fine sigma / bound | coarse RMS / bound |"
        + (" before: INS error-state KF |" if before else ""),
        "|---|---|---|---|---|" + ("---|" if before else ""),
    ]
    for arw in ARWS_DPSH:
        key = f"{arw:g}"
        for t in TIMES_S:
            r = res["noise"][key][f"{t:g}"]
            f, c = r["fine"], r["coarse"]
            row = (
                f"| {arw:g} | {t:g} | {f['rms_over_bound']:.2f} "
                f"({f['rms_ci95'][0]:.2f}-{f['rms_ci95'][1]:.2f}) | "
                f"{f['sigma_over_bound']:.3f} | {c['rms_over_bound']:.2f} |"
            )
            if before:
                b = before["noise"].get(key, {}).get(f"{t:g}")
                row += f" {b['fine']['rms_over_bound']:.2f} |" if b else " - |"
            L.append(row)
    L.append("")
    L.append(
        "`fine` and `coarse` see the same data (same seeds): their heading is the same to the second order "
        "of "
        "what the bias priors add, so the columns agree run for run; what `fine` adds is the estimate of the "
        "observable biases and the sigma of the true error from its covariance.\n"
    )
    if before:
        L.append(
            f"The 'before' column is the same benchmark ({before['runs']} runs per point) run on commit "
            f"{before['meta'].get('commit', '?')} (the zero-velocity INS error-state Kalman filter with bias "
            "random "
            "walks, 0.1 s bins, a 10 s TRIAD start; at 10 s it had not started and reported that TRIAD).\n"
        )
    if res.get("drift"):
        L += [
            "## With bias drift\n",
            "FOG100 turn-on biases (0.02 deg/h, 50 ug) and bias instability (0.005 deg/h, 10 ug: the "
            "simulator's flicker bank), the profile given, random latitude (-60..60 deg) and attitude, "
            f"{res['drift_runs']} runs per T. A calibrated Gaussian sigma gives 0.954 and 1.00; "
            "the target band is 0.90-0.98.\n",
            "| T s | fraction abs(error) < 2 sigma | RMS of error/sigma |",
            "|---|---|---|",
        ]
        for t in TIMES_S:
            d = res["drift"][f"{t:g}"]
            L.append(f"| {t:g} | {d['coverage_2sigma']:.3f} | {d['normalised_error_rms']:.2f} |")
        L.append("")
    L.append("Why the filter is where it is: docs/design/alignment.md, 'Fine alignment at the noise bound'.")
    return "\n".join(L) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=100, help="runs per (ARW, T) for the noise part")
    ap.add_argument("--drift-runs", type=int, default=200, help="runs per T with drift")
    ap.add_argument("--no-drift", action="store_true")
    ap.add_argument("--no-coarse", action="store_true")
    ap.add_argument("--arw", type=float, nargs="*", default=None, help="ARW values, deg/sqrt(h)")
    ap.add_argument("--json", type=Path, help="write the numbers here instead of docs/")
    ap.add_argument(
        "--before",
        type=Path,
        default=ROOT / "docs" / "reports" / "fine-bound-before.json",
        help="numbers of an earlier run to show alongside (default: the INS filter's, commit 48423f1)",
    )
    ap.add_argument("--commit", default="", help="label of the code measured (for --json)")
    args = ap.parse_args()
    global ARWS_DPSH  # noqa: PLW0603 - --arw replaces the module's default noise grid for this run
    if args.arw:
        ARWS_DPSH = tuple(args.arw)
    t0 = time.perf_counter()
    res: dict = {"runs": args.runs, "noise": {}, "meta": {"commit": args.commit}}
    methods = ["fine"] + ([] if args.no_coarse else ["coarse"])
    for i, arw in enumerate(ARWS_DPSH):
        res["noise"][f"{arw:g}"] = {}
        for j, t in enumerate(TIMES_S):
            res["noise"][f"{arw:g}"][f"{t:g}"] = {
                m: noise_part(m, arw, t, args.runs, 1000 * (10 * i + j)) for m in methods
            }
            print(
                f"ARW {arw:g} T {t:g}: "
                + ", ".join(
                    f"{m} {v['rms_over_bound']:.2f}" for m, v in res["noise"][f"{arw:g}"][f"{t:g}"].items()
                ),
                flush=True,
            )
    if not args.no_drift:
        res["drift_runs"] = args.drift_runs
        res["drift"] = {}
        for j, t in enumerate(TIMES_S):
            res["drift"][f"{t:g}"] = drift_coverage(t, args.drift_runs, 50_000 + 1000 * j)
            print(f"drift T {t:g}: {res['drift'][f'{t:g}']}", flush=True)
    res["meta"].update(
        {
            "date": date.today().isoformat(),
            "machine": platform.machine(),
            "python": platform.python_version(),
            "elapsed_s": time.perf_counter() - t0,
        }
    )
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
        return 0
    before = json.loads(args.before.read_text()) if args.before and args.before.exists() else None
    (ROOT / "docs" / "reports" / "fine-bound.json").write_text(json.dumps(res, indent=1))
    plot(res, before, ROOT / "docs" / "reports" / "fine-bound.png")
    (ROOT / "docs" / "reports" / "fine-bound.md").write_text(report(res, before))
    print(f"wrote docs/reports/fine-bound.md, .png ({res['meta']['elapsed_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
