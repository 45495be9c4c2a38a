"""Bench of every alignment method on the real bases of the product simulator.

For each base (still, parked vehicle with its engine running, people boarding, a moored ship
whose head swings, periodic and in a random sea, with quantised variants) and each method
(auto, coarse, differential, fine, sway; two-position needs a turn between two still
positions, which none of these bases has, so it is not run), ``--runs`` seeds (default 8)
are simulated with ``gyroservice simulate``'s machinery (gyroservice.sim: the motion's
phases and step signs drawn per seed with ``--motion-seed``, the profile's turn-on biases
drawn per seed) and aligned at 120 and 300 s by the ``gyroservice align`` command itself
(``gyroservice.cli.main``, in process, on the CSV file, with ``--sensor``), so the numbers are
what a user gets from the command line with the shipped defaults.

Per (base, method, window): heading error RMS (the down component of the attitude error
rotation vector, NED, against the true attitude at the last sample), mean reported sigma,
|err| < 2 sigma coverage of the answered runs, and the refusals (count and the first words of
the message). A refusal or a non-finite answer is a row, never a crash.

    python -m benchmarks.bases_bench                 # 8 runs, writes docs/reports/bench/bases.md + bases.png
    python -m benchmarks.bases_bench --runs 20 --bases parked-engine,moored-yaw-random
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LAT_DEG = 45.0
HEADING_DEG = 30.6
WINDOWS_S = (120.0, 300.0)
METHODS = ("auto", "coarse", "differential", "fine", "sway")


@dataclass(frozen=True)
class Base:
    """A bench base: a named motion of gyroservice.sim.trajectory (None: still) and the
    simulate flags of the unit (sensor profile, quanta)."""

    name: str
    motion: str | None
    sensor: str = "fog100"
    flags: tuple = ()
    note: str = ""


QUANT = ("--gyro-quantum-arcsec", "0.1", "--accel-quantum-ugs", "125")
BASES = (
    Base("still", None, note="fog100, white noise"),
    Base(
        "still-quantised", None, flags=QUANT, note="fog100 + 0.1 arcsec / 125 ug*s counts, remainder carried"
    ),
    Base(
        "parked-engine",
        "parked-engine",
        note="rocking 1.6-2 Hz, engine 11.5/23/46 Hz, tilt steps 0.1-0.3 deg a minute",
    ),
    Base(
        "parked-engine-rlg",
        "parked-engine",
        sensor="rlg-like",
        flags=QUANT,
        note="the same with an RLG-like unit (ARW 0.002 deg/sqrt(h), VRW 20 ug/sqrt(Hz)) and the real unit's "
        "quanta",
    ),
    Base("boarding", "boarding", note="knocks 3-8 Hz every ~8 s, tilts 0.05-0.15 deg held 20-40 s"),
    Base(
        "moored-yaw",
        "moored-yaw",
        note="roll 5/10 s, pitch 3/7 s, yaw 1/12 s, surge 0.2 m/25 s, heave 0.5 m/8 s, sinusoids",
    ),
    Base(
        "moored-yaw-random",
        "moored-yaw-random",
        note="the same as a random sea (narrow-band JONSWAP-shaped, 48 components per motion)",
    ),
)

#: The RLG-like profile of the parked-engine-rlg base (written to a temporary file).
RLG_PROFILE = """
name = "RLG-like real unit (bench)"
rate_hz = 100.0
gyro_bias_sigma_dph = 0.01
gyro_arw_dpsh = 0.002
gyro_bias_instability_dph = 0.003
accel_bias_sigma_ug = 50.0
accel_vrw_mpsph = 0.011768
accel_bias_instability_ug = 10.0
"""


@dataclass
class Cell:
    errors_deg: list = field(default_factory=list)
    sigmas_deg: list = field(default_factory=list)
    refusals: dict = field(default_factory=dict)
    nonfinite: int = 0
    used_s: list = field(default_factory=list)
    methods_used: dict = field(default_factory=dict)

    def refuse(self, reason: str) -> None:
        text = re.sub(r"[-+]?\d[\d.]*(e[-+]?\d+)?", "#", reason.replace("gyroservice align: error:", ""))
        key = " ".join(text.split()[:7]).rstrip(":,;") or "(no message)"
        self.refusals[key] = self.refusals.get(key, 0) + 1

    def row(self) -> dict:
        e, s = np.asarray(self.errors_deg), np.asarray(self.sigmas_deg)
        n = len(e)
        return {
            "answered": n,
            "refused": sum(self.refusals.values()),
            "nonfinite": self.nonfinite,
            "err_rms_deg": float(np.sqrt(np.mean(e**2))) if n else None,
            "err_max_deg": float(np.max(np.abs(e))) if n else None,
            "sigma_mean_deg": float(np.mean(s)) if n else None,
            "coverage_2sigma": float(np.mean(np.abs(e) < 2 * s)) if n else None,
            "used_s_mean": float(np.mean(self.used_s)) if self.used_s else None,
            "refusals": dict(self.refusals),
            "methods_used": dict(self.methods_used),
        }


def _cli(argv: list[str]) -> tuple[int, str, str]:
    """Run ``gyroservice ARGV`` in process: (exit code, stdout, stderr). Any exception is
    reported as a refusal with its type, so one broken run never stops the bench."""
    from gyroservice.cli import main

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:  # a crash of the program under test is a result, not a bench failure
        return 99, out.getvalue(), err.getvalue() + f"\ncrash: {type(exc).__name__}: {exc}"
    return code, out.getvalue(), err.getvalue()


def _heading_error_deg(sol: dict, truth_C_bn: np.ndarray) -> float:
    """Down component of the attitude error rotation vector (NED) of the solution's Euler angles, deg."""
    from gyroservice.attitude import dcm_bn_from_euler

    C_est = dcm_bn_from_euler(*np.radians([sol["roll_deg"], sol["pitch_deg"], sol["heading_deg"]]))
    E = C_est.T @ truth_C_bn  # C_nb_est C_bn_true = exp([phi x]) in NED
    angle = math.acos(max(-1.0, min(1.0, (np.trace(E) - 1.0) / 2.0)))
    if angle < 1e-12:
        return 0.0
    axis = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / (2.0 * math.sin(angle))
    return float(np.degrees(angle * axis[2]))


