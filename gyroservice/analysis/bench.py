"""``gyroservice bench``: the paper's comparison, measured against the physical limit.

Setup (the paper's lab case): FOG100-class noise (sensor profile ``fog100``), the
paper's 50 scenarios (Tables 1-3: site, attitude, scale factors, misalignments,
biases), 100 Hz, T_f = 0.05 s. Every aligner is streamed the same data and asked
for its solution at 10, 30, 60, 120 and 300 s.

The theoretical heading error (down component of the attitude-error rotation
vector) of one stationary position is, per scenario,

    floor  = -eps_E / (W cos L) + nab_E tan L / g    (deterministic, from the
                                                    scenario's N-frame errors)
    noise  =  ARW / (W cos L sqrt(T))                (1 sigma)

Writes report.md, coverage.md, summary.json (the tables' numbers) and PNG plots to the output
folder; the per-scenario raw runs only to ``raw`` when asked (``gyroservice bench --raw FILE``).
"""

from __future__ import annotations

import platform
import time
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import jsonsafe
from .._extras import require_analysis
from ..aligners.base import make_aligner
from ..config import SensorProfile, load_sensor_profile
from ..constants import MPS2_PER_UG, OMEGA_IE_RAD_S, RAD_S_PER_DPH
from ..jsonsafe import nonfinite_paths
from ..sim import ImuErrors, Pose, Scenario, effective_errors_ned, paper_scenarios, simulate_static

require_analysis("gyroservice bench", "tqdm", "matplotlib")  # one line (exit 2), not a traceback
from tqdm import tqdm  # noqa: E402

TIMES_S = (10, 30, 60, 120, 300)
RATE_HZ = 100.0
TF_S = 0.05
METHODS: dict[str, tuple[str, dict[str, Any]]] = {  # name: (aligner, its keyword options)
    "coarse": ("coarse", {}),
    "coarse-direct": ("coarse-direct", {}),
    "differential": ("differential", {"tf_s": TF_S, "coarse": "triad"}),
    "differential-direct": ("differential", {"tf_s": TF_S, "coarse": "direct"}),
    "fine": ("fine", {}),
}


def theory(scenario: Scenario, arw_rad_sqrt_s: float) -> dict[str, Any]:
    site = scenario.pose.site
    lat = site.latitude_rad
    eps, nab = effective_errors_ned(scenario.pose, scenario.errors)
    wh = OMEGA_IE_RAD_S * np.cos(lat)
    floor = -eps[1] / wh + nab[1] * np.tan(lat) / site.gravity_mps2
    return {
        "floor_rad": float(floor),
        "noise_1s_rad": float(arw_rad_sqrt_s / wh),
        "eps_ned_dph": (eps / RAD_S_PER_DPH).tolist(),
        "nab_ned_ug": (nab / MPS2_PER_UG).tolist(),
    }


def run_scenarios(profile: SensorProfile, scenarios: Iterable[Scenario], seed0: int = 1000) -> dict[str, Any]:
    arw, vrw = profile.gyro_arw_rad_sqrt_s, profile.accel_vrw_mps_sqrt_s
    # the paper's error model is constant errors plus white noise, and so is the simulated
    # data here: the aligners (the Kalman filter's process noise) are told so
    profile = profile.model_copy(update={"gyro_bias_instability_dph": 0.0, "accel_bias_instability_ug": 0.0})
    rows = []
    for sc in tqdm(scenarios, desc="paper scenarios", unit="scenario"):
        errors = replace(sc.errors, gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=vrw)
        aligners = {k: make_aligner(m, sc.pose.site, profile, **o) for k, (m, o) in METHODS.items()}
        C_true = sc.pose.C_bn
        th = theory(sc, arw)
        row = {
            "scenario": sc.number,
            "latitude_deg": sc.pose.site.latitude_deg,
            **th,
            "results": {k: {} for k in METHODS},
        }
        t_done = 0.0
        for block in simulate_static(
            sc.pose, errors, RATE_HZ, max(TIMES_S), seed=seed0 + sc.number, block_s=10.0
        ):
            for a in aligners.values():
                a.update(block)
            t_done += len(block) / RATE_HZ
            if round(t_done) in TIMES_S:
                for k, a in aligners.items():
                    sol = a.solution()
                    phi = sol.error_ned_rad(C_true)
                    rec = {
                        "phi_ned_rad": phi.tolist(),
                        "heading_sigma_rad": float(np.radians(sol.heading_sigma_deg)),
                    }
                    if "stage3_minus_stage1_ned_rad" in sol.details:
                        rec["stage_shift_rad"] = float(
                            np.linalg.norm(sol.details["stage3_minus_stage1_ned_rad"])
                        )
                        rec["gyro_bias_ned_dph"] = sol.gyro_bias_ned_dph
                        rec["accel_bias_ned_ug"] = sol.accel_bias_ned_ug
                    row["results"][k][str(round(t_done))] = rec
        rows.append(row)
    return {"rows": rows}


