"""Navigation bench (the navigation requirement): the navigator (gyroservice.nav) through
motion, full-size Monte Carlo on pyins truth (tests/helpers/voyage.py), and its cost; writes
docs/reports/bench/navigation.md and the plots. The raw runs (~5 MB of JSON) stay out of the
repository: ``--raw FILE`` keeps them, ``--from-raw FILE`` re-renders the report from them.

Cases (FOG class: ARW 0.0005 deg/sqrt(h), gyro bias 0.003 deg/h, 30 ppm scale factor;
accelerometers 50 ug bias, 10 ug instability, 10 ug/sqrt(Hz); 45 deg N):

- ``unaided``: 15 min under way at 5 m/s, roll 4 deg / 9 s, pitch 1.5 deg / 6 s, turns
  +90, -120, +45 deg; white noise, and again with low-passed + quantised noise.
- ``sogcog``: 2 h under way with a turn every ~10 min, SOG/COG at 1 Hz (0.05 m/s,
  0.3 deg / SOG-scaled noise).
- bad aids (a 50 m position jump, a SOG of 40 kn), a ZUPT stop: counters and sigma.
- cost: the library alone at 1 kHz (1 h replay in 1 s blocks; live 10 ms blocks).

Each run starts from the errors a 300 s still-base gyrocompass leaves (its bias-balanced
heading and tilt, tests/helpers/voyage.aligned_solution) with that alignment's sigma: the
"still-base alignment bound".

Under way through the daemon's pipeline (``--under-way N``, alone: ~10 s CPU a run): pyins
voyages (tests/helpers/voyage.py: at the quay still or moored in a narrow-band random swell,
three turns, 10 min straight south or north in the swell, 45 / 60 N), the ``fog100`` profile,
the daemon's defaults (method ``auto``); written to navigation_under_way.json (small) and
the "Under way" section of navigation.md (the full run keeps it).

Usage:  .venv/bin/python -m benchmarks.nav_bench [--runs 20] [--aided-runs 20] [--out docs/reports/bench]
        .venv/bin/python -m benchmarks.nav_bench --under-way 12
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

ROOT = Path(__file__).resolve().parent.parent

from gyroservice.aiding.records import Position, SpeedCourse
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site, radii_m
from gyroservice.nav import Navigator
from gyroservice.state import BaseMotion
from tests.helpers.voyage import (
    aligned_solution,
    draw_errors,
    fog_class_profile,
    noisy_blocks,
    position_error_ned_m,
    ship_truth,
)

RATE_HZ = 100.0
AIDED_RATE_HZ = 50.0
KN_MPS = 1852.0 / 3600.0
#: 2 h voyage: a turn every ~10 min
TURNS_2H = tuple(
    (a, 150.0 + 600.0 * i) for i, a in enumerate([90, -120, 45, 90, -90, 60, -60, 120, -120, 90, -45])
)


def _sog_cog(truth, k, rng):
    v = truth.v_ned_mps[k]
    sog = float(np.hypot(v[0], v[1]))
    return sog + rng.normal(0, 0.05), float(np.arctan2(v[1], v[0])) + rng.normal(0, np.radians(0.3)) / max(
        sog, 0.3
    )


def run(truth, rate_hz, seed, noise="white", aid=False):
    """One run: per-second (t, heading error, sigma, rate-of-turn error) and the summary."""
    prof = fog_class_profile(rate_hz)
    rng = np.random.default_rng(5000 + seed)
    err = draw_errors(prof, rng)
    sol = aligned_solution(truth, err, prof, rng)
    nav = Navigator(Site(*truth.lla[0]), sol, prof, rate_hz)
    nav.set_motion(BaseMotion.MOVING)
    arng = np.random.default_rng(9000 + seed)
    rows = []
    for b in noisy_blocks(truth, err, seed, block_s=1.0, noise=noise):
        nav.update(b)
        k = int(round(b.t_s[-1] * rate_hz))
        if aid and np.hypot(*truth.v_ned_mps[k, :2]) > 0.5:
            nav.aid(SpeedCourse(float(b.t_s[-1]), *_sog_cog(truth, k, arng), "bench"))
        s = nav.state()
        rows.append(
            (
                b.t_s[-1],
                attitude_error_ned(s.C_bn, truth.C_bn(k))[2],
                s.heading_sigma_rad,
                s.rate_of_turn_rad_s - truth.heading_rate_rad_s[k],
            )
        )
    return np.array(rows), sol, nav


def monte_carlo(name, truth, rate_hz, runs, **kw):
    t0 = time.time()
    res = [run(truth, rate_hz, seed, **kw) for seed in range(runs)]
    rows = np.array([r[0] for r in res])  # runs x epochs x 4
    err, sig = np.degrees(rows[:, :, 1]), np.degrees(rows[:, :, 2])
    added = err[:, -1] - err[:, 0]
    cover_end = float(np.mean(np.abs(err[:, -1]) < 2 * sig[:, -1]))
    cover_all = float(np.mean(np.abs(err) < 2 * sig))
    out = dict(
        name=name,
        runs=runs,
        t_s=rows[0, :, 0].tolist(),
        err_deg=err.tolist(),
        sigma_deg=sig.mean(0).tolist(),
        bound_deg=res[0][1].heading_sigma_deg,
        added_rms_deg=float(np.sqrt(np.mean(added**2))),
        added_max_deg=float(np.abs(added).max()),
        max_abs_err_deg=float(np.abs(err).max()),
        rot_median_err_dps=float(np.median(np.degrees(np.abs(rows[:, :, 3])))),
        rot_p95_err_dps=float(np.percentile(np.degrees(np.abs(rows[:, :, 3])), 95)),
        cover2_end=cover_end,
        cover2_all=cover_all,
        rms_err_end_deg=float(np.sqrt(np.mean(err[:, -1] ** 2))),
        sigma_end_deg=float(sig[:, -1].mean()),
        aided=bool(kw.get("aid")),
        seconds=time.time() - t0,
    )
    print(
        f"{name}: added rms {out['added_rms_deg']:.4f} deg, |err|<2sig end {cover_end:.2f} all "
        f"{cover_all:.2f}, ROT median {out['rot_median_err_dps']:.5f} deg/s ({out['seconds']:.0f} s)",
        file=sys.stderr,
        flush=True,
    )
    return out


def bad_aids(truth, rate_hz):
    """One run with 1 Hz fixes and SOG/COG: a 50 m jump at 300 s, 40 kn SOG at 400 s."""
    prof = fog_class_profile(rate_hz)
    rng = np.random.default_rng(77)
    err = draw_errors(prof, rng)
    nav = Navigator(Site(*truth.lla[0]), aligned_solution(truth, err, prof, rng), prof, rate_hz)
    nav.set_motion(BaseMotion.MOVING)
    pos_err = []
    for b in noisy_blocks(truth, err, 77, block_s=1.0, stop=int(600 * rate_hz)):
        nav.update(b)
        t = float(b.t_s[-1])
        k = int(round(t * rate_hz))
        lat, lon, h = truth.lla[k]
        rm, rn = radii_m(lat)
        dn, de = rng.normal(0, 3.0, 2) + (np.array([30.0, 40.0]) if int(t) == 300 else 0.0)
        nav.aid(Position(t, lat + dn / (rm + h), lon + de / ((rn + h) * np.cos(lat)), None, 3.0, "bench"))
        sog, cog = _sog_cog(truth, k, rng)
        nav.aid(SpeedCourse(t, 40 * KN_MPS if int(t) == 400 else sog, cog, "bench"))
        s = nav.state()
        pos_err.append(
            float(
                np.hypot(
                    *position_error_ned_m(
                        np.array([s.latitude_rad, s.longitude_rad, s.height_m]), truth.lla[k]
                    )[:2]
                )
            )
        )
    c = nav.counters.as_dict()
    return dict(position=c["position"], speed_course=c["speed_course"], max_position_error_m=max(pos_err))


def zupt_stop(rate_hz):
    truth = ship_truth(rate_hz, 1500.0, stop_s=600.0, turns=TURNS_2H[:3])
    prof = fog_class_profile(rate_hz)
    rng = np.random.default_rng(88)
    err = draw_errors(prof, rng)
    nav = Navigator(Site(*truth.lla[0]), aligned_solution(truth, err, prof, rng), prof, rate_hz)
    nav.set_motion(BaseMotion.MOVING)
    at_stop = None
    for b in noisy_blocks(truth, err, 88, block_s=1.0):
        nav.update(b)
        if b.t_s[-1] >= 700.0 and at_stop is None:
            at_stop = nav.state().heading_sigma_rad
            nav.set_motion(BaseMotion.STILL)
    s = nav.state()
    return dict(
        sigma_at_stop_deg=float(np.degrees(at_stop)),
        sigma_after_800s_deg=float(np.degrees(s.heading_sigma_rad)),
        zupt=s.counters["zupt"],
    )


def cost(duration_s=3600.0):
    """The library alone at 1 kHz on the project's quay-sway simulator (data made first)."""
    from gyroservice.aligners.base import Solution
    from gyroservice.sim.imu import ImuErrors
    from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

    rate = 1000.0
    prof = fog_class_profile(rate)
    site = Site.from_deg(45.0)
    traj = Trajectory(site, 0.0, 0.0, np.radians(30.0), named_motion("quay"))
    errors = ImuErrors.from_profile(prof, np.random.default_rng(0))
    data = list(simulate_trajectory(traj, errors, rate, duration_s, seed=1, block_s=1.0))
    sol = Solution("bench", traj.C_bn(0.0), 0.02, 0.003, duration_s=300.0)
    out = {}
    nav = Navigator(site, sol, prof, rate)
    nav.set_motion(BaseMotion.SWAYING)
    t0 = time.process_time()
    for b in data:
        nav.update(b)
        nav.aid(SpeedCourse(float(b.t_s[-1]), 0.0, 0.0, "bench"))
    el = time.process_time() - t0
    out["replay_s"] = duration_s
    out["replay_1h_1khz_cpu_s"] = el * 3600.0 / duration_s
    out["replay_x_real_time"] = duration_s / el
    for block_ms in (10, 100):
        nav = Navigator(site, sol, prof, rate)
        nav.set_motion(BaseMotion.SWAYING)
        n = int(block_ms)
        small = [b.select(slice(i, i + n)) for b in data[:120] for i in range(0, len(b), n)]
        t0 = time.process_time()
        for b in small:
            nav.update(b)
        el = time.process_time() - t0
        out[f"live_{block_ms}ms_blocks_core_percent"] = 100.0 * el / 120.0
    print(f"cost: {out}", file=sys.stderr, flush=True)
    return out


