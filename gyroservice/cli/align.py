"""``gyroservice align``: an alignment from a recorded file (the CSV contract or PSINS
``.imu`` counts), gated by the base-motion classifier as the daemon is."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, NoReturn

from ..errors import UserError
from ._common import finite_float, load_profile

if TYPE_CHECKING:
    from ..samples import ImuBlock
    from ..stationarity import MotionEvent


def _refuse(method: str, event: MotionEvent) -> NoReturn:
    """A window the method cannot take: exit with the classifier's reason."""
    from ..state import BaseMotion
    from ..stationarity import swaying_refusal

    if event.verdict is BaseMotion.SWAYING:
        raise UserError(f"{swaying_refusal(method)}; swaying from t={event.t_s:.2f} s")
    if event.provisional:
        raise UserError(
            f"data is moving at t={event.t_s:.2f} s: {event.reason}; no turn or travel was seen, but "
            f"method {method} needs a still base: use --method sway or auto (the default), or a "
            "recording where the unit stands still"
        )
    raise UserError(f"data is moving at t={event.t_s:.2f} s: {event.reason}")


def _site_flags_in_range(args: argparse.Namespace) -> None:
    """--lon and --height within the ranges of the config's [site] (one rule for both)."""
    from ..config._base import field_range
    from ..config.sections import SiteConfig

    for flag, key in (("--lon", "longitude_deg"), ("--height", "height_m")):
        rng = field_range(SiteConfig, key)
        v = getattr(args, flag[2:])
        if rng is not None and not rng.lo <= v <= rng.hi:
            raise UserError(f"{flag} {v:g}: outside {rng.text()} (as [site] {key})")


#: what ``align --format`` reads: the CSV contract, and the PSINS toolbox's .imu counts
OFFLINE_FORMATS = ("csv", "psins")


def _offline_reader(args: argparse.Namespace) -> tuple[Callable[[str], Iterator[ImuBlock]], type[Exception]]:
    """The block reader and its error class for ``args.format``. A PSINS file's header
    gives the site: --lat/--lon/--height left out are taken from it."""
    if args.format == "psins":
        from ..io_psins import PsinsFormatError, read_psins_blocks, read_psins_header

        try:
            hdr = read_psins_header(args.file)
        except PsinsFormatError as exc:
            raise UserError(str(exc)) from None
        for name, value in (("lat", hdr.latitude_deg), ("lon", hdr.longitude_deg), ("height", hdr.height_m)):
            if getattr(args, name) is None:
                setattr(args, name, value)
        return read_psins_blocks, PsinsFormatError
    from ..io_csv import CsvFormatError, read_csv_blocks

    args.lon = 0.0 if args.lon is None else args.lon
    args.height = 0.0 if args.height is None else args.height
    return read_csv_blocks, CsvFormatError