def slope_monte_carlo(profile: SensorProfile, runs: int, seed0: int = 5000) -> dict[str, Any]:
    """Noise-only Monte Carlo at 45 N: RMS heading error against T, fitted slope in log-log."""
    from ..earth import Site
    from ..sim import Pose

    pose = Pose(Site.from_deg(45.0), 0.02, -0.01, np.radians(30.0))
    errors = ImuErrors(
        gyro_arw_rad_sqrt_s=profile.gyro_arw_rad_sqrt_s, accel_vrw_mps_sqrt_s=profile.accel_vrw_mps_sqrt_s
    )
    errs: dict[str, dict[int, list[float]]] = {
        k: {t: [] for t in TIMES_S} for k in ("coarse", "differential")
    }
    for r in tqdm(range(runs), desc="1/sqrt(T) Monte Carlo", unit="run"):
        al = {
            "coarse": make_aligner("coarse", pose.site),
            "differential": make_aligner("differential", pose.site, tf_s=TF_S),
        }
        t_done = 0.0
        for block in simulate_static(pose, errors, RATE_HZ, max(TIMES_S), seed=seed0 + r, block_s=10.0):
            for a in al.values():
                a.update(block)
            t_done += len(block) / RATE_HZ
            if round(t_done) in TIMES_S:
                for k, a in al.items():
                    errs[k][round(t_done)].append(a.solution().error_ned_rad(pose.C_bn)[2])
    out: dict[str, Any] = {}
    wh = OMEGA_IE_RAD_S * np.cos(pose.site.latitude_rad)
    for k, d in errs.items():
        rms = np.array([np.sqrt(np.mean(np.square(d[t]))) for t in TIMES_S])
        slope = float(np.polyfit(np.log(TIMES_S), np.log(rms), 1)[0])
        out[k] = {
            "rms_rad": rms.tolist(),
            "slope": slope,
            "theory_rad": [profile.gyro_arw_rad_sqrt_s / (wh * np.sqrt(t)) for t in TIMES_S],
        }
    out["runs"] = runs
    return out


def coverage_monte_carlo(
    profile: SensorProfile, runs: int, duration_s: float = 60.0, seed0: int = 9000
) -> dict[str, Any]:
    """Biases drawn from the profile, random attitude and latitude: how often |error| < 2 sigma."""
    from ..earth import Site
    from ..sim import Pose

    hits = {k: 0 for k in METHODS}
    ratios: dict[str, list[float]] = {k: [] for k in METHODS}
    rng = np.random.default_rng(seed0)
    for r in tqdm(range(runs), desc="sigma coverage Monte Carlo", unit="run"):
        lat = rng.uniform(-60, 60)
        pose = Pose(
            Site.from_deg(lat, 0.0, rng.uniform(0, 3000)),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-1.4, 1.4),
            rng.uniform(0, 2 * np.pi),
        )
        errors = ImuErrors.from_profile(profile, rng)
        al = {k: make_aligner(m, pose.site, profile, **o) for k, (m, o) in METHODS.items()}
        for block in simulate_static(pose, errors, RATE_HZ, duration_s, seed=seed0 + r, block_s=10.0):
            for a in al.values():
                a.update(block)
        for k, a in al.items():
            sol = a.solution()
            e = sol.error_ned_rad(pose.C_bn)[2]
            s = np.radians(sol.heading_sigma_deg)
            hits[k] += int(abs(e) < 2 * s)
            ratios[k].append(float(e / s))
    return {
        "runs": runs,
        "duration_s": duration_s,
        "coverage_2sigma": {k: hits[k] / runs for k in METHODS},
        "normalised_error_rms": {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in ratios.items()},
    }


