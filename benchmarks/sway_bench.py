"""Swaying-base bench: method ``sway`` (and the static ``coarse`` and ``fine`` with the
motion gate off, for comparison) on quay, settle and surge motion; writes
docs/reports/bench/sway.md and its plots.

Usage:  python -m benchmarks.sway_bench [--runs 30] [--out docs/reports/bench]

Noise only (ARW, VRW; no biases): the error is compared with the still-base noise
bound ARW / (W cos L sqrt(T)) (the floor term is zero here) and with the swaying-base
bound (:func:`gyroservice.aligners.sway_model.swaying_base_bound_rad`, the Cramer-Rao
bound when the hull's attitude is not known to be fixed to the Earth; docs/design/alignment.md,
"The swaying-base bound"). Sections: per case and window length; a VRW sweep that tests
the bound; the surge per window length against the Cramer-Rao bound with a known
narrow-band surge spectrum; sigma coverage and normalised innovations.
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from gyroservice.aligners.base import make_aligner
from gyroservice.aligners.sway import SwayAligner
from gyroservice.aligners.sway_filter import displacement_model, expm, lyapunov
from gyroservice.aligners.sway_model import swaying_base_bound_rad
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.errors import AlignmentError
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

DEG = np.pi / 180.0
G0 = 9.80665
TIMES_S = (60, 120, 180, 240, 300)
MOTIONS = ("quay", "settle", "quay-surge", "quay-surge-random")
ARWS_DPSH = (0.0005, 0.001)
LATS_DEG = (45.0, 60.0)
SURGE_SIGMA_M = 0.2 / np.sqrt(2)  # m, rms surge of quay-surge-random (0.2 m amplitude)
VRW_UG = 10.0  # ug/sqrt(Hz), the fog100 profile's
SWEEP_VRW_UG = (1.0, 3.0, 10.0, 30.0)
SWEEP_TIMES_S = (60, 120, 300)
STATIC = ("coarse", "fine")
RATE_HZ = 100.0
DISPLACEMENT_DAMPING = 0.15  # the sway aligner's default displacement_damping
#: the previous `sway` (session 4: no answer from the filter before the coarse gate passes) on quay-surge
#: (ARW 0.001, 45 deg N, 30 runs): /still per window, for the record
PREVIOUS_SURGE = {60: 66.25, 120: 2.13, 180: 1.48, 240: 1.32, 300: 1.27}


def still_bound_rad(arw, site, T):
    return arw / (OMEGA_IE_RAD_S * np.cos(site.latitude_rad) * np.sqrt(T))


def profile(arw, vrw):
    return SimpleNamespace(
        gyro_arw_rad_sqrt_s=arw,
        accel_vrw_mps_sqrt_s=vrw,
        gyro_bias_sigma_rad_s=1e-12,
        accel_bias_sigma_mps2=1e-12,
        gyro_bias_instability_rad_s=0.0,
        accel_bias_instability_mps2=0.0,
    )


def one_case(motion, arw_dpsh, lat_deg, runs, vrw_ug=VRW_UG, times=TIMES_S, static=STATIC):
    """Heading errors (deg) of `sway` and the static methods at each window length."""
    site = Site.from_deg(lat_deg)
    arw, vrw = arw_dpsh * DEG / 60.0, vrw_ug * 1e-6 * G0
    prof = profile(arw, vrw)
    err = np.full((runs, len(times)), np.nan)
    sig = np.full_like(err, np.nan)
    err_static = {m: np.full_like(err, np.nan) for m in static}
    nis = np.zeros((runs, 3))
    for r in range(runs):
        rng = np.random.default_rng(10_000 * int(lat_deg) + 7 * r + int(arw_dpsh * 1e4))
        traj = Trajectory(
            site,
            rng.normal(0, 0.03),
            rng.normal(0, 0.03),
            rng.uniform(0, 2 * np.pi),
            named_motion(motion).with_phases(rng),
        )
        al = SwayAligner(site, prof)
        others = {m: make_aligner(m, site) for m in static}  # their answer does not depend on a profile
        for b in simulate_trajectory(
            traj,
            ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=vrw),
            RATE_HZ,
            max(times),
            seed=r,
            block_s=60.0,
        ):
            al.update(b)
            for o in others.values():
                o.update(b)
            T = int(round(al.t_last))
            if T not in times:
                continue
            i = times.index(T)
            C_true = traj.C_bn(al.t_last)
            s = al.solution()
            err[r, i] = np.degrees(attitude_error_ned(s.C_bn, C_true)[2])
            sig[r, i] = s.heading_sigma_deg
            for m, o in others.items():
                with contextlib.suppress(AlignmentError):
                    err_static[m][r, i] = np.degrees(attitude_error_ned(o.solution().C_bn, C_true)[2])
        nis[r] = al.solution().details.get("innovation_nis_mean", [np.nan] * 3)
    T = np.array(times, float)
    return {
        "motion": motion,
        "arw": arw_dpsh,
        "lat": lat_deg,
        "vrw": vrw_ug,
        "times": times,
        "rms": np.sqrt(np.mean(err**2, 0)),
        "still": np.degrees(still_bound_rad(arw, site, T)),
        "sway": np.degrees([swaying_base_bound_rad(arw, vrw, site, t) for t in T]),
        "cover": np.mean(np.abs(err) < 2 * sig, 0),
        "sigma": np.sqrt(np.mean(sig**2, 0)),
        "static": {m: np.sqrt(np.nanmean(e**2, 0)) for m, e in err_static.items()},
        "nis": np.nanmean(nis, 0),
    }


def surge_bound_deg(
    arw, vrw, site, T, sigma_m=SURGE_SIGMA_M, period_s=25.0, rel_bw=0.3, n=24, dt=1.0, model_damping=None
):
    """Cramer-Rao bound of the heading (deg) with the narrow-band surge of
    ``quay-surge-random`` along north (the worst heading) and its spectrum known
    exactly: generalised least squares of the north position in n0,
    y(t) = c + u0 t + (tilt) t^2 + (g W cos L psi / 6) t^3 + noise, the noise the
    accelerometers' double-integrated white noise, the gyros' triple-integrated
    random walk (times g) and the surge (covariance sigma^2 mean_k cos(w_k tau)).
    ``model_damping``: the surge is instead the filter's displacement model (two band-pass
    resonators of that damping, :func:`gyroservice.aligners.sway_filter.displacement_model`)
    at the true period and RMS: the best an estimator can do that believes that model."""
    g, w_h = site.gravity_mps2, OMEGA_IE_RAD_S * np.cos(site.latitude_rad)
    t = dt * np.arange(1, int(T / dt) + 1)
    mn, mx = np.minimum.outer(t, t), np.maximum.outer(t, t)
    K = vrw**2 * mn**2 * (3 * mx - mn) / 6  # double integral of white noise
    xg, wg = np.polynomial.legendre.leggauss(8)  # triple integral: q int_0^min (t-x)^2 (s-x)^2 / 4 dx, exact
    for x_, w_ in zip(xg, wg, strict=False):
        x = 0.5 * mn * (x_ + 1)
        K = K + (g * arw) ** 2 * 0.5 * mn * w_ * (mx - x) ** 2 * (mn - x) ** 2 / 4
    if sigma_m > 0 and model_damping is not None:
        F, b, c = displacement_model(2 * np.pi / period_s, model_damping)
        X, Phi = lyapunov(F, np.outer(b, b)), expm(F * dt)
        acov, state = [], X @ c  # R(k dt) = c Phi^k X c (stationary, var(e) = 1)
        for _ in range(len(t)):
            acov.append(float(c @ state))
            state = Phi @ state
        lag = np.abs(np.subtract.outer(np.arange(len(t)), np.arange(len(t))))
        K = K + sigma_m**2 * np.array(acov)[lag]
    elif sigma_m > 0:
        f = (1.0 + rel_bw * ((np.arange(n) + 0.5) / n - 0.5)) / period_s
        tau = np.subtract.outer(t, t)
        K = K + sigma_m**2 * np.mean([np.cos(2 * np.pi * fk * tau) for fk in f], axis=0)
    X = np.column_stack([np.ones_like(t), t, t**2, t**3])
    var_b3 = np.linalg.inv(X.T @ np.linalg.solve(K + 1e-10 * np.eye(len(t)), X))[3, 3]
    return float(np.degrees(6.0 * np.sqrt(var_b3) / (g * w_h)))


def _table(res):
    static = list(res["static"])
    head = (
        "| T (s) | sway RMS | still bound | /still | sway bound | /sway-bound | sigma RMS | 2-sigma | "
        + " | ".join(f"{m} RMS" for m in static)
        + " |"
    )
    lines = [head, "|" + "---|" * (8 + len(static))]
    for i, T in enumerate(res["times"]):
        lines.append(
            f"| {T} | {res['rms'][i]:.4f} | {res['still'][i]:.4f} | {res['rms'][i] / res['still'][i]:.2f} | "
            f"{res['sway'][i]:.4f} | {res['rms'][i] / res['sway'][i]:.2f} | {res['sigma'][i]:.4f} | "
            f"{res['cover'][i]:.2f} | " + " | ".join(f"{res['static'][m][i]:.3f}" for m in static) + " |"
        )
    return lines


def write_report(results, sweep, surge, out: Path, runs: int, elapsed_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    L = [
        "# Bench: heading on a swaying base (method `sway`)",
        "",
        f"Generated by `benchmarks/sway_bench.py` on {time.strftime('%Y-%m-%d')} ({platform.machine()}, "
        f"CPython {platform.python_version()}; {elapsed_s:.0f} s). {runs} Monte Carlo runs per case, "
        f"{RATE_HZ:g} Hz, random mean attitude (roll, pitch 1.7 deg 1-sigma, any heading) and random "
        f"motion phases. Noise only: ARW as given, VRW {VRW_UG:g} ug/sqrt(Hz) (the fog100 profile's) "
        "unless swept, no biases, so the still-base bound is its noise term ARW/(W cos L sqrt(T)) (the "
        "floor is zero). Error = down component of the attitude-error rotation vector in NED, at the "
        f"latest sample, against the true attitude at that sample. An RMS over {runs} runs scatters by "
        f"~{100 / np.sqrt(2 * runs):.0f} % (1 sigma).",
        "",
        "Motions (gyroservice.sim.trajectory): quay = roll 3 deg / 10 s, pitch 1 deg / 6.7 s, yaw 0.5 deg "
        "/ 20 s, heave 0.3 m / 8 s; quay-surge = the same plus surge 0.2 m / 25 s; "
        "settle = ISO 22090-1 table, roll 5 deg / 15 s, pitch 5 deg / 6 s; "
        "quay-surge-random = quay-surge with every term a narrow-band random process (24 random-phase "
        "components over +-15 % of its frequency, the same variance): what a sea does, with no exact "
        "period to lean on.",
        "",
        "Bounds: `still bound` ARW/(W cos L sqrt(T)); `sway bound` the swaying-base bound "
        "ARW/(W cos L) / sqrt(T - 2 tau tanh(T / 2 tau)), tau = VRW/(g ARW) (the Cramer-Rao bound when the "
        "hull's "
        "attitude to the Earth is free: gravity's apparent rotation seen through both the gyros' random walk "
        "and "
        'the accelerometers\' white noise; docs/design/alignment.md, "The swaying-base bound"). '
        "It is 2.3x / 1.5x / 1.14x "
        "the still-base bound at 60 / 120 / 300 s for ARW 0.001 deg/sqrt(h), 4.1x / 2.3x / 1.34x for 0.0005. "
        "The same cases with navigation-grade accelerometers (2 ug/sqrt(Hz)), where R-SWAY's ratios to the "
        "still-base bound are within the bound: docs/reports/bench/sway-accel-grade.md.",
        "",
        "Columns: `sway` RMS (deg) and its ratios; `sigma RMS` the reported sigma; "
        "`2-sigma` the fraction of runs with |err| < 2 x the reported sigma; "
        "`coarse`, `fine` the static methods fed the same data with the motion gate off (they answer with "
        "the mean pose, or worse).",
        "",
    ]
    L += ["## Heading error against window length", ""]
    for res in results:
        L += (
            [f"### {res['motion']}, ARW {res['arw']} deg/sqrt(h), latitude {res['lat']:g} deg", ""]
            + _table(res)
            + [""]
        )
    L += ["![heading error vs window length](sway_heading_error.png)", ""]

    L += [
        "## Is the swaying-base bound right? VRW sweep",
        "",
        f"quay, ARW 0.001 deg/sqrt(h), 45 deg N, {runs} runs per VRW. "
        "If the bound is the right one, `sway`/bound "
        "stays near 1 across the sweep while `sway`/still follows bound/still, which falls to 1 as VRW -> 0.",
        "",
        "| VRW (ug/sqrt(Hz)) | T (s) | sway RMS | still bound | sway bound | bound/still | sway/still "
        "| sway/bound | 2-sigma |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for res in sweep:
        for i, T in enumerate(res["times"]):
            L.append(
                f"| {res['vrw']:g} | {T} | {res['rms'][i]:.4f} | {res['still'][i]:.4f} "
                f"| {res['sway'][i]:.4f} | "
                f"{res['sway'][i] / res['still'][i]:.2f} | {res['rms'][i] / res['still'][i]:.2f} | "
                f"{res['rms'][i] / res['sway'][i]:.2f} | {res['cover'][i]:.2f} |"
            )
    L += ["", "![VRW sweep](sway_vrw_sweep.png)", ""]

    L += [
        "## Surge per window length",
        "",
        "Ratio to the still-base bound, ARW 0.001 deg/sqrt(h) (45 / 60 deg N), against `surge CRB`: the "
        "Cramer-Rao bound with the narrow-band surge of quay-surge-random along north (the worst heading) "
        "and its spectrum known exactly, also as a ratio to the still-base bound; "
        "`model CRB`: the same bound with the surge taken to be the filter's own displacement model (two "
        f"band-pass resonators, damping {DISPLACEMENT_DAMPING:g}) at the true period and RMS: what an "
        "estimator that believes that model can reach (the latitude drops out of both ratios); "
        "the previous `sway` (session 4: no filter answer before the coarse gate passed) on quay-surge "
        "for the record.",
        "",
        "| T (s) | quay-surge 45 | quay-surge 60 | quay-surge-random 45 | quay-surge-random 60 | surge CRB | "
        "model CRB | previous (quay-surge 45) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    by = {(r["motion"], r["arw"], r["lat"]): r for r in results}
    for i, T in enumerate(TIMES_S):
        cells = [
            by[(m, 0.001, lat)]["rms"][i] / by[(m, 0.001, lat)]["still"][i]
            for m in ("quay-surge", "quay-surge-random")
            for lat in LATS_DEG
        ]
        L.append(
            f"| {T} | "
            + " | ".join(f"{c:.2f}" for c in cells)
            + " | "
            + " | ".join(f"{surge[k][i]:.2f}" for k in ("exact", "model"))
            + f" | {PREVIOUS_SURGE[T]:.2f} |"
        )
    L += [""]

    cov = np.concatenate([r["cover"] for r in results + sweep])
    L += [
        "## Sigma and innovations",
        "",
        f"- 2-sigma coverage over all {len(cov)} case x window cells: mean {cov.mean():.2f}, min "
        f"{cov.min():.2f}, max {cov.max():.2f} (R-SWAY: 0.90-0.98).",
        "- Normalised innovations of the filter (nu^2 / S per n0 axis N, E, D, mean over the epochs, then "
        "over the "
        "runs; 1 = the filter's model of the data is exact, below 1 = it expects more than it sees):",
        "",
    ]
    for res in results:
        if res["arw"] == 0.001 and res["lat"] == LATS_DEG[0]:
            L.append(f"  - {res['motion']}: " + ", ".join(f"{x:.2f}" for x in res["nis"]))
    L += [
        "",
        "## Summary",
        "",
        "Ratio to the still-base bound at 120 s and 300 s (R-SWAY: quay <= 1.3, settle <= 1.5, quay-surge "
        "<= 1.3 at 300 s), and to the swaying-base bound:",
        "",
    ]
    for res in results:
        r, q = res["rms"] / res["still"], res["rms"] / res["sway"]
        L.append(
            f"- {res['motion']}, ARW {res['arw']}, {res['lat']:g} deg: /still 120 s {r[1]:.2f}, 300 s "
            f"{r[4]:.2f}; /sway-bound 120 s {q[1]:.2f}, 300 s {q[4]:.2f} (60 s {q[0]:.2f})"
        )
    L.append("")
    (out / "sway.md").write_text("\n".join(L) + "\n")

    fig, axes = plt.subplots(1, len(MOTIONS), figsize=(17, 4.4), sharey=True)
    for ax, motion in zip(axes, MOTIONS, strict=False):
        for res in results:
            if res["motion"] != motion or res["lat"] != LATS_DEG[0]:
                continue
            lab = f"ARW {res['arw']}"
            ax.loglog(TIMES_S, res["rms"], "o-", label=f"sway, {lab}")
            for m, mk in zip(res["static"], ("x:", "+:"), strict=False):
                ax.loglog(TIMES_S, res["static"][m], mk, label=f"{m} (gate off), {lab}")
            ax.loglog(TIMES_S, res["still"], "k--", lw=0.8, label=f"still-base bound, {lab}")
            ax.loglog(TIMES_S, res["sway"], "k-", lw=0.6, label=f"swaying-base bound, {lab}")
        ax.set_title(f"{motion}, {LATS_DEG[0]:g} deg N")
        ax.set_xlabel("window T (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("heading error RMS (deg)")
    axes[-1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "sway_heading_error.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, T in enumerate(SWEEP_TIMES_S):
        v = [r["vrw"] for r in sweep]
        ax.semilogx(
            v, [r["rms"][i] / r["sway"][i] for r in sweep], "o-", label=f"sway / swaying-base bound, {T} s"
        )
        ax.semilogx(
            v, [r["rms"][i] / r["still"][i] for r in sweep], "x:", label=f"sway / still-base bound, {T} s"
        )
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("accelerometer VRW (ug/sqrt(Hz))")
    ax.set_ylabel("heading RMS / bound")
    ax.set_title("quay, ARW 0.001 deg/sqrt(h), 45 deg N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "sway_vrw_sweep.png", dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--out", default="docs/reports/bench")
    args = ap.parse_args(argv)
    t0 = time.time()
    results = []
    cases = [(m, a, lat) for m in MOTIONS for a in ARWS_DPSH for lat in LATS_DEG]
    for k, (m, a, lat) in enumerate(cases):
        results.append(one_case(m, a, lat, args.runs))
        r = results[-1]
        print(
            f"[{k + 1}/{len(cases)}] {m} ARW {a} lat {lat:g}: /sway-bound "
            f"{np.round(r['rms'] / r['sway'], 2)} /still {np.round(r['rms'] / r['still'], 2)} cover "
            f"{np.round(r['cover'], 2)} ({time.time() - t0:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    sweep = []
    for v in SWEEP_VRW_UG:
        sweep.append(one_case("quay", 0.001, 45.0, args.runs, vrw_ug=v, times=SWEEP_TIMES_S, static=()))
        r = sweep[-1]
        print(
            f"[sweep] VRW {v:g}: /sway-bound {np.round(r['rms'] / r['sway'], 2)} ({time.time() - t0:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    arw, vrw = 0.001 * DEG / 60.0, VRW_UG * 1e-6 * G0
    site = Site.from_deg(LATS_DEG[0])
    surge = {
        k: [
            surge_bound_deg(arw, vrw, site, T, model_damping=z) / np.degrees(still_bound_rad(arw, site, T))
            for T in TIMES_S
        ]
        for k, z in (("exact", None), ("model", DISPLACEMENT_DAMPING))
    }
    write_report(results, sweep, surge, Path(args.out), args.runs, time.time() - t0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
