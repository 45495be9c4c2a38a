"""The ``gyroservice`` command line: simulate, align, bench, and the daemon commands.

Errors in the user's input are one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from . import jsonsafe
from .errors import EX_BROKEN_PIPE, ConfigError, ProfileError, UserError, exit_code


def finite_float(text: str) -> float:
    """An argparse type: a float that is a number (NaN and +-inf are refused, exit 2)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _profile(name):
    if name is None or name == "none":
        return None
    from .config import load_sensor_profile

    try:
        return load_sensor_profile(name)
    except ConfigError as exc:
        # the keys and what is wrong with each, on one line
        what = "; ".join(f"{k}: {m}" if k else m for k, m in exc.problems) or str(exc).splitlines()[0]
        raise ProfileError(f"sensor profile {name!r}: {what}") from None
    except (OSError, ValueError) as exc:
        raise ProfileError(f"sensor profile {name!r}: {str(exc).splitlines()[0]}") from None


# ---------------------------------------------------------------- simulate
def _simulate_blocks(args):
    from .earth import Site
    from .sim import ImuErrors, Pose, paper_scenario, simulate_static

    profile = _profile(args.sensor)
    if args.scenario is not None:
        try:
            sc = paper_scenario(args.scenario)
        except KeyError as exc:
            raise UserError(str(exc.args[0])) from None
        pose = sc.pose
        noise = ImuErrors.from_profile(profile, biases=False) if profile is not None else ImuErrors()
        errors = sc.with_noise(noise.gyro_arw_rad_sqrt_s, noise.accel_vrw_mps_sqrt_s) if not args.no_noise else sc.errors
    else:
        site = Site.from_deg(args.lat, args.lon, args.height)
        pose = Pose(site, *np.radians([args.roll, args.pitch, args.heading]))
        if profile is None:
            errors = ImuErrors()
        else:
            rng = np.random.default_rng(args.seed)
            errors = ImuErrors.from_profile(profile, rng, biases=not args.no_bias, noise=not args.no_noise)
    rate = args.rate if args.rate else (profile.rate_hz if profile is not None else 100.0)
    errors = _real_unit_errors(args, errors)
    if args.motion is not None:
        if args.two_position:
            raise UserError("--motion and --two-position cannot be combined")
        from .sim.trajectory import Trajectory, named_motion, simulate_trajectory

        try:
            motion = named_motion(args.motion)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        if args.motion_seed is not None:  # a Monte Carlo draw of the motion's phases and step signs
            motion = motion.with_phases(np.random.default_rng(args.motion_seed))
        traj = Trajectory(pose.site, pose.roll_rad, pose.pitch_rad, pose.yaw_rad, motion)
        args.trajectory = traj
        blocks = simulate_trajectory(traj, errors, rate, args.duration, seed=args.seed)
    elif args.two_position:
        from .sim.two_position import simulate_two_position

        blocks = simulate_two_position(pose, errors, rate, args.duration, args.turn_deg, args.turn_s,
                                       args.second_s if args.second_s else args.duration, seed=args.seed)
    else:
        blocks = simulate_static(pose, errors, rate, args.duration, seed=args.seed)
    return pose, errors, rate, blocks


#: simulate: the longest run (a day) and the rates a unit outputs (as the profiles' rate_hz)
MAX_SIM_DURATION_S = 86_400.0
SIM_RATE_HZ = (1.0, 10_000.0)


def _vector3(text: str, flag: str) -> np.ndarray:
    """``"x,y,z"`` (or one value for all three axes) -> a finite 3-vector."""
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise UserError(f"{flag} {text!r}: expected X,Y,Z (body FRD) or one number") from None
    if v.size == 1:
        v = np.repeat(v, 3)
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise UserError(f"{flag} {text!r}: expected 3 finite numbers X,Y,Z (body FRD) or one")
    return v