# ---------------------------------------------------------------- two-position
TP_FIRST_S, TP_TURN_S, TP_SECOND_S, TP_TURN_DEG = 60.0, 10.0, 60.0, 180.0
TP_EPS_NED_DPH = (0.0, 0.05, 0.0)  # the case: eps_E = 0.05 deg/h
TP_ARW_DPSH = 0.0005
TP_ANGLES_DEG = (30.0, 60.0, 90.0, 120.0, 180.0)


def _tp_case(profile: SensorProfile) -> tuple[Pose, ImuErrors]:
    from ..earth import Site
    from ..sim import Pose

    pose = Pose(Site.from_deg(45.0), 0.02, -0.01, np.radians(30.0))
    errors = ImuErrors(
        gyro_bias_rad_s=pose.C_bn @ (np.array(TP_EPS_NED_DPH) * RAD_S_PER_DPH),
        gyro_arw_rad_sqrt_s=np.radians(TP_ARW_DPSH) / 60.0,
        accel_vrw_mps_sqrt_s=profile.accel_vrw_mps_sqrt_s,
    )
    return pose, errors


def two_position_monte_carlo(
    profile: SensorProfile, runs: int, sweep_runs: int, seed0: int = 12000
) -> dict[str, Any]:
    """The issue's case, two-position against the single-position methods on the same
    data (these get the final 60 s window), and the turn-angle sweep."""
    from ..sim.two_position import final_pose, simulate_two_position

    pose, errors = _tp_case(profile)
    lat = pose.site.latitude_rad
    floor = -TP_EPS_NED_DPH[1] * RAD_S_PER_DPH / (OMEGA_IE_RAD_S * np.cos(lat))
    keys = ["two-position", *METHODS]
    err: dict[str, list[float]] = {k: [] for k in keys}
    sig: dict[str, list[float]] = {k: [] for k in keys}
    t_split = TP_FIRST_S + TP_TURN_S
    for r in tqdm(range(runs), desc="two-position vs single position", unit="run"):
        C2 = final_pose(pose, TP_TURN_DEG).C_bn
        al = {"two-position": make_aligner("two-position", pose.site)}
        al.update({k: make_aligner(m, pose.site, None, **o) for k, (m, o) in METHODS.items()})
        for b in simulate_two_position(
            pose,
            errors,
            RATE_HZ,
            TP_FIRST_S,
            TP_TURN_DEG,
            TP_TURN_S,
            TP_SECOND_S,
            seed=seed0 + r,
            block_s=10.0,
        ):
            al["two-position"].update(b)
            late = b.select(b.t_s >= t_split)
            if len(late):
                for k in METHODS:
                    al[k].update(late)
        for k, a in al.items():
            sol = a.solution()
            err[k].append(float(sol.error_ned_rad(C2)[2]))
            sig[k].append(float(np.radians(sol.heading_sigma_deg)))
    table = {}
    for k in keys:
        e, sg = np.array(err[k]), np.array(sig[k])
        table[k] = {
            "heading_rms_deg": float(np.degrees(np.sqrt(np.mean(e**2)))),
            "heading_mean_deg": float(np.degrees(e.mean())),
            "sigma_rms_deg": float(np.degrees(np.sqrt(np.mean(sg**2)))),
            "rms_over_floor": float(np.sqrt(np.mean(e**2)) / abs(floor)),
            "coverage_2sigma": float(np.mean(np.abs(e) < 2 * sg)),
        }
    sweep = {}
    for ang in TP_ANGLES_DEG:
        C2 = final_pose(pose, ang).C_bn
        e_runs: list[float] = []
        sg_runs: list[float] = []
        pen: list[float] = []
        for r in range(sweep_runs):
            a = make_aligner("two-position", pose.site)
            for b in simulate_two_position(
                pose,
                errors,
                RATE_HZ,
                TP_FIRST_S,
                ang,
                TP_TURN_S,
                TP_SECOND_S,
                seed=seed0 + 5000 + r,
                block_s=10.0,
            ):
                a.update(b)
            sol = a.solution()
            e_runs.append(float(sol.error_ned_rad(C2)[2]))
            sg_runs.append(float(np.radians(sol.heading_sigma_deg)))
            pen.append(sol.details["geometry_penalty"])
        e, sg = np.array(e_runs), np.array(sg_runs)
        sweep[str(int(ang))] = {
            "heading_rms_deg": float(np.degrees(np.sqrt(np.mean(e**2)))),
            "sigma_rms_deg": float(np.degrees(np.sqrt(np.mean(sg**2)))),
            "penalty": float(np.mean(pen)),
            "penalty_formula": float(1 / np.sin(np.radians(ang) / 2)),
        }
    return {
        "runs": runs,
        "sweep_runs": sweep_runs,
        "floor_deg": float(np.degrees(floor)),
        "noise_single_60s_deg": float(
            np.degrees(errors.gyro_arw_rad_sqrt_s / (OMEGA_IE_RAD_S * np.cos(lat) * np.sqrt(TP_SECOND_S)))
        ),
        "table": table,
        "sweep": sweep,
    }


