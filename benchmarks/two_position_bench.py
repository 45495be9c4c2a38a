"""Two-position benchmark (R-TWO-POSITION) without the paper-scenario part of the bench.

    python -m benchmarks.two_position_bench --coverage          # writes docs/reports/bench/coverage.md
    python -m benchmarks.two_position_bench --case [--runs 100]  # issue case + turn-angle sweep (stdout)

Uses the same functions and seeds as ``gyroservice bench``, so the numbers are the
bench's (the full bench also writes docs/reports/bench/coverage.md)."""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from gyroservice.analysis.bench import (
    coverage_md,
    coverage_monte_carlo,
    coverage_two_position,
    two_position_monte_carlo,
)
from gyroservice.config import load_sensor_profile


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument(
        "--coverage",
        action="store_true",
        help="coverage Monte Carlo of every method -> docs/reports/bench/coverage.md",
    )
    p.add_argument("--case", action="store_true", help="the issue's case and the turn-angle sweep")
    p.add_argument("--runs", type=int, default=200, help="coverage runs per method (>= 200 for the docs)")
    p.add_argument(
        "--out",
        default=str(Path(__file__).resolve().parent.parent / "docs" / "reports" / "bench" / "coverage.md"),
    )
    args = p.parse_args()
    profile = load_sensor_profile("fog100")
    t0 = time.time()
    if args.coverage:
        cov = coverage_monte_carlo(profile, args.runs)
        cov_tp = coverage_two_position(profile, args.runs)
        meta = {
            "date": time.strftime("%Y-%m-%d"),
            "machine": (
                f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}"
            ),
        }
        Path(args.out).write_text(coverage_md(cov, cov_tp, meta))
        print(json.dumps({"coverage": cov, "two_position": cov_tp}, indent=1))
        print(f"wrote {args.out} in {time.time() - t0:.0f} s")
    if args.case:
        print(json.dumps(two_position_monte_carlo(profile, 100, 30), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