def _real_unit_errors(args, errors):
    """``errors`` plus what the simulate flags of a real unit ask: integer-count
    quantisation with carried remainder and bias steps."""
    from .constants import MPS2_PER_UG, RAD_PER_ARCSEC, RAD_S_PER_DPH

    gq, aq = args.gyro_quantum_arcsec, args.accel_quantum_ugs
    for flag, q in (("--gyro-quantum-arcsec", gq), ("--accel-quantum-ugs", aq)):
        if not (np.isfinite(q) and q >= 0):
            raise UserError(f"{flag} {q}: must be a finite count size >= 0 (0: not quantised)")
    steps = {}
    if args.gyro_bias_step_dph is not None:
        steps["gyro_bias_step_rad_s"] = _vector3(args.gyro_bias_step_dph, "--gyro-bias-step-dph") * RAD_S_PER_DPH
        steps["gyro_bias_step_t_s"] = args.bias_step_at
    if args.accel_bias_step_ug is not None:
        steps["accel_bias_step_mps2"] = _vector3(args.accel_bias_step_ug, "--accel-bias-step-ug") * MPS2_PER_UG
        steps["accel_bias_step_t_s"] = args.bias_step_at
    if steps and not (np.isfinite(args.bias_step_at) and args.bias_step_at >= 0):
        raise UserError(f"--bias-step-at {args.bias_step_at}: must be a time >= 0 s from the first sample")
    if not (gq or aq or steps):
        return errors
    return errors.with_real_unit(gyro_quantum_rad=gq * RAD_PER_ARCSEC, accel_quantum_mps=aq * MPS2_PER_UG, **steps)


def cmd_simulate(args) -> int:
    if not 0 < args.duration <= MAX_SIM_DURATION_S:
        raise UserError(f"--duration {args.duration}: must be > 0 and at most {MAX_SIM_DURATION_S:g} s")
    if args.rate is not None and not SIM_RATE_HZ[0] <= args.rate <= SIM_RATE_HZ[1]:
        raise UserError(f"--rate {args.rate}: must be between {SIM_RATE_HZ[0]:g} and {SIM_RATE_HZ[1]:g} Hz")
    if not -90 <= args.lat <= 90:
        raise UserError(f"--lat {args.lat}: must be between -90 and 90 deg")
    pose, errors, rate, blocks = _simulate_blocks(args)
    args.rate_used = rate
    fmt = args.format
    if fmt == "csv":
        if args.serial or args.can:
            wire = "|".join(n for n in _driver_names() if n != "csv")
            raise UserError(f"--serial/--can need a wire format: --format {wire}")
        from .io_csv import write_csv

        out = args.output or "-"
        if out == "-":
            raise UserError("csv needs --output FILE")
        n = write_csv(out, blocks)
        print(jsonsafe.dumps({"output": out, "samples": n, "rate_hz": rate, "truth": _truth(pose, args)}))
        return 0
    from .sim.stream import emit

    if not (args.serial or args.can or args.output):
        raise UserError(f"--format {fmt} needs an output: --output FILE, --serial URL or --can INTERFACE:CHANNEL")
    try:
        stats = emit(blocks, fmt, rate, serial_url=args.serial, can_spec=args.can, out_path=args.output,
                     speed=args.speed, options=_driver_options(fmt, args.driver_option))
    except NotImplementedError as exc:  # a decode-only driver (psins)
        raise UserError(str(exc)) from None
    print(jsonsafe.dumps({"format": fmt, "rate_hz": rate, "sent": dict(stats) if stats else None,
                          "truth": _truth(pose, args)}),
          file=sys.stderr)
    return 0


def _driver_options(fmt: str, pairs: list[str]) -> dict:
    """``--driver-option KEY=VALUE`` pairs, checked by the driver's options model (the
    keys and values its ``[input.<driver>]`` section takes)."""
    from pydantic import ValidationError

    from .drivers import load_driver

    opts = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UserError(f"--driver-option {pair!r}: expected KEY=VALUE")
        opts[key.strip()] = value.strip()
    if opts:
        try:
            opts = load_driver(fmt).Options(**opts).model_dump(exclude_none=True)
        except ValidationError as exc:
            err = exc.errors()[0]
            raise UserError(f"--driver-option {'.'.join(str(x) for x in err['loc'])}: {err['msg']}") from None
    return opts


