"""Hot start at the quay against the independent truth (PyPI ``python-ins``): how often a unit
left alone is restored, how often one turned or tilted while off is (it must not be), the
restored heading's error against its sigma, and one restart's error and sigma against time,
cold and restored, through the daemon's pipeline.

Each start: a first run of 60 s aligned by the differential method (what the state file keeps),
then a restart with a fresh turn-on bias drawn from the fog100 profile, FOG100 white or
low-passed noise, the pose the same or turned / tilted. Writes the section between the markers
in docs/guide/start.md and docs/guide/start-restart.png.

    .venv/bin/python -m benchmarks.hot_start_bench [--starts 40]
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

import numpy as np

from gyroservice.engine.hot_start import HotStart, HotStartVerdict
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from tests.helpers.restart import IDENT, PROF, RATE, SITE, pose, restart_block, saved_from_first_run

DOC = Path("docs/guide/start.md")
PNG = Path("docs/guide/start-restart.png")
BEGIN, END = "<!-- hot-start-bench -->", "<!-- /hot-start-bench -->"


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def one(seed: int, turn_deg: float, tilt_deg: float, check_s: float = 10.0) -> dict:
    rng = np.random.default_rng(10_000 + seed)
    r, p, y = pose(seed % 7)
    noise = "lowpass" if seed % 2 else "white"
    saved, _ = saved_from_first_run(rng, (r, p, y), noise)
    hot = HotStart(saved, SITE, PROF, RATE, age_s=3600.0, max_age_s=86_400.0, identity=IDENT)
    block = restart_block(rng, (r + tilt_deg, p, y + turn_deg), noise, duration_s=check_s)
    n = int(RATE)
    v = [hot.window(block.select(slice(k, k + n))) for k in range(0, len(block) - n + 1, n)]
    err = wrap_deg(math.degrees(saved.euler_rad[2]) - (y + turn_deg))
    return {
        "restored_at_1s": v[0] is HotStartVerdict.AGREES,
        "kept_to_end": all(x is HotStartVerdict.AGREES for x in v),
        "err_deg": err,
        "sigma_deg": math.degrees(hot.sigma_rad),
    }


def table(starts: int) -> tuple[str, dict]:
    rows = []
    cases = [(0.0, 0.0), (0.25, 0.0), (0.5, 0.0), (1.0, 0.0), (2.0, 0.0), (10.0, 0.0), (0.0, 0.1), (0.0, 1.0)]
    cover = None
    for turn, tilt in cases:
        runs = [one(s, turn, tilt) for s in range(starts)]
        first = sum(r["restored_at_1s"] for r in runs)
        kept = sum(r["kept_to_end"] for r in runs)
        rows.append(f"| {turn:g} | {tilt:g} | {first}/{starts} | {kept}/{starts} |")
        if turn == 0.0 and tilt == 0.0:
            z = np.array([abs(r["err_deg"]) / r["sigma_deg"] for r in runs])
            cover = {
                "within_2_sigma": float(np.mean(z < 2.0)),
                "rms_err_over_sigma": float(np.sqrt(np.mean(z**2))),
            }
    head = (
        "| turned while off (deg) | tilted while off (deg) | restored at 1 s | still restored at 10 s |\n"
        "|---|---|---|---|\n"
    )
    return head + "\n".join(rows), cover or {}


def restart_curve(seed: int, duration_s: float = 150.0):
    """(t, cold err, cold sigma, restored err, restored sigma), deg, on the same restart data."""
    rng = np.random.default_rng(seed)
    r, p, y = pose(seed)
    saved, _ = saved_from_first_run(rng, (r, p, y))
    block = restart_block(rng, (r, p, y), duration_s=duration_s)
    out = {}
    for kind in ("cold", "restored"):
        pipe = Pipeline(
            EngineOptions(
                rate_hz=RATE,
                site=SITE,
                profile=PROF,
                max_rate_dps=0.1,
                max_vibration_mg=1.0,
                duration_s=120.0,
            )
        )
        if kind == "restored":
            pipe.arm_hot_start(HotStart(saved, SITE, PROF, RATE, age_s=3600.0, max_age_s=1e5, identity=IDENT))
        t, e, s = [], [], []
        for k in range(0, len(block), 10):
            pipe.process(block.select(slice(k, k + 10)))
            snap = pipe.snapshot
            t.append(pipe.last_t_s - block.t_s[0])
            ok = snap.publishes_heading and snap.heading_rad is not None
            e.append(wrap_deg(math.degrees(snap.heading_rad) - y) if ok else np.nan)
            s.append(math.degrees(snap.sigma_rad) if ok and snap.sigma_rad is not None else np.nan)
        out[kind] = (np.array(t), np.array(e), np.array(s), pipe.start_info.as_dict())
    return out


SEEDS = (0, 1, 2)


def plot(runs) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(9.0, 3.0), dpi=80, sharey=True)
    for ax, (seed, curves) in zip(axes, runs.items(), strict=True):
        for kind, color, ls in (("cold", "tab:blue", "-"), ("restored", "tab:orange", "--")):
            t, e, s, _ = curves[kind]
            ax.plot(t, e, color=color, ls=ls, label=f"{kind}: error")
            ax.plot(t, 2 * s, color=color, lw=0.8, alpha=0.6, label=f"{kind}: 2 sigma")
            ax.plot(t, -2 * s, color=color, lw=0.8, alpha=0.6)
        ax.set_title(f"restart {seed}", fontsize=9)
        ax.set_xlabel("data s since the first sample", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("heading error, deg")
    axes[0].legend(fontsize=6, loc="lower right")
    fig.suptitle("quay restarts (fog100, 45 deg N, 1 h off): cold and restored", fontsize=9)
    fig.tight_layout()
    fig.savefig(PNG)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=40)
    args = ap.parse_args()
    tab, cover = table(args.starts)
    runs = {seed: restart_curve(seed) for seed in SEEDS}
    plot(runs)
    lines = []
    for seed, curves in runs.items():
        cold, rest = curves["cold"][3], curves["restored"][3]
        _t, e, s, _ = curves["restored"]
        k = int(np.flatnonzero(np.isfinite(e))[0])
        lines.append(
            f"| {seed} | {cold['first_heading_t_s']:g} | {rest['first_heading_t_s']:g} | "
            f"{e[k]:+.3f} / {s[k]:.3f} | {rest['hot_start']['outcome']} |"
        )
    text = (
        f"{BEGIN}\n"
        f"From `python -m benchmarks.hot_start_bench --starts {args.starts}` (pyins truth, fog100 profile, "
        f"45 deg N, outage 1 h; half the starts white noise, half low-passed; each start a fresh turn-on "
        f"bias):\n\n{tab}\n\n"
        f"Unmoved and restored: |error| < 2 sigma in {100 * cover['within_2_sigma']:.0f} % of the starts, "
        f"error/sigma RMS {cover['rms_err_over_sigma']:.2f}.\n\n"
        f"Three restarts through the pipeline (`[alignment] duration_s = 120`), each cold and restored "
        f"on the same data:\n\n"
        f"| restart | cold: first heading (s) | restored: first heading (s) | restored error / sigma (deg) "
        f"| by the alignment |\n|---|---|---|---|---|\n" + "\n".join(lines) + "\n\n"
        f"![heading error and 2 sigma against time, cold and restored]({PNG.name})\n"
        f"{END}"
    )
    doc = DOC.read_text()
    pat = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    DOC.write_text(pat.sub(lambda _m: text, doc) if pat.search(doc) else doc + "\n" + text + "\n")
    print(text)


if __name__ == "__main__":
    main()
