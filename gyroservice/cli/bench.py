"""``gyroservice bench``: the paper's comparison over its 50 scenarios (the analysis extra)."""

from __future__ import annotations

import argparse
from pathlib import Path


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the bench and write its tables to ``--out``."""
    from ..analysis.bench import run_bench

    run_bench(Path(args.out), quick=args.quick, raw=Path(args.raw) if args.raw else None)
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``bench`` to the ``gyroservice`` parser."""
    b = sub.add_parser("bench", help="the paper's comparison over its 50 scenarios; writes docs/reports/bench")
    b.add_argument("--out", default="docs/reports/bench")
    b.add_argument("--quick", action="store_true", help="fewer scenarios and Monte Carlo runs (smoke test)")
    b.add_argument("--raw", default=None, help="also write every scenario's raw runs to this JSON file")
    b.set_defaults(func=cmd_bench)