def _truth(pose, args) -> dict:
    """The attitude an aligner should report: for a two-position run, the final position's."""
    if getattr(args, "trajectory", None) is not None:  # a swaying run: the attitude at the last sample
        from .attitude import euler_from_dcm_bn

        n = int(round(args.duration * (args.rate_used)))
        roll, pitch, yaw = np.degrees(euler_from_dcm_bn(args.trajectory.C_bn(n / args.rate_used)))
        return {"latitude_deg": pose.site.latitude_deg, "roll_deg": float(roll), "pitch_deg": float(pitch),
                "heading_deg": float(yaw % 360), "final_position": False, "motion": args.motion,
                "at_last_sample": True}
    if args.two_position:
        from .sim.two_position import final_pose

        pose = final_pose(pose, args.turn_deg)
    roll, pitch, yaw = np.degrees([pose.roll_rad, pose.pitch_rad, pose.yaw_rad])
    return {"latitude_deg": pose.site.latitude_deg, "roll_deg": float(roll), "pitch_deg": float(pitch),
            "heading_deg": float(yaw % 360), "final_position": bool(args.two_position)}


# ---------------------------------------------------------------- drivers
def _driver_names() -> list[str]:
    from .drivers import available_drivers

    return sorted(available_drivers())


def cmd_drivers(args) -> int:
    """The installed drivers (the ``gyroservice.drivers`` entry points). A broken entry point
    is listed with its error and makes the exit status 1."""
    from .drivers import DriverInfo, installed_drivers

    found = installed_drivers()
    broken = [str(d) for d in found if not isinstance(d, DriverInfo)]
    good = [d for d in found if isinstance(d, DriverInfo)]
    if args.json:
        print(jsonsafe.dumps([d.as_dict() for d in good] + [{"error": e} for e in broken], indent=2))
    else:
        w_name = max((len(d.name) for d in good), default=4)
        w_dist = max((len(d.distribution or "?") for d in good), default=1)
        for d in good:
            keys = ", ".join(d.options_schema.get("properties", {})) or "-"
            print(f"{d.name:{w_name}s}  {d.kind:6s}  {d.distribution or '?':{w_dist}s}  options: {keys}")
        for e in broken:
            print(f"broken: {e}", file=sys.stderr)
    return 1 if broken else 0


# ---------------------------------------------------------------- align
def _refuse(method: str, event) -> None:
    """A window the method cannot take: exit with the classifier's reason."""
    from .state import BaseMotion
    from .stationarity import swaying_refusal

    if event.verdict is BaseMotion.SWAYING:
        raise UserError(f"{swaying_refusal(method)}; swaying from t={event.t_s:.2f} s")
    if event.provisional:
        raise UserError(f"data is moving at t={event.t_s:.2f} s: {event.reason}; no turn or travel was seen, but "
                        f"method {method} needs a still base: use --method sway or auto (the default), or a "
                        "recording where the unit stands still")
    raise UserError(f"data is moving at t={event.t_s:.2f} s: {event.reason}")


def _site_flags_in_range(args) -> None:
    """--lon and --height within the ranges of the config's [site] (one rule for both)."""
    from .config._base import field_range
    from .config.sections import SiteConfig

    for flag, key in (("--lon", "longitude_deg"), ("--height", "height_m")):
        rng = field_range(SiteConfig, key)
        v = getattr(args, flag[2:])
        if rng is not None and not rng.lo <= v <= rng.hi:
            raise UserError(f"{flag} {v:g}: outside {rng.text()} (as [site] {key})")


#: what ``align --format`` reads: the CSV contract, and the PSINS toolbox's .imu counts
OFFLINE_FORMATS = ("csv", "psins")