def _truth_C_bn(base: Base, seed: int, t_s: float) -> np.ndarray:
    """The simulator's true attitude at trajectory time ``t_s`` (the last sample of the window)."""
    from gyroservice.attitude import dcm_bn_from_euler
    from gyroservice.earth import Site
    from gyroservice.sim.trajectory import Trajectory, named_motion

    pose = np.radians([0.0, 0.0, HEADING_DEG])
    if base.motion is None:
        return dcm_bn_from_euler(*pose)
    m = named_motion(base.motion).with_phases(np.random.default_rng(seed))
    return Trajectory(Site.from_deg(LAT_DEG), *pose, m).C_bn(t_s)


def run(runs: int, bases: list[Base], methods: list[str], out_dir: Path, quiet: bool = False) -> dict:
    results: dict = {}
    t_start = time.time()
    cpu_start = time.process_time()
    with tempfile.TemporaryDirectory(prefix="bases-bench-") as tmp:
        rlg = Path(tmp) / "rlg-like.toml"
        rlg.write_text(RLG_PROFILE)
        for base in bases:
            sensor = str(rlg) if base.sensor == "rlg-like" else base.sensor
            cells = {(m, w): Cell() for m in methods for w in WINDOWS_S}
            for seed in range(runs):
                csv = Path(tmp) / f"{base.name}-{seed}.csv"
                argv = [
                    "simulate",
                    "--lat",
                    str(LAT_DEG),
                    "--heading",
                    str(HEADING_DEG),
                    "--roll",
                    "0",
                    "--pitch",
                    "0",
                    "--sensor",
                    sensor,
                    "--seed",
                    str(seed),
                    "--duration",
                    str(max(WINDOWS_S)),
                    "-o",
                    str(csv),
                    *base.flags,
                ]
                if base.motion is not None:
                    argv += ["--motion", base.motion, "--motion-seed", str(seed)]
                code, _, err = _cli(argv)
                if code != 0:
                    raise RuntimeError(f"simulate failed for {base.name}: {err.strip()}")
                for w in WINDOWS_S:
                    C_true = _truth_C_bn(base, seed, w)
                    for m in methods:
                        cell = cells[(m, w)]
                        code, out, err = _cli(
                            [
                                "align",
                                str(csv),
                                "--lat",
                                str(LAT_DEG),
                                "--sensor",
                                sensor,
                                "--method",
                                m,
                                "--duration",
                                str(w),
                                "--json",
                            ]
                        )
                        if code != 0:
                            cell.refuse(err.strip().splitlines()[-1] if err.strip() else f"exit {code}")
                            continue
                        try:
                            sol = json.loads(out, parse_constant=lambda c: float("nan"))
                        except json.JSONDecodeError:
                            cell.refuse("output is not JSON")
                            continue
                        h, s = sol.get("heading_deg"), sol.get("heading_sigma_deg")
                        if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in (h, s)):
                            cell.nonfinite += 1
                            continue
                        cell.errors_deg.append(_heading_error_deg(sol, C_true))
                        cell.sigmas_deg.append(float(s))
                        cell.used_s.append(float(sol.get("duration_s") or 0.0))
                        mu = sol.get("method_used") or m
                        cell.methods_used[mu] = cell.methods_used.get(mu, 0) + 1
                csv.unlink()
            results[base.name] = {f"{m}@{int(w)}": cells[(m, w)].row() for m in methods for w in WINDOWS_S}
            if not quiet:
                print(f"{base.name}: done ({time.time() - t_start:.0f} s)", file=sys.stderr)
    return {
        "runs": runs,
        "lat_deg": LAT_DEG,
        "heading_deg": HEADING_DEG,
        "elapsed_s": time.time() - t_start,
        "cpu_s": time.process_time() - cpu_start,
        "bases": {
            b.name: {"motion": b.motion, "sensor": b.sensor, "flags": list(b.flags), "note": b.note}
            for b in bases
        },
        "results": results,
    }