def coverage_two_position(profile: SensorProfile, runs: int, seed0: int = 9100) -> dict[str, Any]:
    """As coverage_monte_carlo, for two-position runs: 60 s, a turn of 60-300 deg either
    way in 10 s about the vertical, 60 s; random site and attitude; biases drawn from
    the profile (with its bias instability running through the run)."""
    from ..earth import Site
    from ..sim import Pose
    from ..sim.two_position import final_pose, simulate_two_position

    rng = np.random.default_rng(seed0)
    z_runs: list[float] = []
    for r in tqdm(range(runs), desc="sigma coverage Monte Carlo, two-position", unit="run"):
        lat = rng.uniform(-60, 60)
        pose = Pose(
            Site.from_deg(lat, 0.0, rng.uniform(0, 3000)),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-1.4, 1.4),
            rng.uniform(0, 2 * np.pi),
        )
        errors = ImuErrors.from_profile(profile, rng)
        turn = float(rng.choice([-1.0, 1.0]) * rng.uniform(60.0, 300.0))
        a = make_aligner("two-position", pose.site, profile)
        for b in simulate_two_position(
            pose, errors, RATE_HZ, TP_FIRST_S, turn, TP_TURN_S, TP_SECOND_S, seed=seed0 + r, block_s=10.0
        ):
            a.update(b)
        sol = a.solution()
        z_runs.append(
            float(sol.error_ned_rad(final_pose(pose, turn).C_bn)[2] / np.radians(sol.heading_sigma_deg))
        )
    z = np.array(z_runs)
    return {
        "runs": runs,
        "coverage_2sigma": float(np.mean(np.abs(z) < 2)),
        "normalised_error_rms": float(np.sqrt(np.mean(z**2))),
        "setup": f"{TP_FIRST_S:.0f} s + turn of 60-300 deg in {TP_TURN_S:.0f} s + {TP_SECOND_S:.0f} s",
    }


def coverage_md(cov: dict[str, Any], cov_tp: dict[str, Any] | None, meta: dict[str, Any]) -> str:
    L = [
        "# Does the reported heading sigma hold?\n",
        f"Generated on {meta['date']} ({meta['machine']}) by `gyroservice bench`, or with the same "
        "functions and seeds by `python -m benchmarks.two_position_bench --coverage`. "
        "Monte Carlo: biases drawn from the `fog100` profile (turn-on gyro bias 0.02 deg/h, accelerometer "
        "50 ug, 1 sigma; its noise and gyro bias instability), random latitude (-60..60 deg), height, "
        "roll, pitch (up to +-80 deg) and heading, 100 Hz. Each method is given the profile and reports "
        "its heading sigma; the table counts the runs with abs(heading error) < 2 sigma (the down "
        "component of the attitude-error rotation vector).\n",
        "| method | runs | data | fraction abs(error) < 2 sigma | RMS of error/sigma |",
        "|---|---|---|---|---|",
    ]
    for k in METHODS:
        L.append(
            f"| {k} | {cov['runs']} | {cov['duration_s']:.0f} s, one position "
            f"| {cov['coverage_2sigma'][k]:.3f} | {cov['normalised_error_rms'][k]:.2f} |"
        )
    if cov_tp:
        L.append(
            f"| two-position | {cov_tp['runs']} | {cov_tp['setup']} | {cov_tp['coverage_2sigma']:.3f} | "
            f"{cov_tp['normalised_error_rms']:.2f} |"
        )
    L.append(
        "\nA calibrated Gaussian sigma gives 0.954 and 1.00; the target band is 0.90-0.98. "
        "The simulated sensor has the profile's turn-on biases, white noise and bias instability (a drift "
        "whose Allan floor is the profile's figure). Single-position sigmas include the turn-on bias and "
        "the bias-instability floor (the east gyro bias they cannot see), the Kalman filter's through its "
        "bias priors; the two-position sigma does not need the turn-on floor (the biases are estimated) "
        "but includes the bias instability as a per-window change of the bias, and the turn-integration "
        "error. Details of the two-position sigma: [two-position.md](../../design/two-position.md).\n"
    )
    return "\n".join(L)