def cmd_align(args: argparse.Namespace) -> int:
    """Align from ``args.file`` and print the solution (text or ``--json``)."""
    import numpy as np

    from .. import jsonsafe
    from ..aligners.base import aligner_class, make_aligner
    from ..earth import Site
    from ..errors import AlignmentError
    from ..state import BaseMotion
    from ..stationarity import StationarityMonitor, WindowCutter

    if args.format not in OFFLINE_FORMATS:
        raise UserError(
            f"--format {args.format}: offline formats are {', '.join(OFFLINE_FORMATS)} "
            f"(raw logs: gyroservice replay)"
        )
    read_blocks, FormatError = _offline_reader(args)
    if args.lat is None:
        raise UserError("--lat is required (latitude, deg) for --format csv")
    if not -90 <= args.lat <= 90:
        raise UserError(f"--lat {args.lat}: must be between -90 and 90 deg")
    _site_flags_in_range(args)
    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise UserError(f"--duration {args.duration}: must be a finite number of seconds > 0")
    # the gate's limits: from the noise (capped at the defaults) unless the user gives them
    noise_limits = not (
        args.fixed_limits or args.max_rate_dps is not None or args.max_vibration_mg is not None
    )
    if args.max_rate_dps is None:
        args.max_rate_dps = 0.1
    if args.max_vibration_mg is None:
        args.max_vibration_mg = 1.0
    for flag, v in (("--max-rate-dps", args.max_rate_dps), ("--max-vibration-mg", args.max_vibration_mg)):
        if not v > 0:
            raise UserError(f"{flag} {v}: must be > 0")
    site = Site.from_deg(args.lat, args.lon, args.height)
    profile = load_profile(args.sensor)
    try:
        cls = aligner_class(args.method)
        # the flags go to the methods whose Options have them
        flags = {
            "tf_s": args.tf,
            "coarse": args.coarse,
            "min_turn_deg": args.min_turn_deg,
            "max_rate_dps": args.max_rate_dps,
            "max_vibration_mg": args.max_vibration_mg,
            "noise_limits": noise_limits,
        }
        opts = {k: v for k, v in flags.items() if k in cls.Options.model_fields}
        aligner = make_aligner(args.method, site, profile, **opts)
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    # the base-motion gate: a method that restarts on motion refuses data it does not take
    # (a static method on a swaying base, with that reason). One that keeps going through
    # motion classifies its windows itself; sway is refused only moving data
    needs = cls.needs
    gated = not needs.through_motion and not needs.takes(BaseMotion.MOVING)
    cutter = None
    held = None  # a provisional MOVING event: the horizon may yet call the base swaying
    t0 = None
    try:
        for whole in read_blocks(args.file):
            block = whole
            if t0 is None and len(block):
                t0 = block.t_s[0]
                rate = 1.0 / np.median(np.diff(block.t_s[:1000])) if len(block) > 1 else 100.0
                cutter = (
                    WindowCutter(
                        StationarityMonitor(
                            rate, profile, args.max_rate_dps, args.max_vibration_mg, noise_limits=noise_limits
                        )
                    )
                    if gated
                    else None
                )
            if args.duration is not None:
                block = block.select(block.t_s < t0 + args.duration)
                if len(block) == 0:
                    break
            if cutter is not None:
                for _, e in cutter.feed(block):
                    if e is None:
                        continue
                    if needs.takes(e.verdict):
                        if e.verdict is BaseMotion.SWAYING:
                            held = None  # the horizon calls the motion so far swaying
                        continue
                    if e.provisional:
                        held = held or e
                        continue
                    _refuse(cls.name, e)
            aligner.update(block)
        # a provisional MOVING is motion the horizon could not yet call swaying (no turn or
        # travel): a method that takes a swaying base answers on it, as auto and the daemon do
        if held is not None and not needs.takes(BaseMotion.SWAYING):
            _refuse(cls.name, held)
        if t0 is None:
            raise UserError(f"{args.file}: too few samples: the file has no data rows")
        sol = aligner.solution()
    except FormatError as exc:
        raise UserError(str(exc)) from None
    except AlignmentError as exc:
        raise UserError(str(exc)) from None
    cons = sol.details.get("consistency")
    if cons and not cons["latitude_consistent"]:
        print(
            f"gyroservice align: warning: the data imply latitude {cons['latitude_implied_deg']:.2f} deg "
            f"(1 sigma {cons['latitude_sigma_deg']:.2f}), not {args.lat} deg: check --lat, or the unit moved",
            file=sys.stderr,
        )
    if cons and not cons["gravity_consistent"]:
        print(
            f"gyroservice align: warning: measured specific force {cons['gravity_measured_mps2']:.5f} m/s^2 "
            "differs from "
            f"normal gravity {cons['gravity_model_mps2']:.5f} m/s^2 at the given site: check --height/--lat",
            file=sys.stderr,
        )
    if args.json:
        try:
            text = jsonsafe.dumps(sol.to_json_dict() | {"latitude_deg": args.lat}, indent=2)
        except jsonsafe.NonFiniteError as exc:  # a figure of the answer itself: no answer
            raise UserError(f"{sol.method}: {exc}") from None
        print(text)
    else:
        used = f" ({sol.method_used})" if sol.method_used and sol.method_used != sol.method else ""
        print(
            f"method   {sol.method}{used}\nroll     {sol.roll_deg:10.4f} deg\npitch    {sol.pitch_deg:10.4f} "
            "deg\n"
            f"heading  {sol.heading_deg:10.4f} deg  (1 sigma {sol.heading_sigma_deg:.4f} deg, "
            f"{sol.sigma_basis})\n"
            f"samples  {sol.samples} over {sol.duration_s:.2f} s"
        )
        auto = sol.details.get("auto") if isinstance(sol.details, dict) else None
        if auto and "data_used_s" in auto:
            print(f"data     {auto['data_used_s']:.0f} of {auto['window_s']:.0f} s used: {auto['because']}")
        gb, ab = sol.gyro_bias_ned_dph, sol.accel_bias_ned_ug
        if any(x is not None for x in gb):

            def fmt(v: float | None, u: str) -> str:
                return "unobservable" if v is None else f"{v:+.5f} {u}"

            print(f"gyro bias N {fmt(gb[0], 'deg/h')}, E {fmt(gb[1], 'deg/h')}, D {fmt(gb[2], 'deg/h')}")
            print(f"accel bias N {fmt(ab[0], 'ug')}, E {fmt(ab[1], 'ug')}, D {fmt(ab[2], 'ug')}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``align`` to the ``gyroservice`` parser."""
    a = sub.add_parser("align", help="align from a recorded file")
    a.add_argument("file")
    a.add_argument(
        "--format",
        default="csv",
        help="csv (t,gx,gy,gz,ax,ay,az: s, rad/s, m/s^2, body FRD) | psins (the PSINS toolbox's .imu "
        "counts; the site defaults to its header's)",
    )
    a.add_argument("--lat", type=finite_float, default=None, help="latitude, deg (required for csv)")
    a.add_argument(
        "--lon", type=finite_float, default=None, help="longitude, deg (default 0, or a psins header's)"
    )
    a.add_argument(
        "--height", type=finite_float, default=None, help="height, m (default 0, or a psins header's)"
    )
    a.add_argument(
        "--method",
        default="auto",
        help="an installed alignment method (entry points gyroservice.aligners; "
        "an unknown name lists them); auto (default): the one that fits the base motion",
    )
    a.add_argument("--duration", type=finite_float, help="use only the first S seconds")
    a.add_argument("--sensor", default=None, help="sensor profile (adds the bias floor to the sigma)")
    a.add_argument("--tf", type=finite_float, default=0.05, help="differential: free-run time T_f, s")
    a.add_argument(
        "--coarse", default="triad", choices=["triad", "direct"], help="differential: coarse formulation"
    )
    a.add_argument("--max-rate-dps", type=finite_float, default=0.1, help="stationarity: rotation limit")
    a.add_argument("--max-vibration-mg", type=finite_float, default=1.0, help="stationarity: vibration limit")
    a.add_argument(
        "--fixed-limits",
        action="store_true",
        help="stationarity: judge the window means against --max-rate-dps / --max-vibration-mg only "
        "(default: 6 sigma of the noise the data or profile shows, capped by them)",
    )
    a.add_argument(
        "--min-turn-deg", type=finite_float, default=20.0, help="two-position: smallest turn accepted"
    )
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_align)