def _offline_reader(args):
    """The block reader and its error class for ``args.format``. A PSINS file's header
    gives the site: --lat/--lon/--height left out are taken from it."""
    if args.format == "psins":
        from .io_psins import PsinsFormatError, read_psins_blocks, read_psins_header

        try:
            hdr = read_psins_header(args.file)
        except PsinsFormatError as exc:
            raise UserError(str(exc)) from None
        for name, value in (("lat", hdr.latitude_deg), ("lon", hdr.longitude_deg), ("height", hdr.height_m)):
            if getattr(args, name) is None:
                setattr(args, name, value)
        return read_psins_blocks, PsinsFormatError
    from .io_csv import CsvFormatError, read_csv_blocks

    args.lon = 0.0 if args.lon is None else args.lon
    args.height = 0.0 if args.height is None else args.height
    return read_csv_blocks, CsvFormatError


def cmd_align(args) -> int:
    from .aligners.base import aligner_class, make_aligner
    from .errors import AlignmentError
    from .earth import Site
    from .state import BaseMotion
    from .stationarity import StationarityMonitor, WindowCutter

    if args.format not in OFFLINE_FORMATS:
        raise UserError(f"--format {args.format}: offline formats are {', '.join(OFFLINE_FORMATS)} "
                        f"(raw logs: gyroservice replay)")
    read_blocks, FormatError = _offline_reader(args)
    if args.lat is None:
        raise UserError("--lat is required (latitude, deg) for --format csv")
    if not -90 <= args.lat <= 90:
        raise UserError(f"--lat {args.lat}: must be between -90 and 90 deg")
    _site_flags_in_range(args)
    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise UserError(f"--duration {args.duration}: must be a finite number of seconds > 0")
    # the gate's limits: from the noise (capped at the defaults) unless the user gives them
    noise_limits = not (args.fixed_limits or args.max_rate_dps is not None or args.max_vibration_mg is not None)
    if args.max_rate_dps is None:
        args.max_rate_dps = 0.1
    if args.max_vibration_mg is None:
        args.max_vibration_mg = 1.0
    for flag, v in (("--max-rate-dps", args.max_rate_dps), ("--max-vibration-mg", args.max_vibration_mg)):
        if not v > 0:
            raise UserError(f"{flag} {v}: must be > 0")
    site = Site.from_deg(args.lat, args.lon, args.height)
    profile = _profile(args.sensor)
    try:
        cls = aligner_class(args.method)
        # the flags go to the methods whose Options have them
        flags = {"tf_s": args.tf, "coarse": args.coarse, "min_turn_deg": args.min_turn_deg,
                 "max_rate_dps": args.max_rate_dps, "max_vibration_mg": args.max_vibration_mg,
                 "noise_limits": noise_limits}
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
        for block in read_blocks(args.file):
            if t0 is None and len(block):
                t0 = block.t_s[0]
                rate = 1.0 / np.median(np.diff(block.t_s[: 1000])) if len(block) > 1 else 100.0
                cutter = WindowCutter(StationarityMonitor(rate, profile, args.max_rate_dps, args.max_vibration_mg,
                                                          noise_limits=noise_limits)) if gated else None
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
        print(f"gyroservice align: warning: the data imply latitude {cons['latitude_implied_deg']:.2f} deg "
              f"(1 sigma {cons['latitude_sigma_deg']:.2f}), not {args.lat} deg: check --lat, or the unit moved", file=sys.stderr)
    if cons and not cons["gravity_consistent"]:
        print(f"gyroservice align: warning: measured specific force {cons['gravity_measured_mps2']:.5f} m/s^2 differs from "
              f"normal gravity {cons['gravity_model_mps2']:.5f} m/s^2 at the given site: check --height/--lat", file=sys.stderr)
    if args.json:
        try:
            text = jsonsafe.dumps(sol.to_json_dict() | {"latitude_deg": args.lat}, indent=2)
        except jsonsafe.NonFiniteError as exc:  # a figure of the answer itself: no answer
            raise UserError(f"{sol.method}: {exc}") from None
        print(text)
    else:
        used = f" ({sol.method_used})" if sol.method_used and sol.method_used != sol.method else ""
        print(f"method   {sol.method}{used}\nroll     {sol.roll_deg:10.4f} deg\npitch    {sol.pitch_deg:10.4f} deg\n"
              f"heading  {sol.heading_deg:10.4f} deg  (1 sigma {sol.heading_sigma_deg:.4f} deg, {sol.sigma_basis})\n"
              f"samples  {sol.samples} over {sol.duration_s:.2f} s")
        auto = sol.details.get("auto") if isinstance(sol.details, dict) else None
        if auto and "data_used_s" in auto:
            print(f"data     {auto['data_used_s']:.0f} of {auto['window_s']:.0f} s used: {auto['because']}")
        gb, ab = sol.gyro_bias_ned_dph, sol.accel_bias_ned_ug
        if any(x is not None for x in gb):
            fmt = lambda v, u: "unobservable" if v is None else f"{v:+.5f} {u}"  # noqa: E731
            print(f"gyro bias N {fmt(gb[0], 'deg/h')}, E {fmt(gb[1], 'deg/h')}, D {fmt(gb[2], 'deg/h')}")
            print(f"accel bias N {fmt(ab[0], 'ug')}, E {fmt(ab[1], 'ug')}, D {fmt(ab[2], 'ug')}")
    return 0