def plot(case, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(case["t_s"]) / 60.0
    err = np.array(case["err_deg"])
    sig = np.array(case["sigma_deg"])
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True, height_ratios=(3, 2))
    for e in err:
        ax.plot(t, e, lw=0.6, alpha=0.5, color="tab:blue")
        ax2.plot(t, e - e[0], lw=0.6, alpha=0.5, color="tab:blue")
    ax.plot(t, np.sqrt((err**2).mean(0)), color="k", lw=1.5, label="RMS error over the runs")
    ax.plot(t, sig, "r--", lw=1.5, label="filter 1 sigma (mean over the runs)")
    ax.plot(t, -sig, "r--", lw=1.5)
    ax.plot(t, 2 * sig, "r:", lw=1.0, label="2 sigma")
    ax.plot(t, -2 * sig, "r:", lw=1.0)
    if case.get("aided"):
        lim = case["bound_deg"] + 0.05
        ax.axhline(lim, color="gray", lw=0.8, label="alignment bound + 0.05 deg")
        ax.axhline(-lim, color="gray", lw=0.8)
    ax.set_ylabel("heading error, deg")
    ax.set_title(f"{case['name']}: heading error of {case['runs']} runs and the filter sigma")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    added = err - err[:, :1]
    ax2.plot(t, np.sqrt((added**2).mean(0)), color="k", lw=1.5, label="RMS over the runs")
    ax2.axhline(0.03, color="gray", lw=0.8, label="R-NAV: 0.03 deg (unaided, 1 sigma)")
    ax2.axhline(-0.03, color="gray", lw=0.8)
    ax2.set_xlabel("time since alignment, min")
    ax2.set_ylabel("error added since start, deg")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(res, out: Path, seconds):
    out.mkdir(parents=True, exist_ok=True)
    for key in ("unaided", "unaided_lowpassed", "sogcog"):
        plot(res[key], out / f"nav_heading_{key}.png")
    u, ul, a, b, z, c = (
        res["unaided"],
        res["unaided_lowpassed"],
        res["sogcog"],
        res["bad_aids"],
        res["zupt"],
        res["cost"],
    )

    def row(r, target):
        return (
            f"| {r['name']} | {r['runs']} | {r['bound_deg']:.4f} | {r['added_rms_deg']:.4f} "
            f"| {r['added_max_deg']:.4f} | {r['max_abs_err_deg']:.4f} "
            f"| {r['rms_err_end_deg']:.4f} / {r['sigma_end_deg']:.4f} "
            f"| {100 * r['cover2_end']:.0f} % / {100 * r['cover2_all']:.0f} % "
            f"| {r['rot_median_err_dps']:.5f} | {target} |"
        )

    lines = [
        "# Navigation bench (R-NAV)",
        "",
        f"`benchmarks/nav_bench.py`, {date.today().isoformat()}, {platform.python_implementation()} "
        f"{platform.python_version()}, {platform.machine()}; {seconds / 60:.1f} min. "
        "Truth: PyPI python-ins (`pyins.sim.generate_imu`) for a ship under way "
        "(tests/helpers/voyage.py); IMU errors drawn per run from the FOG class of R-NAV (ARW 0.0005 "
        "deg/sqrt(h), gyro bias 0.003 deg/h, 30 ppm scale factor; accelerometers 50 ug bias, 10 ug "
        "instability, 10 ug/sqrt(Hz)) at 45 deg N. Each run starts from the errors a 300 s still-base "
        "gyrocompass leaves (heading balanced against the east gyro bias, tilts against the accelerometer "
        "biases) with that alignment's sigma, the *alignment bound* below.",
        "",
        "| case | runs | alignment bound, deg | added heading error RMS, deg | added max, deg "
        "| max abs error, deg | RMS error / sigma at end, deg | abs err < 2 sigma: at end / all epochs "
        "| ROT median error, deg/s | R-NAV |",
        "|---|---|---|---|---|---|---|---|---|---|",
        row(u, "added <= 0.03 deg (1 sigma); ROT <= 0.02 deg/s; 90-98 %"),
        row(ul, "same, non-white noise"),
        row(a, f"abs err <= bound + 0.05 = {a['bound_deg'] + 0.05:.3f} deg"),
        "",
        f"- `unaided`: 15 min at {RATE_HZ:g} Hz, under way at 5 m/s, roll 4 deg / 9 s, pitch 1.5 deg / 6 "
        "s, turns +90, -120, +45 deg (3 deg/s peak); no aiding (height hold only). "
        "`unaided_lowpassed`: the same with the white noise replaced by low-passed (30 Hz) and quantised "
        "noise (tests/helpers/imu_errors.py).",
        f"- `sogcog`: 2 h at {AIDED_RATE_HZ:g} Hz with 11 turns, SOG/COG at 1 Hz (SOG noise 0.05 m/s, COG "
        "0.3 deg at 1 m/s scaled by 1/SOG).",
        "- *added*: the heading error at the end minus at the start, per run. "
        "*ROT*: the navigator's rate of turn "
        "(rate of change of heading over the last 10 ms) against the truth's, every second of every run.",
        "",
        "Plots: heading error of every run (blue), their RMS (black), the filter's 1 and 2 sigma (red):",
        "",
        "![unaided](nav_heading_unaided.png)",
        "",
        "![unaided, non-white noise](nav_heading_unaided_lowpassed.png)",
        "",
        "![SOG/COG aided, 2 h](nav_heading_sogcog.png)",
        "",
        "## Gates and ZUPT",
        "",
        "- Bad aids (one 10 min run, position fixes at 1 Hz with 3 m noise and SOG/COG at 1 Hz): a 50 m "
        f"jump at 300 s and a SOG of 40 kn at 400 s. Position: {b['position']['received']} received, "
        f"{b['position']['used']} used, {b['position']['rejected']} rejected; "
        f"SOG/COG: {b['speed_course']['received']} received, {b['speed_course']['used']} used, "
        f"{b['speed_course']['rejected']} rejected; worst horizontal position error "
        f"{b['max_position_error_m']:.1f} m.",
        "- ZUPT at a stop (under way 10 min with 3 turns, then at rest): heading sigma "
        f"{z['sigma_at_stop_deg']:.4f} deg at the stop, {z['sigma_after_800s_deg']:.4f} deg after 800 s of "
        f"ZUPT ({z['zupt']['used']} used, {z['zupt']['rejected']} rejected): the stop gyrocompasses again "
        "at another heading, so with the alignment it acts as a two-position gyrocompass and separates "
        "part of the east gyro bias (0.003 deg/h = 0.016 deg of heading at 45 N, most of the alignment's "
        "sigma).",
        "- A good fix fails the gate too, by design, once in 10^4 at gate probability 0.9999: a position "
        "count of rejected above 1 (the jump) is such a fix (in the 2026-12-16 run: the fix at 517 s, 14 m "
        "off with 3 m noise, chi-square 21.9 > 18.4).",
        "",
        "## Cost (library alone, 1 kHz)",
        "",
        f"- Replay of 1 h at 1 kHz (1 s blocks, SOG/COG at 1 Hz, swaying): {c['replay_1h_1khz_cpu_s']:.2f} "
        f"s CPU = **{c['replay_x_real_time']:.0f}x real time** (R-NAV: >= 500x).",
        "- Live, 10 ms blocks (10 samples; the navigator batches 20 ms): "
        f"{c['live_10ms_blocks_core_percent']:.2f} % "
        f"of one core; 100 ms blocks: {c['live_100ms_blocks_core_percent']:.2f} % (R-NAV: <= 5 %).",
        "- The machine is shared with other jobs: CPU time (process_time), one run.",
        "",
    ]
    (out / "navigation.md").write_text("\n".join(lines))