def summarise(res: dict[str, Any]) -> dict[str, Any]:
    rows = res["rows"]
    floor = np.array([r["floor_rad"] for r in rows])
    noise1 = np.array([r["noise_1s_rad"] for r in rows])
    summ: dict[str, dict[Any, Any]] = {"theory": {}, "methods": {}}
    for t in TIMES_S:
        nz = noise1 / np.sqrt(t)
        summ["theory"][t] = {
            "floor_rms_deg": float(np.degrees(np.sqrt(np.mean(floor**2)))),
            "noise_rms_deg": float(np.degrees(np.sqrt(np.mean(nz**2)))),
            "total_rms_deg": float(np.degrees(np.sqrt(np.mean(floor**2 + nz**2)))),
        }
    for k in METHODS:
        summ["methods"][k] = {}
        for t in TIMES_S:
            recs = [r["results"][k][str(t)] for r in rows]
            d = np.array([rec["phi_ned_rad"][2] for rec in recs])
            tilt = np.array([np.hypot(*rec["phi_ned_rad"][:2]) for rec in recs])
            m = {
                "heading_rms_deg": float(np.degrees(np.sqrt(np.mean(d**2)))),
                "heading_median_abs_deg": float(np.degrees(np.median(np.abs(d)))),
                "minus_floor_rms_deg": float(np.degrees(np.sqrt(np.mean((d - floor) ** 2)))),
                "tilt_rms_deg": float(np.degrees(np.sqrt(np.mean(tilt**2)))),
                "sigma_rms_deg": float(
                    np.degrees(np.sqrt(np.mean([rec["heading_sigma_rad"] ** 2 for rec in recs])))
                ),
            }
            if "stage_shift_rad" in recs[0]:
                m["stage_shift_max_rad"] = float(max(rec["stage_shift_rad"] for rec in recs))
            summ["methods"][k][t] = m
    # bias estimates of the differential method against the simulator's N-frame projections (300 s)
    rec = [(r, r["results"]["differential"]["300"]) for r in rows]
    gn = np.array([x["gyro_bias_ned_dph"][0] - r["eps_ned_dph"][0] for r, x in rec])
    gd = np.array([x["gyro_bias_ned_dph"][2] - r["eps_ned_dph"][2] for r, x in rec])
    ad = np.array([x["accel_bias_ned_ug"][2] - r["nab_ned_ug"][2] for r, x in rec])
    summ["differential_bias_error_rms"] = {
        "gyro_N_dph": float(np.sqrt(np.mean(gn**2))),
        "gyro_D_dph": float(np.sqrt(np.mean(gd**2))),
        "accel_D_ug": float(np.sqrt(np.mean(ad**2))),
    }
    return summ