def _commit() -> str:
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return sha + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _fmt(x, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def write_report(res: dict, out_dir: Path, methods: list[str]) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Bench: every method on the real bases of the simulator",
        "",
        f"Measured at commit {_commit()} by `benchmarks/bases_bench.py` ({res['runs']} runs per base, "
        f"{res['cpu_s']:.0f} s of CPU, {res['elapsed_s']:.0f} s wall). "
        "Regenerate: `python -m benchmarks.bases_bench [--runs N]`.",
        "",
        f"Each run: `gyroservice simulate` (latitude {res['lat_deg']} deg, heading {res['heading_deg']} "
        "deg, the base's motion with its phases and step signs drawn by `--motion-seed`, the profile's "
        "turn-on biases drawn by `--seed`), then `gyroservice align FILE --sensor PROFILE --method M "
        "--duration T --json` with the shipped defaults. err: the down component of the attitude error "
        "rotation vector (NED) against the true attitude at the last sample; "
        "sigma: the reported `heading_sigma_deg`; cov: |err| < 2 sigma over the answered runs (a "
        "calibrated Gaussian sigma gives 95 %); used: mean `duration_s` of the answers (the data the "
        "answer came from). Two-position is not run: none of these bases turns between two still "
        "positions.",
        "",
        "| base | what |",
        "|---|---|",
    ]
    for name, b in res["bases"].items():
        lines.append(
            f"| {name} | {b['note']} (`--sensor "
            f"{b['sensor']}`{' ' + ' '.join(b['flags']) if b['flags'] else ''}) |"
        )
    lines.append("")
    for name, rows in res["results"].items():
        lines += [
            f"## {name}",
            "",
            "| method | T (s) | answered | err RMS (deg) | err max (deg) | mean sigma (deg) | cov 2 sigma "
            "| used (s) | refused (first words) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for key, r in rows.items():
            m, w = key.split("@")
            refused = "; ".join(f"{n}x {k}" for k, n in r["refusals"].items()) or "0"
            if r["nonfinite"]:
                refused += f"; {r['nonfinite']}x non-finite answer (exit 0)"
            used = {k: v for k, v in r["methods_used"].items() if k != m}
            mname = m + (f" ({', '.join(f'{k} {v}' for k, v in used.items())})" if used else "")
            cov = r["coverage_2sigma"]
            lines.append(
                f"| {mname} | {w} | {r['answered']}/{res['runs']} | {_fmt(r['err_rms_deg'], '.4f')} | "
                f"{_fmt(r['err_max_deg'], '.3f')} | {_fmt(r['sigma_mean_deg'], '.4f')} | "
                f"{_fmt(None if cov is None else 100 * cov, '.0f')}{'' if cov is None else ' %'} | "
                f"{_fmt(r['used_s_mean'], '.1f')} | {refused} |"
            )
        lines.append("")
    lines += ["![heading error RMS and mean sigma per base and method, 300 s](bases.png)", ""]
    (out_dir / "bases.md").write_text("\n".join(lines))
    (out_dir / "bases.json").write_text(json.dumps(res, indent=1, allow_nan=False) + "\n")
    _plot(res, out_dir / "bases.png", methods)


def _plot(res: dict, path: Path, methods: list[str]) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing (pip install 'gyroservice[analysis]'): no plot", file=sys.stderr)
        return
    names = list(res["results"])
    fig, axes = plt.subplots(1, len(WINDOWS_S), figsize=(6.5 * len(WINDOWS_S), 4.8), sharey=True)
    width = 0.8 / len(methods)
    for ax, w in zip(np.atleast_1d(axes), WINDOWS_S, strict=False):
        for j, m in enumerate(methods):
            x = np.arange(len(names)) + (j - (len(methods) - 1) / 2) * width
            rows = [res["results"][n][f"{m}@{int(w)}"] for n in names]
            err = [r["err_rms_deg"] if r["err_rms_deg"] is not None else np.nan for r in rows]
            sig = [r["sigma_mean_deg"] if r["sigma_mean_deg"] is not None else np.nan for r in rows]
            bars = ax.bar(x, err, width, label=f"{m} err RMS")
            ax.scatter(x, sig, marker="_", s=120, color=bars.patches[0].get_facecolor(), zorder=3)
            for xi, r in zip(x, rows, strict=False):
                if r["answered"] == 0:
                    ax.text(xi, 1.5e-3, "refused", rotation=90, ha="center", va="bottom", fontsize=7)
        ax.set_yscale("log")
        ax.set_ylim(1e-3, 200)
        ax.set_xticks(np.arange(len(names)), names, rotation=30, ha="right", fontsize=8)
        ax.set_title(f"T = {int(w)} s: bars heading error RMS, dashes mean sigma")
        ax.grid(axis="y", alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("deg")
    np.atleast_1d(axes)[-1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=8, help="seeds per base (default 8)")
    p.add_argument("--bases", help="comma-separated subset of: " + ", ".join(b.name for b in BASES))
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated (default: %(default)s)")
    p.add_argument(
        "--out",
        default=str(ROOT / "docs" / "reports" / "bench"),
        help="directory for bases.md, bases.json, bases.png",
    )
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be >= 1")
    bases = list(BASES)
    if args.bases:
        want = [x.strip() for x in args.bases.split(",") if x.strip()]
        unknown = [w for w in want if w not in {b.name for b in BASES}]
        if unknown:
            p.error(f"unknown base(s) {', '.join(unknown)}; choose from {', '.join(b.name for b in BASES)}")
        bases = [b for b in BASES if b.name in want]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    res = run(args.runs, bases, methods, Path(args.out))
    write_report(res, Path(args.out), methods)
    print(f"wrote {Path(args.out) / 'bases.md'} ({res['elapsed_s']:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