#: (quay swell, course deg, latitude deg) of the under-way runs, cycled
UNDER_WAY_CASES = [(0.0, 180.0, 60.0), (1.0, 180.0, 45.0), (1.0, 0.0, 60.0), (0.0, 0.0, 45.0)]
UNDER_WAY_MARK = "## Under way, through the daemon's pipeline"


def under_way(runs: int) -> dict:
    """``runs`` voyages through the pipeline (module docstring): per run the error at the
    departure and at the end, the largest |err| / sigma, refinements and ZUPT / mean
    displacement used after the departure (+10 s)."""
    import tempfile

    from tests.helpers.voyage import daemon_voyage

    out = []
    for i in range(runs):
        q, course, lat = UNDER_WAY_CASES[i % len(UNDER_WAY_CASES)]
        t0 = time.process_time()
        with tempfile.TemporaryDirectory() as d:
            r = daemon_voyage(Path(d), q, course, lat, seed=100 + i, sea_seed=i)
        tr, rows = r["truth"], r["rows"]
        k = np.array([x[0] for x in rows])
        e = np.array([x[1] for x in rows])
        sg = np.array([x[2] for x in rows])
        dep = int(np.searchsorted(k, int(round(tr.depart_s * RATE_HZ))))
        late = sum(
            1
            for j in range(1, len(rows))
            if rows[j][3] > rows[j - 1][3] and rows[j][0] > (tr.depart_s + 10.0) * RATE_HZ
        )
        left = next((x[0] / RATE_HZ - tr.depart_s for x in rows[dep:] if not x[4]), float("nan"))
        used = {
            kind: r["end"]["measurements"][kind]["used"] - r["departure"]["measurements"][kind]["used"]
            for kind in ("zupt", "sway_displacement")
        }
        out.append(
            {
                "quay_swell": q,
                "course_deg": course,
                "latitude_deg": lat,
                "err_departure_deg": float(e[dep]),
                "err_end_deg": float(e[-1]),
                "added_deg": float(e[-1] - e[dep]),
                "sigma_end_deg": float(sg[-1]),
                "max_err_over_sigma": float(np.max(np.abs(e) / sg)),
                "max_err_over_sigma_after_departure": float(np.max(np.abs(e[dep:]) / sg[dep:])),
                "refinements_under_way": late,
                "under_way_after_departure_s": left,
                "used_after_departure": used,
                "refinements": r["end"]["refinements"],
                "refused": r["end"]["refinements_refused"],
                "dropped": r["end"]["refinements_dropped"],
                "cpu_s": time.process_time() - t0,
            }
        )
        print(f"under way {i}: {out[-1]}", flush=True)
    return {"runs": out}