def plot(res: dict[str, Any], summ: dict[str, Any], slope: dict[str, Any] | None, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    # several methods coincide exactly: shrinking markers and dashes keep every one visible
    style: dict[str, dict[str, Any]] = {
        k: dict(marker="o", ms=11 - 2 * i, lw=2.5 - 0.4 * i, ls=["-", "--", "-.", ":", "-"][i], alpha=0.85)
        for i, k in enumerate(METHODS)
    }
    t = np.array(TIMES_S)
    th = summ["theory"]

    def vs_time(key: str, theory: list[tuple[str, str, str]], ylabel: str, title: str, name: str) -> None:
        fig, ax = plt.subplots(figsize=(8, 5))
        for k in METHODS:
            ax.plot(t, [summ["methods"][k][x][key] for x in TIMES_S], label=k, **style[k])
        for tkey, fmt, label in theory:
            ax.plot(t, [th[x][tkey] for x in TIMES_S], fmt, lw=2 if fmt == "k--" else 1.5, label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("alignment time T, s")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        files.append(name)

    vs_time(
        "heading_rms_deg",
        [
            ("total_rms_deg", "k--", "theory: floor + noise"),
            ("floor_rms_deg", "k:", "theory: bias floor"),
            ("noise_rms_deg", "k-.", "theory: noise ARW/(W cosL sqrtT)"),
        ],
        "heading error RMS over the 50 scenarios, deg",
        "Heading error (down component of the rotation vector), FOG100-class, 100 Hz",
        "heading_error_vs_time.png",
    )
    vs_time(
        "minus_floor_rms_deg",
        [("noise_rms_deg", "k--", "theory: noise")],
        "RMS of (heading error - predicted floor), deg",
        "What is left once the unobservable bias floor is taken out",
        "heading_error_minus_floor.png",
    )

    fig, ax = plt.subplots(figsize=(6, 6))
    floor = np.degrees([r["floor_rad"] for r in res["rows"]])
    for k in ("coarse", "differential", "fine"):
        d = np.degrees([r["results"][k]["300"]["phi_ned_rad"][2] for r in res["rows"]])
        ax.plot(floor, d, "o", ms=4, label=k, alpha=0.7)
    lim = np.max(np.abs(floor)) * 1.2
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="error = floor")
    ax.set_xlabel("predicted floor -eps_E/(W cosL) + nab_E tanL/g, deg")
    ax.set_ylabel("heading error at 300 s, deg")
    ax.set_title("Per scenario: the error is the unobservable floor")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "error_vs_floor_300s.png", dpi=120)
    plt.close(fig)
    files.append("error_vs_floor_300s.png")
    return files


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    """A markdown table: header, rule, one line per row."""
    return ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def report_md(
    summ: dict[str, Any],
    slope: dict[str, Any] | None,
    cov: dict[str, Any] | None,
    meta: dict[str, Any],
    tp: dict[str, Any] | None = None,
) -> str:
    L = []
    L.append("# Bench: coarse, Kalman fine and the paper's differential method against the physical limit\n")
    L.append(
        f"Generated by `gyroservice bench` on {meta['date']} ({meta['machine']}; "
        f"{meta['elapsed_s']:.0f} s). Setup: the paper's 50 scenarios (Tables 1-3: site, attitude, scale "
        f"factors, misalignments, biases), sensor noise of the `fog100` profile (ARW {meta['arw_dpsh']} "
        f"deg/sqrt(h), VRW {meta['vrw_mpsph']} m/s/sqrt(h); assumed, see config/sensors/fog100.toml), "
        f"{RATE_HZ:.0f} Hz, T_f = {TF_S} s. Every method is fed the same samples and asked at each time. "
        "Error = down component of the attitude-error rotation vector in NED (never an Euler difference: "
        "Table 1 has pitch up to 85 deg).\n"
    )
    L.append("## Heading error, RMS over the 50 scenarios (deg)\n")
    L += _md_table(
        ["T (s)", *METHODS, "theory floor", "theory noise", "theory total"],
        [
            [
                str(t),
                *(f"{summ['methods'][k][t]['heading_rms_deg']:.4f}" for k in METHODS),
                *(f"{summ['theory'][t][c]:.4f}" for c in ("floor_rms_deg", "noise_rms_deg", "total_rms_deg")),
            ]
            for t in TIMES_S
        ],
    )
    L.append(
        "\nTheory per scenario: floor = -eps_E/(W cos L) + nab_E tan L/g from the scenario's N-frame errors "
        "(biases plus scale factor and misalignment acting on Earth rate and gravity); "
        "noise = ARW/(W cos L sqrt(T)). "
        "A few high-latitude scenarios (|L| > 75 deg, cos L < 0.26) dominate the RMS.\n"
    )
    L.append("## Heading error minus the predicted floor, RMS (deg): the noise part\n")
    L += _md_table(
        ["T (s)", *METHODS, "theory noise"],
        [
            [
                str(t),
                *(f"{summ['methods'][k][t]['minus_floor_rms_deg']:.4f}" for k in METHODS),
                f"{summ['theory'][t]['noise_rms_deg']:.4f}",
            ]
            for t in TIMES_S
        ],
    )
    L.append("\n## Tilt error RMS (deg) and the reported heading sigma RMS (deg)\n")
    L.append(
        "| T (s) | "
        + " | ".join(f"{k} tilt" for k in METHODS)
        + " | "
        + " | ".join(f"{k} sigma" for k in METHODS)
        + " |"
    )
    L.append("|---" * (2 * len(METHODS) + 1) + "|")
    for t in TIMES_S:
        L.append(
            f"| {t} | "
            + " | ".join(f"{summ['methods'][k][t]['tilt_rms_deg']:.5f}" for k in METHODS)
            + " | "
            + " | ".join(f"{summ['methods'][k][t]['sigma_rms_deg']:.4f}" for k in METHODS)
            + " |"
        )
    L.append("\n## What each stage of the differential method does\n")
    for k, label in (
        ("differential", "TRIAD (g-primary)"),
        ("differential-direct", "direct [g, w, g x w] + polar orthonormalisation"),
    ):
        mx = max(summ["methods"][k][t]["stage_shift_max_rad"] for t in TIMES_S)
        L.append(
            f"- Coarse formulation {label}: stage 3 moves the attitude from stage 1 by at most **{mx:.1e} "
            f"rad** ({np.degrees(mx) * 3600:.1e} arcsec) over all 50 scenarios and all times."
        )
    L.append(
        "\n**Stage 3 changes nothing.** The differential calibration reads the sensor errors as the INS "
        "drift in the stage-1 frame, i.e. it measures exactly the residuals the stage-1 attitude leaves in "
        "the averaged data (mean specific force minus gravity along the stage-1 down axis, mean rate minus "
        "Earth rate along the stage-1 north and down axes). Removing them from the same averaged data and "
        "running the same coarse alignment reproduces the stage-1 attitude by construction, for either "
        "formulation. The east gyro error, the one that sets the heading error, is unobservable (eq. "
        "(26) returns zero in the stage-1 frame), so no single-position method can remove it. "
        "The paper's claim that the method reaches fine-alignment accuracy in coarse-alignment time holds, "
        "but because well-formed coarse alignment already does: the three methods sit on the same physical "
        "floor. The Kalman fine alignment (constant states, information form on the means) reaches the "
        "same floor with the same noise part as coarse (docs/reports/fine-bound.md). "
        "With the direct formulation the stage-1 tilt is worse (polar orthonormalisation spreads the "
        "inconsistency of the biased vectors into the tilt), and stage 3 does not repair it.\n"
    )
    db = summ["differential_bias_error_rms"]
    L.append(
        "Bias estimates of the differential method at 300 s against the simulator's N-frame projections, "
        f"RMS over the scenarios: gyro N {db['gyro_N_dph']:.4f} deg/h, gyro D {db['gyro_D_dph']:.4f} "
        f"deg/h, accelerometer D {db['accel_D_ug']:.2f} ug. The gyro residual is the Earth rate leaking "
        "through the stage-1 tilt error (W x tilt, tilt = horizontal accelerometer error / g, "
        "unobservable), not a flaw of eq. (25)-(27).\n"
    )
    L.append(
        "Default coarse formulation for the differential method: **triad** (measured better tilt, same "
        "heading).\n"
    )
    if slope:
        L.append(f"## Noise scaling (Monte Carlo, {slope['runs']} runs, 45 N, noise only)\n")
        L.append(
            "| T (s) | "
            + " | ".join(f"{k} RMS (deg)" for k in ("coarse", "differential"))
            + " | theory (deg) |"
        )
        L.append("|---|---|---|---|")
        for i, t in enumerate(TIMES_S):
            L.append(
                f"| {t} | {np.degrees(slope['coarse']['rms_rad'][i]):.5f} "
                f"| {np.degrees(slope['differential']['rms_rad'][i]):.5f} | "
                f"{np.degrees(slope['coarse']['theory_rad'][i]):.5f} |"
            )
        L.append(
            f"\nFitted log-log slope: coarse {slope['coarse']['slope']:.3f}, differential "
            f"{slope['differential']['slope']:.3f} (theory -0.5).\n"
        )
    if cov:
        L.append(
            f"## Does the reported sigma hold? ({cov['runs']} Monte Carlo runs, {cov['duration_s']:.0f} s, "
            "biases drawn from the fog100 profile, random site and attitude)\n"
        )
        L.append("| method | fraction with abs(error) < 2 sigma | RMS of error/sigma |")
        L.append("|---|---|---|")
        for k in METHODS:
            L.append(f"| {k} | {cov['coverage_2sigma'][k]:.3f} | {cov['normalised_error_rms'][k]:.2f} |")
        if cov.get("two_position"):
            c2 = cov["two_position"]
            L.append(
                f"| two-position ({c2['runs']} runs, {c2['setup']}) | {c2['coverage_2sigma']:.3f} "
                f"| {c2['normalised_error_rms']:.2f} |"
            )
        L.append("\nA calibrated Gaussian sigma gives 0.954 and 1.00.\n")
    if tp:
        L.append(f"## Two positions against one ({tp['runs']} Monte Carlo runs)\n")
        L.append(
            f"45 N, eps_E = {TP_EPS_NED_DPH[1]} deg/h, ARW {TP_ARW_DPSH} deg/sqrt(h), fog100 VRW; "
            f"two-position: {TP_FIRST_S:.0f} s, {TP_TURN_DEG:.0f} deg about the vertical in "
            f"{TP_TURN_S:.0f} s, {TP_SECOND_S:.0f} s; the single-position methods get the final "
            f"{TP_SECOND_S:.0f} s window of the same runs. Error of the final position's heading. "
            f"Single-position floor -eps_E/(W cos L) = {tp['floor_deg']:.4f} deg, their noise "
            f"{tp['noise_single_60s_deg']:.4f} deg.\n"
        )
        L.append(
            "| method | heading RMS (deg) | mean (deg) | RMS / floor | reported sigma RMS (deg) "
            "| abs(error) < 2 sigma |"
        )
        L.append("|---|---|---|---|---|---|")
        for k, m in tp["table"].items():
            L.append(
                f"| {k} | {m['heading_rms_deg']:.4f} | {m['heading_mean_deg']:+.4f} "
                f"| {m['rms_over_floor']:.3f} | {m['sigma_rms_deg']:.4f} | {m['coverage_2sigma']:.2f} |"
            )
        L.append(
            "\nThe single-position sigmas here carry no profile (noise only), so they do not cover the "
            "floor; with a profile they do (see the coverage table). "
            f"Turn-angle sweep ({tp['sweep_runs']} runs each):\n"
        )
        L.append(
            "| turn (deg) | heading RMS (deg) | reported sigma RMS (deg) | geometry penalty reported "
            "| 1/sin(theta/2) |"
        )
        L.append("|---|---|---|---|---|")
        for a, m in tp["sweep"].items():
            L.append(
                f"| {a} | {m['heading_rms_deg']:.4f} | {m['sigma_rms_deg']:.4f} | {m['penalty']:.3f} "
                f"| {m['penalty_formula']:.3f} |"
            )
        L.append("")
    L.append(
        "Plots: [heading error vs time](heading_error_vs_time.png), [error minus "
        "floor](heading_error_minus_floor.png), "
        "[error vs floor per scenario](error_vs_floor_300s.png). Numbers: [summary.json](summary.json).\n"
    )
    L.append(
        "On a swaying base (method `sway`; quay, settle and surge motion, against the still- and "
        "swaying-base bounds): [sway.md](sway.md), from `benchmarks/sway_bench.py`.\n"
    )
    return "\n".join(L)


