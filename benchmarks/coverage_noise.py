"""Does the heading sigma hold on noise that is not white? Full-size Monte Carlo of the
aligners on data from the independent generator tests/helpers/imu_errors.py (PyPI python-ins truth
+ low-passed / quantised / drifting noise, glitches), per noise type and method, at 60 and
120 s. Writes docs/reports/coverage-noise.md, the whole file (its only writer; the coverage
of the simulator's noise is `gyroservice bench`'s docs/reports/bench/coverage.md).

Run once:  .venv/bin/python -m benchmarks.coverage_noise [--runs 200] [--fine-runs 40]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from gyroservice.config.profiles import load_sensor_profile
from tests.helpers.imu_errors import (
    DEG,
    DPH,
    FOG_ARW_RAD_SQRT_S,
    KVH_ARW_RAD_SQRT_S,
    KVH_VRW_MPS_SQRT_S,
    UG,
    heading_sigma_bound_rad,
    make_case,
)
from tests.helpers.robust_common import coverage, run

METHODS = ["coarse", "coarse-direct", "differential", "fine"]
KVH = dict(arw=KVH_ARW_RAD_SQRT_S, vrw=KVH_VRW_MPS_SQRT_S)
RAMP = np.array([1.0, -0.6, 0.8]) * 0.01 * DPH / 60.0
# poses cycled over the runs (the pyins truth of each is generated once)
POSES = [
    (45.0, (2.0, -3.0, 30.0)),
    (-30.0, (10.0, -20.0, 200.0)),
    (60.0, (-5.0, 8.0, 300.0)),
    (10.0, (0.0, 0.0, 120.0)),
    (-55.0, (20.0, 5.0, 75.0)),
    (30.0, (-15.0, -10.0, 250.0)),
]

#: name -> (description, make_case options, profile name or None, draw turn-on biases)
CASES = {
    "white": ("white noise, fog100 ARW/VRW, 100 Hz", dict(noise="white"), None, False),
    "lowpass-100Hz": (
        "white noise through a 2nd-order Butterworth at 2 Hz (DC density = ARW), 100 Hz",
        dict(noise="lowpass"),
        None,
        False,
    ),
    "lowpass-1kHz": (
        "KVH 1750 noise through a 2nd-order Butterworth at 5 Hz, 1 kHz",
        dict(noise="lowpass", rate_hz=1000.0, **KVH),
        None,
        False,
    ),
    "quant-carry-1kHz": (
        "KVH 1750 noise, 1 kHz, increments quantised to 2^-20 rad / 2^-16 m/s, residual carried",
        dict(noise="quant-carry", rate_hz=1000.0, **KVH),
        None,
        False,
    ),
    "quant-carry-fog": (
        "fog100 noise (0.03 LSB per sample), 100 Hz, quantised with carry",
        dict(noise="quant-carry"),
        None,
        False,
    ),
    "quant-no-carry": (
        "KVH 1750 noise, 100 Hz, quantised to 2^-21 rad (0.7 sample sigma) without carry",
        dict(noise="quant", lsb_rad=2.0**-21, **KVH),
        None,
        False,
    ),
    "ramp+profile": (
        "fog100 profile, turn-on biases drawn from it, gyro bias ramp 0.01 deg/h per minute",
        dict(noise="white", ramp_gyro_rad_s2=RAMP),
        "fog100",
        True,
    ),
    "ramp": (
        "no profile, no turn-on bias, gyro bias ramp 0.01 deg/h per minute from the first sample",
        dict(noise="white", ramp_gyro_rad_s2=RAMP),
        None,
        False,
    ),
    "glitch": (
        "white noise + one sample of 1 deg/s on one gyro (CRC-valid glitch)",
        dict(noise="white"),
        None,
        False,
    ),
}


def one_case(name: str, duration_s: float, runs: int, fine_runs: int) -> dict:
    desc, kw, prof_name, draw = CASES[name]
    prof = load_sensor_profile(prof_name) if prof_name else None
    out = {m: {"r": [], "s": []} for m in METHODS}
    rate = kw.get("rate_hz", 100.0)
    for k in range(runs):
        rng = np.random.default_rng(10_000 + k)
        lat, rph = POSES[k % len(POSES)]
        extra = {}
        if draw:
            extra["gyro_bias_rad_s"] = rng.standard_normal(3) * np.hypot(0.02, 0.005) * DPH
            extra["accel_bias_mps2"] = rng.standard_normal(3) * np.hypot(50.0, 10.0) * UG
        if name == "glitch":
            extra["glitch"] = (float(rng.uniform(1, duration_s - 1)), int(k % 3), 1.0 * DEG)
        case = make_case(rng, lat_deg=lat, rph_deg=rph, duration_s=duration_s, **kw, **extra)
        for m in METHODS:
            if m == "fine" and (k >= fine_runs or rate > 200):
                continue
            e, s, _ = run(m, case, lat_deg=lat, profile=prof)
            out[m]["r"].append(e / s)
            bound = heading_sigma_bound_rad(kw.get("arw", FOG_ARW_RAD_SQRT_S), lat, duration_s)
            out[m]["s"].append(s / bound)
    return {"desc": desc, "profile": prof_name, "methods": out}


def table(name: str, res: dict[float, dict]) -> str:
    first = next(iter(res.values()))
    lines = [
        f"### {name}",
        "",
        first["desc"]
        + (
            f"; sensor profile `{first['profile']}`."
            if first["profile"]
            else "; no sensor profile (the sigma is the noise part only)."
        ),
        "",
        "| method | T (s) | runs | fraction abs(error) < 2 sigma | RMS error/sigma | mean sigma / bound |",
        "|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        for T, r in res.items():
            d = r["methods"][m]
            if not d["r"]:
                continue
            cov, rms = coverage(d["r"])
            lines.append(f"| {m} | {T:.0f} | {len(d['r'])} | {cov:.3f} | {rms:.2f} | {np.mean(d['s']):.2f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=200)
    p.add_argument(
        "--fine-runs", type=int, default=40, help="runs of the (slower) Kalman filter, 100 Hz cases only"
    )
    p.add_argument("--durations", default="60,120")
    p.add_argument("--out", default=str(ROOT / "docs" / "reports" / "coverage-noise.md"))
    p.add_argument("--cases", default=",".join(CASES))
    a = p.parse_args()
    t0 = time.time()
    parts = []
    for name in a.cases.split(","):
        res = {}
        for T in (float(x) for x in a.durations.split(",")):
            res[T] = one_case(name, T, a.runs, a.fine_runs)
            print(f"{name} {T:.0f} s done, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
        parts.append(table(name, res))
    head = (
        f"# Does the heading sigma hold on non-white noise, glitches and drift?\n\n"
        f"Generated on {date.today().isoformat()} ({platform.machine()}, CPython "
        f"{platform.python_version()}) by `python -m benchmarks.coverage_noise --runs {a.runs} --fine-runs "
        f"{a.fine_runs}` in {time.time() - t0:.0f} s. Truth: PyPI `python-ins` (`pyins.sim.generate_imu`, "
        "its own Earth model) at six latitude/attitude poses, errors added by "
        "`tests/helpers/imu_errors.py`. The bound is ARW / (W cos L sqrt(T)) with the generated ARW (the "
        "DC density). `fine` (the same robust means, in its information form) runs on the 100 Hz cases. "
        "How the sigma is computed and when it does not hold: "
        "[alignment.md](../design/alignment.md#how-sigma-is-computed-and-when-it-does-not-hold).\n\n"
    )
    path = Path(a.out)
    path.write_text(head + "\n".join(parts))
    print(f"wrote {path} in {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