def write_under_way(res: dict, out: Path) -> None:
    """navigation_under_way.json and the "Under way" section of navigation.md."""
    (out / "navigation_under_way.json").write_text(json.dumps(res, indent=1))
    runs = res["runs"]
    added = np.array([r["added_deg"] for r in runs])
    err = np.array([r["err_end_deg"] for r in runs])
    sig = np.array([r["sigma_end_deg"] for r in runs])
    lines = [
        UNDER_WAY_MARK,
        "",
        f"`benchmarks/nav_bench.py --under-way {len(runs)}`, {date.today().isoformat()}. "
        "Truth: pyins voyages (tests/helpers/voyage.py): 240 s at the quay, still (calm harbour) or "
        "moored in a narrow-band random swell (roll 3 deg / 10 s, pitch 1.5 deg / 7 s, yaw 0.5 deg / 12 "
        "s, surge 0.2 m / 25 s, heave 0.5 m / 8 s; 40 components in a Gaussian band of 12 %), a 60 s "
        "speed-up to 5 m/s, three turns (up to 4 deg/s), 10 min straight south or north in the swell, 45 "
        "and 60 N; a new sea and a new unit (`fog100` profile) per run; "
        "the daemon's defaults (method `auto`, navigation on, alignment 120 s) through the pipeline in "
        "0.5 s steps, unaided. *Added*: the heading error at the end minus at the departure.",
        "",
        "| case | runs | added RMS, deg | added max, deg | RMS error / sigma at end, deg "
        "| abs err < 2 sigma at end | max abs err / sigma: whole run / after departure "
        "| refinements under way | ZUPT / displacement used after departure (all before 0.2 m/s) | target |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| under way, unaided (fog100) | {len(runs)} | {np.sqrt(np.mean(added**2)):.4f} | "
        f"{np.max(np.abs(added)):.4f} | {np.sqrt(np.mean(err**2)):.4f} / {np.sqrt(np.mean(sig**2)):.4f} | "
        f"{100.0 * np.mean(np.abs(err) < 2 * sig):.0f} % | {max(r['max_err_over_sigma'] for r in runs):.2f} "
        "/ "
        f"{max(r['max_err_over_sigma_after_departure'] for r in runs):.2f} | "
        f"{sum(r['refinements_under_way'] for r in runs)} | "
        f"{sum(r['used_after_departure']['zupt'] for r in runs)} / "
        f"{sum(r['used_after_departure']['sway_displacement'] for r in runs)} | added <= 0.03 deg, no jump, "
        "sigma covering |",
        "",
        "By start: "
        + "; ".join(
            f"{name} ({len(sel)} runs): RMS error at the end "
            f"{np.sqrt(np.mean([r['err_end_deg'] ** 2 for r in sel])):.3f} "
            f"deg against RMS sigma {np.sqrt(np.mean([r['sigma_end_deg'] ** 2 for r in sel])):.3f} deg, "
            "added max "
            f"{max(abs(r['added_deg']) for r in sel):.4f} deg, refinements at the quay "
            f"{sum(r['refinements'] for r in sel)}, dropped at the departure {sum(r['dropped'] for r in sel)}"
            for name, sel in (
                ("still", [r for r in runs if not r["quay_swell"]]),
                ("moored", [r for r in runs if r["quay_swell"]]),
            )
            if sel
        )
        + ". The error under way is the start's, carried: what the coverage misses is the moored start's "
        "(`sway` on a random sea, its sigma below its error), not the navigation.",
        "",
        "Per run: "
        + "; ".join(
            f"{'moored' if r['quay_swell'] else 'still'} {r['course_deg']:.0f} deg "
            f"{r['latitude_deg']:.0f} N: {r['err_departure_deg']:+.3f} -> "
            f"{r['err_end_deg']:+.3f} deg (sigma {r['sigma_end_deg']:.3f}), under way "
            f"{r['under_way_after_departure_s']:.0f} s after leaving"
            for r in runs
        )
        + ".",
        "",
    ]
    md = out / "navigation.md"
    text = md.read_text() if md.exists() else ""
    if UNDER_WAY_MARK in text:
        head, rest = text.split(UNDER_WAY_MARK, 1)
        nxt = rest.find("\n## ")
        text = head + "\n".join(lines) + ("\n" + rest[nxt + 1 :] if nxt >= 0 else "")
    else:
        cut = text.find("\n## Gates and ZUPT")
        text = (
            (text[: cut + 1] + "\n".join(lines) + "\n" + text[cut + 1 :])
            if cut >= 0
            else text + "\n" + "\n".join(lines)
        )
    md.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--aided-runs", type=int, default=20)
    ap.add_argument("--aided-hours", type=float, default=2.0)
    ap.add_argument("--cost-s", type=float, default=3600.0, help="replay length of the cost measurement")
    ap.add_argument("--out", default="docs/reports/bench")
    ap.add_argument("--raw", type=Path, help="also write the raw runs (JSON, ~5 MB) to this file")
    ap.add_argument(
        "--from-raw", type=Path, metavar="FILE", help="only re-render the report from a --raw file"
    )
    ap.add_argument(
        "--under-way",
        type=int,
        default=0,
        metavar="N",
        help="only the under-way runs through the pipeline (N voyages), into their own section",
    )
    args = ap.parse_args(argv)
    if args.under_way:
        write_under_way(under_way(args.under_way), Path(args.out))
        return 0
    if args.from_raw:
        res = json.loads(args.from_raw.read_text())
        write_report(res, Path(args.out), res.get("seconds", 0.0))
        return 0
    t0 = time.time()
    res = {}
    truth = ship_truth(RATE_HZ, 900.0)
    res["unaided"] = monte_carlo("unaided", truth, RATE_HZ, args.runs)
    res["unaided_lowpassed"] = monte_carlo("unaided_lowpassed", truth, RATE_HZ, args.runs, noise="lowpassed")
    res["bad_aids"] = bad_aids(truth, RATE_HZ)
    del truth
    ship_truth.cache_clear()
    res["zupt"] = zupt_stop(AIDED_RATE_HZ)
    voyage = ship_truth(AIDED_RATE_HZ, args.aided_hours * 3600.0, turns=TURNS_2H)
    res["sogcog"] = monte_carlo("sogcog", voyage, AIDED_RATE_HZ, args.aided_runs, aid=True)
    del voyage
    ship_truth.cache_clear()
    res["cost"] = cost(args.cost_s)
    res["seconds"] = time.time() - t0
    if args.raw:
        args.raw.write_text(json.dumps(res, indent=1))
    write_report(res, Path(args.out), res["seconds"])
    uw = Path(args.out) / "navigation_under_way.json"
    if uw.exists():  # the full report keeps the under-way section
        write_under_way(json.loads(uw.read_text()), Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