def run_bench(out: Path, quick: bool = False, raw: Path | None = None) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    profile = load_sensor_profile("fog100")
    scenarios = paper_scenarios()[: 8 if quick else None]
    res = run_scenarios(profile, scenarios)
    summ = summarise(res)
    slope = slope_monte_carlo(profile, 6 if quick else 40)
    cov = coverage_monte_carlo(profile, 20 if quick else 200)
    cov["two_position"] = coverage_two_position(profile, 20 if quick else 200)
    tp = two_position_monte_carlo(profile, 10 if quick else 100, 4 if quick else 30)
    meta = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
        "elapsed_s": time.time() - t0,
        "arw_dpsh": profile.gyro_arw_dpsh,
        "vrw_mpsph": profile.accel_vrw_mpsph,
        "quick": quick,
    }
    files = plot(res, summ, slope, out)
    summary = {"meta": meta, "summary": summ, "slope": slope, "coverage": cov, "two_position": tp}
    results = {**summary, **res}  # the raw runs: per scenario, per method, per time
    bad = nonfinite_paths(results, limit=100)
    if bad:  # strict JSON: a figure that could not be computed is null, and listed
        meta["nonfinite_nulled"] = bad
        print(f"bench: not finite, written as null: {', '.join(bad)}")
    (out / "summary.json").write_text(jsonsafe.dumps(summary, nonfinite="null", indent=1))
    if raw is not None:
        raw.write_text(jsonsafe.dumps(results, nonfinite="null", indent=1))
    (out / "report.md").write_text(report_md(summ, slope, cov, meta, tp))
    cmd = coverage_md(cov, cov["two_position"], meta)
    (out / "coverage.md").write_text(cmd)
    also = f" and the raw runs to {raw}" if raw is not None else ""
    print(f"wrote {out / 'report.md'}, summary.json, {', '.join(files)}{also} in {time.time() - t0:.0f} s")
    return summ