# ---------------------------------------------------------------- bench
def cmd_bench(args) -> int:
    from .analysis.bench import run_bench

    run_bench(Path(args.out), quick=args.quick)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gyroservice", description="North finding for strapdown IMUs")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate an IMU: a paper scenario or a pose, still or with --motion")
    s.add_argument("--scenario", type=int, help="paper scenario 1-50 (Tables 1-3)")
    s.add_argument("--lat", type=finite_float, default=45.0, help="latitude, deg")
    s.add_argument("--lon", type=finite_float, default=0.0, help="longitude, deg")
    s.add_argument("--height", type=finite_float, default=0.0, help="height, m")
    s.add_argument("--roll", type=finite_float, default=0.0, help="deg")
    s.add_argument("--pitch", type=finite_float, default=0.0, help="deg")
    s.add_argument("--heading", type=finite_float, default=30.0, help="deg")
    s.add_argument("--sensor", default="fog100", help="sensor profile name or path ('none' = error-free)")
    s.add_argument("--no-bias", action="store_true", help="no bias draw from the profile")
    s.add_argument("--no-noise", action="store_true", help="no white noise")
    s.add_argument("--duration", type=finite_float, default=120.0, help="s (first window for --two-position)")
    s.add_argument("--rate", type=finite_float, help="Hz (default: the profile's)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--format", default="csv", choices=_driver_names(), help="an installed driver (gyroservice drivers)")
    s.add_argument("--output", "-o", help="output file")
    s.add_argument("--serial", help="pyserial URL to write frames to")
    s.add_argument("--can", help="INTERFACE:CHANNEL to send can-imu frames on")
    s.add_argument("--speed", type=finite_float, default=1.0, help="times real time (0 = as fast as possible)")
    s.add_argument("--driver-option", action="append", default=[], metavar="KEY=VALUE",
                   help="an encoder option of --format, as [input.<driver>] takes it (repeatable), "
                        "e.g. gyro_output=delta for KVH 1750 delta-angle frames")
    s.add_argument("--two-position", action="store_true", help="first window, a turn, a second window")
    s.add_argument("--turn-deg", type=finite_float, default=180.0)
    s.add_argument("--turn-s", type=finite_float, default=10.0)
    s.add_argument("--second-s", type=finite_float, help="second window, s (default: same as --duration)")
    s.add_argument("--motion", metavar="NAME",
                   help="base motion about the pose (gyroservice.sim.trajectory.NAMED_MOTIONS; an unknown name lists "
                        "them): moored ship (quay, quay-surge), "
                        "ISO 22090-1 settling table, a parked vehicle with its engine running (parked-engine), people "
                        "boarding, a moored ship with yaw sway (moored-yaw, moored-yaw-2deg), a straight leg under way; "
                        "-random / -sea: narrow-band random seas; the truth printed is the attitude at the last sample")
    s.add_argument("--motion-seed", type=int, help="draw the motion's phases and step signs from this seed (default: the named motion as is)")
    s.add_argument("--gyro-quantum-arcsec", type=finite_float, default=0.0,
                   help="integer-count delta angles of this size, remainder carried (e.g. 0.1; 0: not quantised)")
    s.add_argument("--accel-quantum-ugs", type=finite_float, default=0.0,
                   help="integer-count delta velocities of this size in ug*s, remainder carried (e.g. 125; 0: not quantised)")
    s.add_argument("--gyro-bias-step-dph", metavar="X,Y,Z", help="a gyro bias step (deg/h, body FRD) at --bias-step-at")
    s.add_argument("--accel-bias-step-ug", metavar="X,Y,Z", help="an accelerometer bias step (ug, body FRD) at --bias-step-at")
    s.add_argument("--bias-step-at", type=finite_float, default=60.0, help="s from the first sample the bias steps start (default 60)")
    s.set_defaults(func=cmd_simulate)

    a = sub.add_parser("align", help="align from a recorded file")
    a.add_argument("file")
    a.add_argument("--format", default="csv",
                   help="csv (t,gx,gy,gz,ax,ay,az: s, rad/s, m/s^2, body FRD) | psins (the PSINS toolbox's .imu "
                        "counts; the site defaults to its header's)")
    a.add_argument("--lat", type=finite_float, default=None, help="latitude, deg (required for csv)")
    a.add_argument("--lon", type=finite_float, default=None, help="longitude, deg (default 0, or a psins header's)")
    a.add_argument("--height", type=finite_float, default=None, help="height, m (default 0, or a psins header's)")
    a.add_argument("--method", default="auto",
                   help="an installed alignment method (entry points gyroservice.aligners; "
                        "an unknown name lists them); auto (default): the one that fits the base motion")
    a.add_argument("--duration", type=finite_float, help="use only the first S seconds")
    a.add_argument("--sensor", default=None, help="sensor profile (adds the bias floor to the sigma)")
    a.add_argument("--tf", type=finite_float, default=0.05, help="differential: free-run time T_f, s")
    a.add_argument("--coarse", default="triad", choices=["triad", "direct"], help="differential: coarse formulation")
    a.add_argument("--max-rate-dps", type=finite_float, default=0.1, help="stationarity: rotation limit")
    a.add_argument("--max-vibration-mg", type=finite_float, default=1.0, help="stationarity: vibration limit")
    a.add_argument("--fixed-limits", action="store_true",
                   help="stationarity: judge the window means against --max-rate-dps / --max-vibration-mg only "
                        "(default: 6 sigma of the noise the data or profile shows, capped by them)")
    a.add_argument("--min-turn-deg", type=finite_float, default=20.0, help="two-position: smallest turn accepted")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_align)

    d = sub.add_parser("drivers", help="list the installed IMU drivers: name, kind, options, distribution")
    d.add_argument("--json", action="store_true", help="one JSON array: name, kind, options_schema, distribution")
    d.set_defaults(func=cmd_drivers)

    b = sub.add_parser("bench", help="the paper's comparison over its 50 scenarios; writes docs/bench")
    b.add_argument("--out", default="docs/bench")
    b.add_argument("--quick", action="store_true", help="fewer scenarios and Monte Carlo runs (smoke test)")
    b.set_defaults(func=cmd_bench)

    for mod in ("gyroservice.daemon.commands", "gyroservice.analysis.characterize_cli"):
        try:
            __import__(mod, fromlist=["register"]).register(sub)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit flush
        return code
    except UserError as exc:
        print(f"gyroservice {args.command}: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt as exc:
        return exit_code(exc)
    except BrokenPipeError:
        return _stdout_gone()


def _stdout_gone() -> int:
    """The reader closed the pipe: no traceback, no "Exception ignored" at exit. Python's
    documented way (library/signal, "Note on SIGPIPE"): point stdout at /dev/null so the
    interpreter's last flush has nowhere to fail, and exit quietly."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    finally:
        os.close(devnull)
    return EX_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
