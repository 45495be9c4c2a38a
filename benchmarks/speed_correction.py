"""The speed correction of the unaided gyrocompass on straight legs (docs/reports/speed-correction.md).

A ship steaming straight at 5 m/s (PyPI ``python-ins`` truth: tests/helpers/straight_leg.py),
FOG class, the daemon's pipeline as the north finder alone (method ``auto``, 120 s window,
refined every 10 s), four courses at 45 and 60 deg N, a calm sea (the still methods) and the
random swell (``sway``). Each case: the heading error at the end of a 300 s leg with no speed
(uncorrected), with a perfect log, a log reading 0.1 m/s high, and a perfect log in a 0.5 m/s
north current (the log does not see it), against the prediction of each
(gyroservice.engine.speed_correction). Plus one plot of error and sigma against time
(60 N, south, swell) with and without the correction and at rest.

    .venv/bin/python -m benchmarks.speed_correction [--out docs/reports/speed-correction.md]

Prints the table (markdown); with ``--out`` replaces the table between the markers of that
file and writes the plot beside it (``speed-correction.png``).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

from gyroservice.aiding.records import WaterSpeed
from gyroservice.constants import OMEGA_IE_RAD_S
from gyroservice.earth import radii_m_scalar
from tests.helpers.straight_leg import north_finder, straight_leg
from tests.helpers.voyage import fog_class_profile

DEG = math.pi / 180.0
SPEED_MPS = 5.0
ALIGN_S = 120.0
BEGIN, END = "<!-- speed-correction table: begin -->", "<!-- speed-correction table: end -->"


def per_mps_deg(lat_deg: float) -> float:
    """Heading error per m/s of north velocity, deg: 1 / (R_M Omega cos L)."""
    rm, _ = radii_m_scalar(lat_deg * DEG)
    return math.degrees(1.0 / (rm * OMEGA_IE_RAD_S * math.cos(lat_deg * DEG)))


def still_bound_deg(lat_deg: float) -> float:
    p = fog_class_profile()
    w = OMEGA_IE_RAD_S * math.cos(lat_deg * DEG)
    return math.degrees(
        math.hypot(p.gyro_arw_rad_sqrt_s / (w * math.sqrt(ALIGN_S)), p.gyro_bias_sigma_rad_s / w)
    )


def log(speed_mps: float):
    return lambda t_s: [WaterSpeed(t_s, speed_mps, "n2k:128259")]


def case(d: Path, lat: float, course: float, swell: float) -> dict[str, float]:
    tr = straight_leg(lat, course, SPEED_MPS, swell)
    cur = straight_leg(lat, course, SPEED_MPS, swell, current_ne_mps=(0.5, 0.0))
    rest = straight_leg(lat, course, 0.0, swell)
    end = {
        "rest": north_finder(d, rest, lat)[1][-1],
        "raw": north_finder(d, tr, lat)[1][-1],
        "log": north_finder(d, tr, lat, log(SPEED_MPS))[1][-1],
        "log+0.1": north_finder(d, tr, lat, log(SPEED_MPS + 0.1))[1][-1],
        "current": north_finder(d, cur, lat, log(SPEED_MPS))[1][-1],
    }
    k = per_mps_deg(lat)
    c = math.cos(course * DEG)
    return {
        "lat": lat,
        "course": course,
        "swell": swell,
        "pred": SPEED_MPS * c * k,
        "pred_log": -0.1 * c * k,
        "pred_current": 0.5 * k,
        **{f"e_{n}": float(r[1]) for n, r in end.items()},
        "sigma_log": float(end["log"][2]),
        "bound": still_bound_deg(lat),
    }


def table(rows: list[dict[str, float]]) -> str:
    out = [
        "| sea | lat | course | at rest | no speed | no speed - at rest (pred.) | log | log - at rest"
        " | log +0.1 m/s (pred.) | 0.5 m/s N current (pred.) | sigma with log | still bound |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {'swell' if r['swell'] else 'calm'} | {r['lat']:.0f} N | {r['course']:.0f} "
            f"| {r['e_rest']:+.3f} | {r['e_raw']:+.3f} | {r['e_raw'] - r['e_rest']:+.3f} ({r['pred']:+.3f}) "
            f"| {r['e_log']:+.3f} "
            f"| {r['e_log'] - r['e_rest']:+.3f} "
            f"| {r['e_log+0.1'] - r['e_log']:+.3f} ({r['pred_log']:+.3f}) "
            f"| {r['e_current'] - r['e_log']:+.3f} ({r['pred_current']:+.3f}) "
            f"| {r['sigma_log']:.3f} | {r['bound']:.3f} |"
        )
    return "\n".join(out)


def plot(d: Path, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lat, course = 60.0, 180.0
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.6), dpi=90, sharex=True)
    for ax, swell in zip(axes, (0.0, 1.0), strict=True):
        tr = straight_leg(lat, course, SPEED_MPS, swell)
        runs = {
            "no speed (uncorrected)": north_finder(d, tr, lat)[1],
            "speed log, corrected": north_finder(d, tr, lat, log(SPEED_MPS))[1],
            "the same ship at rest": north_finder(d, straight_leg(lat, course, 0.0, swell), lat)[1],
        }
        for (name, rows), col in zip(runs.items(), ("tab:red", "tab:blue", "tab:gray"), strict=True):
            t = [r[0] for r in rows]
            ax.plot(
                t,
                [r[1] for r in rows],
                color=col,
                label=name,
                lw=1.2 if col != "tab:gray" else 2.5,
                alpha=1.0 if col != "tab:gray" else 0.5,
            )
            if name.startswith("speed log"):
                s = [r[2] for r in rows]
                ax.fill_between(t, [-x for x in s], s, color=col, alpha=0.12, label="1 sigma (corrected)")
        ax.axhline(-SPEED_MPS * per_mps_deg(lat), color="tab:red", ls=":", lw=1, label="-v / (R W cos L)")
        ax.set_ylabel("heading error (deg)")
        ax.set_title(f"5 m/s south at 60 N, {'random swell (sway)' if swell else 'calm sea'}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="center right")
    axes[1].set_xlabel("data time (s)")
    fig.suptitle("FOG class, the north finder alone (auto, 120 s window)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="the report whose table (between its markers) is replaced")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        rows = [case(d, lat, course, 0.0) for lat in (45.0, 60.0) for course in (0.0, 90.0, 180.0, 225.0)]
        rows += [case(d, 60.0, course, 1.0) for course in (0.0, 180.0)]
        text = table(rows)
        print(text)
        if a.out is not None:
            doc = a.out.read_text()
            i, j = doc.index(BEGIN) + len(BEGIN), doc.index(END)
            a.out.write_text(doc[:i] + "\n" + text + "\n" + doc[j:])
            plot(d, a.out.with_suffix(".png"))


if __name__ == "__main__":
    main()
