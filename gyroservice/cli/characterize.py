"""``gyroservice characterize LOG``: Allan deviation of a long stationary log.

Prints ARW, bias instability (Allan floor) and VRW, writes ``allan.png`` and
``allan.json`` to ``--out`` and, with ``--profile-out``, a sensor profile in the
format the service reads. The whole log is held in memory (Allan deviation needs
the full series): 1 h at 100 Hz is about 17 MB.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import UserError
from ._common import load_profile


def cmd_characterize(args: argparse.Namespace) -> int:
    from .. import jsonsafe
    from .._extras import require_analysis

    require_analysis("gyroservice characterize", "allantools", "matplotlib")
    from ..analysis.characterize import (
        FLICKER_B_FACTOR,
        characterize_arrays,
        load_log,
        plot_allan,
        to_profile,
    )
    from ..io_csv import CsvFormatError

    if args.format != "csv":
        raise UserError(f"--format {args.format}: only csv is supported")
    if args.rate is not None and not 0 < args.rate < float("inf"):
        raise UserError(f"--rate {args.rate}: must be a finite number of Hz > 0")
    base = load_profile(args.base) if args.base else None
    try:
        t, g, a, rate, gaps = load_log(args.log, args.rate)
    except CsvFormatError as exc:
        raise UserError(str(exc)) from None
    except ValueError as exc:
        raise UserError(f"{args.log}: {exc}") from None
    if len(t) < 100:
        raise UserError(
            f"{args.log}: too few samples ({len(t)}): a characterisation needs a long stationary log (1 h or "
            "more)"
        )
    if gaps:
        print(
            f"gyroservice characterize: warning: {gaps} gap(s) in the time stamps; "
            "Allan deviation assumes uniform "
            "sampling (the samples are used as if contiguous)",
            file=sys.stderr,
        )
    dur = len(t) / rate
    if dur < 1800:
        print(
            f"gyroservice characterize: warning: {dur:.0f} s of data; the bias-instability floor needs about "
            "an hour (the fit uses averaging times up to a ninth of the record)",
            file=sys.stderr,
        )
    try:
        ch = characterize_arrays(g, a, rate)
    except ValueError as exc:
        raise UserError(f"{args.log}: {exc}") from None
    for w in ch.warnings:
        print(f"gyroservice characterize: warning: not stationary: {w}", file=sys.stderr)
    if ch.unresolved:
        print(
            "gyroservice characterize: warning: below what the record can resolve, written as its resolution "
            f"limit (the fit's own 1-sigma): {', '.join(ch.unresolved)}",
            file=sys.stderr,
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_allan(
        ch,
        out / "allan.png",
        title=f"Allan deviation of {Path(args.log).name}: {dur / 3600:.2f} h at {rate:g} Hz",
    )
    d = ch.to_json_dict()
    try:
        allan_json = jsonsafe.dumps(d, indent=1)
    except jsonsafe.NonFiniteError as exc:
        raise UserError(
            f"{args.log}: the characterisation is not finite ({exc}): the record is degenerate"
        ) from None
    (out / "allan.json").write_text(allan_json)
    prof_path = None
    if args.profile_out:
        from pydantic import ValidationError

        try:
            prof = to_profile(ch, args.name or f"characterized {Path(args.log).name}", base)
        except ValidationError as exc:  # a figure outside what a profile may hold: say which
            what = "; ".join(f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors())
            raise UserError(
                f"{args.log}: the measured figures do not make a valid sensor profile ({what})"
            ) from None
        from ..config import save_sensor_profile

        prof_path = save_sensor_profile(prof, args.profile_out)
        if base is None:
            print(
                "gyroservice characterize: warning: no --base profile: the turn-on bias sigmas in the "
                "profile are "
                "set to the measured in-run floor (a lower bound); edit them or pass --base",
                file=sys.stderr,
            )
    summary = {
        "log": str(args.log),
        "samples": len(t),
        "duration_s": dur,
        "rate_hz": rate,
        "gyro_arw_dpsh": d["gyro_arw_dpsh"],
        "gyro_bias_instability_dph": d["gyro_bias_instability_dph"],
        "gyro_bias_instability_ieee952_B_dph": d["gyro_bias_instability_dph"] / FLICKER_B_FACTOR,
        "accel_vrw_mpsph": d["accel_vrw_mpsph"],
        "accel_bias_instability_ug": d["accel_bias_instability_ug"],
        "plot": str(png),
        "json": str(out / "allan.json"),
        "profile": None if prof_path is None else str(prof_path),
        "written_as_resolution_limit": d["written_as_resolution_limit"],
        "warnings": d["warnings"],
    }
    if args.json:
        print(jsonsafe.dumps(summary, indent=2))
    else:
        print(f"log                {args.log}: {len(t)} samples, {dur / 3600:.3f} h at {rate:g} Hz")
        print(
            f"gyro  ARW          {d['gyro_arw_dpsh']:.5g} deg/sqrt(h)   (per axis: "
            + ", ".join(f"{c['random_walk_dpsh']:.4g}" for c in d["gyro"])
            + ")"
            + _limit_note(ch.gyro, "random_walk_resolved")
        )
        print(
            f"gyro  bias instab. {d['gyro_bias_instability_dph']:.5g} deg/h (Allan floor; "
            "IEEE 952 B = floor/0.664 = "
            f"{summary['gyro_bias_instability_ieee952_B_dph']:.4g})" + _limit_note(ch.gyro, "floor_resolved")
        )
        print(
            f"accel VRW          {d['accel_vrw_mpsph']:.5g} m/s/sqrt(h)"
            + _limit_note(ch.accel, "random_walk_resolved")
        )
        print(
            f"accel bias instab. {d['accel_bias_instability_ug']:.5g} ug (Allan floor)"
            + _limit_note(ch.accel, "floor_resolved")
        )
        print(f"plot {png}, numbers {out / 'allan.json'}" + (f", profile {prof_path}" if prof_path else ""))
    return 0


def _limit_note(fits: Sequence[Any], attr: str) -> str:
    """ " (axes ...: resolution limit)" when some axes' figure is the record's resolution limit."""
    axes = [f.channel for f in fits if not getattr(f, attr)]
    return f"  [{', '.join(axes)}: not resolved, the record's resolution limit]" if axes else ""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``characterize`` to the ``gyroservice`` parser."""
    c = sub.add_parser(
        "characterize", help="Allan deviation of a long stationary log: ARW, bias instability, VRW"
    )
    c.add_argument("log", help="CSV log (t,gx,gy,gz,ax,ay,az; rad/s, m/s^2), stationary, ideally 1 h or more")
    c.add_argument("--format", default="csv")
    c.add_argument("--out", default=".", help="folder for allan.png and allan.json (default: current folder)")
    c.add_argument("--profile-out", help="write a sensor profile (TOML, the format the service reads)")
    c.add_argument(
        "--base",
        help="profile whose turn-on biases, scale factors, misalignments are copied (not measurable here)",
    )
    c.add_argument("--name", help="name for the written profile")
    c.add_argument("--rate", type=float, help="sample rate, Hz (default: from the time stamps)")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_characterize)
