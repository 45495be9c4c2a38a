"""Starts under way against the independent truth: the daemon's pipeline starting on a ship
already at speed (PyPI ``python-ins`` trajectories through tests/helpers/start_at_sea.py: sway
throughout, FOG class ARW 0.0005 deg/sqrt(h), bias 0.003 deg/h; GNSS at 1 Hz, SOG sigma
0.05 m/s, COG sigma 0.3 deg, fixes 2 m), several units and seas per case. Writes the tables
and plots of docs/reports/start-at-sea.md (between its markers) and start-at-sea.png.

    .venv/bin/python -m benchmarks.start_at_sea [--seeds N] [--duration S]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from gyroservice.constants import OMEGA_IE_RAD_S, RAD_S_PER_DPH, RAD_SQRT_S_PER_DPSH
from gyroservice.engine import under_way
from tests.helpers.start_at_sea import COG_SIGMA_DEG, SOG_SIGMA_MPS, sea_start

ROOT = Path(__file__).resolve().parent.parent
REPORT = ROOT / "docs" / "reports" / "start-at-sea.md"
PLOT = ROOT / "docs" / "reports" / "start-at-sea.png"
BEGIN, END = "<!-- start-at-sea tables: begin -->", "<!-- start-at-sea tables: end -->"
CHECK_S = (60.0, 120.0, 300.0, 600.0)
G_MPS2 = 9.806
ARW_DPSH, BIAS_DPH = 0.0005, 0.003

#: name: (speed m/s, turns ((deg, voyage s), ...), latitude deg); the data start 80 s into
#: the voyage (at speed from 60 s)
CASES: dict[str, tuple[float, tuple[tuple[float, float], ...], float]] = {
    "straight 5 m/s, 45 N": (5.0, (), 45.0),
    "straight 2 m/s, 45 N": (2.0, (), 45.0),
    "straight 10 m/s, 45 N": (10.0, (), 45.0),
    "straight 5 m/s, 60 N": (5.0, (), 60.0),
    "turns 5 m/s, 45 N": (5.0, ((90.0, 100.0), (-120.0, 300.0)), 45.0),
}


def still_bound_deg(lat_deg: float, t_s: float) -> float:
    """The still-base bound (docs/design/alignment.md): ARW / (W cos L sqrt T) with the bias
    floor b / (W cos L), deg."""
    w = OMEGA_IE_RAD_S * math.cos(math.radians(lat_deg))
    arw = ARW_DPSH * RAD_SQRT_S_PER_DPSH
    return math.degrees(math.hypot(arw / (w * math.sqrt(t_s)), BIAS_DPH * RAD_S_PER_DPH / w))


def straight_bound_deg(lat_deg: float, t_s: float) -> float:
    """The straight-leg bound of the aiding alone: the heading enters the velocity as
    g W cos L psi t^2 / 2; a quadratic fit of N = T samples of white noise sigma_v (1 Hz)
    has var(c2) = 180 sigma_v^2 / (N T^4), so sigma_psi = 2 sqrt(180) sigma_v / (g W cos L T^2.5)."""
    w = OMEGA_IE_RAD_S * math.cos(math.radians(lat_deg))
    return math.degrees(2.0 * math.sqrt(180.0) * SOG_SIGMA_MPS / (G_MPS2 * w * t_s**2.5))


def run_case(speed: float, turns, lat: float, seeds: int, duration_s: float) -> list[dict]:
    out = []
    for seed in range(seeds):
        r = sea_start(duration_s=duration_s, speed_mps=speed, turns=turns, lat_deg=lat, seed=seed)
        rows = [(t, e, s) for t, e, s, _ in r.rows if e is not None]
        uw = r.pipe.navigation_status()["under_way"]
        out.append(
            {
                "seed": seed,
                "first_heading_s": rows[0][0] if rows else None,
                "rows": rows,
                "handover": uw["handover"],
                "refinements": uw["refinements"],
                "refused": uw["refinements_refused"],
            }
        )
    return out


def at(rows, t_s: float) -> tuple[float, float] | None:
    pick = [(e, s) for t, e, s in rows if t <= t_s + 1e-9]
    return pick[-1] if pick and rows[0][0] <= t_s else None


def table(results: dict[str, list[dict]], duration_s: float) -> str:
    checks = [t for t in CHECK_S if t <= duration_s]
    head = "| case | first heading s (median, max) | " + " | ".join(
        f"RMS err / mean sigma at {t:.0f} s" for t in checks
    )
    lines = [head + " | \\|err\\| < 2 sigma | re-seats |", "|" + "---|" * (len(checks) + 4)]
    for name, runs in results.items():
        first = [r["first_heading_s"] for r in runs if r["first_heading_s"] is not None]
        cells = []
        for t in checks:
            vals = [v for r in runs if (v := at(r["rows"], t)) is not None]
            if not vals:
                cells.append("none")
                continue
            e = np.array([v[0] for v in vals])
            s = np.array([v[1] for v in vals])
            cells.append(f"{math.sqrt(np.mean(e**2)):.3f} / {np.mean(s):.3f} ({len(vals)}/{len(runs)})")
        inside = np.array([abs(e) < 2 * s for r in runs for _, e, s in r["rows"]], dtype=bool)
        share = f"{100 * np.mean(inside):.1f} %" if inside.size else "none"
        fh = f"{np.median(first):.0f}, {max(first):.0f}" if first else "none"
        reseats = sum(r["refinements"] for r in runs)
        lines.append(f"| {name} | {fh} | " + " | ".join(cells) + f" | {share} | {reseats} |")
    return "\n".join(lines)


def ranges_table(results: dict[str, list[dict]], duration_s: float) -> str:
    """Per case, the |error| range over the runs (deg) at each check time, and how many runs are
    within 2 deg at 60 s and within 0.2 deg at 300 s (the numbers asked)."""
    checks = [t for t in CHECK_S if t <= duration_s]
    head = "| case | " + " | ".join(f"\\|err\\| at {t:.0f} s" for t in checks)
    lines = [head + " | within 2 deg at 60 s | within 0.2 deg at 300 s |", "|" + "---|" * (len(checks) + 3)]
    for name, runs in results.items():
        cells, got = [], {}
        for t in checks:
            e = np.array([abs(v[0]) for r in runs if (v := at(r["rows"], t)) is not None])
            got[t] = e
            cells.append(f"{e.min():.3f}-{e.max():.3f}" if e.size else "none")
        n = len(runs)
        c60 = f"{int(np.sum(got[60.0] < 2.0))}/{n}" if 60.0 in got else "-"
        c300 = f"{int(np.sum(got[300.0] < 0.2))}/{n}" if 300.0 in got else "-"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {c60} | {c300} |")
    return "\n".join(lines)


def bounds_table(duration_s: float) -> str:
    checks = [t for t in CHECK_S if t <= duration_s]
    lines = [
        "| latitude | " + " | ".join(f"{t:.0f} s: straight / still / target" for t in checks) + " |",
        "|" + "---|" * (len(checks) + 1),
    ]
    for lat in (45.0, 60.0):
        cells = []
        for t in checks:
            target = 2.0 * still_bound_deg(lat, t) + 0.05
            cells.append(f"{straight_bound_deg(lat, t):.3f} / {still_bound_deg(lat, t):.4f} / {target:.3f}")
        lines.append(f"| {lat:.0f} N | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results: dict[str, list[dict]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(7.5, 2.1 * len(results)), sharex=True)
    for ax, (name, runs) in zip(np.atleast_1d(axes), results.items(), strict=True):
        for r in runs:
            rows = np.array(r["rows"])
            if not len(rows):
                continue
            ax.semilogy(rows[:, 0], np.maximum(np.abs(rows[:, 1]), 1e-4), lw=0.7)
            ax.semilogy(rows[:, 0], 2 * rows[:, 2], lw=0.6, ls="--", color="k")
        ax.set_ylim(1e-3, 5.0)
        ax.set_ylabel("deg")
        ax.set_title(f"{name}: |heading error| (one line per run), 2 sigma (dashed)", fontsize=8)
        ax.tick_params(labelsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("s of data since the start")
    fig.tight_layout()
    fig.savefig(PLOT, dpi=60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--json", type=Path, help="the raw runs (outside the repo)")
    a = ap.parse_args()
    results = {}
    for name, (speed, turns, lat) in CASES.items():
        results[name] = run_case(speed, turns, lat, a.seeds, a.duration)
        print(name, "done", flush=True)
    text = (
        f"{a.seeds} runs per case (a new unit and sea each; seed k is the same unit and sea in every "
        f"case), {a.duration:.0f} s of data each, SOG sigma {SOG_SIGMA_MPS} m/s, COG sigma "
        f"{COG_SIGMA_DEG} deg; the whole pipeline: the north finder from a first window of "
        f"{under_way.FIRST_WINDOW_S:.0f} s (corrected for the speed) and the fit (hand-over at a sigma "
        f"of {under_way.HANDOVER_SIGMA_DEG} deg, x {under_way.HANDOVER_SIGMA_GROWTH} to the navigator), "
        f"whichever is first; then re-seats from the fit and the gyrocompass beside it.\n\n"
        + table(results, a.duration)
        + "\n\nThe |error| over the runs (deg, min-max):\n\n"
        + ranges_table(results, a.duration)
        + "\n\nThe bounds (deg, 1 sigma): the straight leg's from the aiding alone, the still base's, "
        "and the straight-leg target 2 x still + 0.05 deg:\n\n" + bounds_table(a.duration)
    )
    print(text)
    if a.json:
        a.json.write_text(json.dumps(results))
    body = REPORT.read_text()
    i, j = body.index(BEGIN) + len(BEGIN), body.index(END)
    REPORT.write_text(body[:i] + "\n" + text + "\n" + body[j:])
    plot(results)


if __name__ == "__main__":
    main()
