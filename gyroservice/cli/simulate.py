"""``gyroservice simulate``: IMU data of a paper scenario or a pose, still, two-position or
with a base motion, written as CSV or as a driver's wire format (file, serial, CAN)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from ..errors import UserError
from ._common import driver_names, finite_float, load_profile

if TYPE_CHECKING:
    import numpy as np

    from ..samples import ImuBlock
    from ..sim.imu import ImuErrors, Pose


def _simulate_blocks(args: argparse.Namespace) -> tuple[Pose, ImuErrors, float, Iterable[ImuBlock]]:
    """The pose, the errors, the rate (Hz) and the blocks the simulate flags ask for."""
    import numpy as np

    from ..earth import Site
    from ..sim.imu import ImuErrors, Pose, simulate_static
    from ..sim.scenarios import paper_scenario

    profile = load_profile(args.sensor)
    if args.scenario is not None:
        try:
            sc = paper_scenario(args.scenario)
        except KeyError as exc:
            raise UserError(str(exc.args[0])) from None
        pose = sc.pose
        noise = ImuErrors.from_profile(profile, biases=False) if profile is not None else ImuErrors()
        errors = (
            sc.with_noise(noise.gyro_arw_rad_sqrt_s, noise.accel_vrw_mps_sqrt_s)
            if not args.no_noise
            else sc.errors
        )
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
        from ..sim.trajectory import Trajectory, named_motion, simulate_trajectory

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
        from ..sim.two_position import simulate_two_position

        blocks = simulate_two_position(
            pose,
            errors,
            rate,
            args.duration,
            args.turn_deg,
            args.turn_s,
            args.second_s if args.second_s else args.duration,
            seed=args.seed,
        )
    else:
        blocks = simulate_static(pose, errors, rate, args.duration, seed=args.seed)
    return pose, errors, rate, blocks


#: simulate: the longest run (a day) and the rates a unit outputs (as the profiles' rate_hz)
MAX_SIM_DURATION_S = 86_400.0
SIM_RATE_HZ = (1.0, 10_000.0)


def _vector3(text: str, flag: str) -> np.ndarray:
    """``"x,y,z"`` (or one value for all three axes) -> a finite 3-vector."""
    import numpy as np

    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise UserError(f"{flag} {text!r}: expected X,Y,Z (body FRD) or one number") from None
    if v.size == 1:
        v = np.repeat(v, 3)
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise UserError(f"{flag} {text!r}: expected 3 finite numbers X,Y,Z (body FRD) or one")
    return v


def _real_unit_errors(args: argparse.Namespace, errors: ImuErrors) -> ImuErrors:
    """``errors`` plus what the simulate flags of a real unit ask: integer-count
    quantisation with carried remainder and bias steps."""
    import numpy as np

    from ..constants import MPS2_PER_UG, RAD_PER_ARCSEC, RAD_S_PER_DPH

    gq, aq = args.gyro_quantum_arcsec, args.accel_quantum_ugs
    for flag, q in (("--gyro-quantum-arcsec", gq), ("--accel-quantum-ugs", aq)):
        if not (np.isfinite(q) and q >= 0):
            raise UserError(f"{flag} {q}: must be a finite count size >= 0 (0: not quantised)")
    steps = {}
    if args.gyro_bias_step_dph is not None:
        steps["gyro_bias_step_rad_s"] = (
            _vector3(args.gyro_bias_step_dph, "--gyro-bias-step-dph") * RAD_S_PER_DPH
        )
        steps["gyro_bias_step_t_s"] = args.bias_step_at
    if args.accel_bias_step_ug is not None:
        steps["accel_bias_step_mps2"] = (
            _vector3(args.accel_bias_step_ug, "--accel-bias-step-ug") * MPS2_PER_UG
        )
        steps["accel_bias_step_t_s"] = args.bias_step_at
    if steps and not (np.isfinite(args.bias_step_at) and args.bias_step_at >= 0):
        raise UserError(f"--bias-step-at {args.bias_step_at}: must be a time >= 0 s from the first sample")
    if not (gq or aq or steps):
        return errors
    return errors.with_real_unit(
        gyro_quantum_rad=gq * RAD_PER_ARCSEC, accel_quantum_mps=aq * MPS2_PER_UG, **steps
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    """Simulate, and write the samples (CSV) or the wire frames of ``--format``."""
    from .. import jsonsafe

    if not 0 < args.duration <= MAX_SIM_DURATION_S:
        raise UserError(f"--duration {args.duration}: must be > 0 and at most {MAX_SIM_DURATION_S:g} s")
    if args.rate is not None and not SIM_RATE_HZ[0] <= args.rate <= SIM_RATE_HZ[1]:
        raise UserError(f"--rate {args.rate}: must be between {SIM_RATE_HZ[0]:g} and {SIM_RATE_HZ[1]:g} Hz")
    if not -90 <= args.lat <= 90:
        raise UserError(f"--lat {args.lat}: must be between -90 and 90 deg")
    pose, _errors, rate, blocks = _simulate_blocks(args)
    args.rate_used = rate
    fmt = args.format
    if fmt == "csv":
        if args.serial or args.can:
            wire = "|".join(n for n in driver_names() if n != "csv")
            raise UserError(f"--serial/--can need a wire format: --format {wire}")
        from ..io_csv import write_csv

        out = args.output or "-"
        if out == "-":
            raise UserError("csv needs --output FILE")
        n = write_csv(out, blocks)
        print(jsonsafe.dumps({"output": out, "samples": n, "rate_hz": rate, "truth": _truth(pose, args)}))
        return 0
    from ..sim.stream import emit

    if not (args.serial or args.can or args.output):
        raise UserError(
            f"--format {fmt} needs an output: --output FILE, --serial URL or --can INTERFACE:CHANNEL"
        )
    try:
        stats = emit(
            blocks,
            fmt,
            rate,
            serial_url=args.serial,
            can_spec=args.can,
            out_path=args.output,
            speed=args.speed,
            options=_driver_options(fmt, args.driver_option),
        )
    except NotImplementedError as exc:  # a decode-only driver (psins)
        raise UserError(str(exc)) from None
    print(
        jsonsafe.dumps(
            {
                "format": fmt,
                "rate_hz": rate,
                "sent": dict(stats) if stats else None,
                "truth": _truth(pose, args),
            }
        ),
        file=sys.stderr,
    )
    return 0


def _driver_options(fmt: str, pairs: list[str]) -> dict[str, Any]:
    """``--driver-option KEY=VALUE`` pairs, checked by the driver's options model (the
    keys and values its ``[input.<driver>]`` section takes)."""
    from pydantic import ValidationError

    from ..drivers import load_driver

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


def _truth(pose: Pose, args: argparse.Namespace) -> dict[str, Any]:
    """The attitude an aligner should report: for a two-position run, the final position's."""
    import numpy as np

    if getattr(args, "trajectory", None) is not None:  # a swaying run: the attitude at the last sample
        from ..attitude import euler_from_dcm_bn

        n = int(round(args.duration * (args.rate_used)))
        roll, pitch, yaw = np.degrees(euler_from_dcm_bn(args.trajectory.C_bn(n / args.rate_used)))
        return {
            "latitude_deg": pose.site.latitude_deg,
            "roll_deg": float(roll),
            "pitch_deg": float(pitch),
            "heading_deg": float(yaw % 360),
            "final_position": False,
            "motion": args.motion,
            "at_last_sample": True,
        }
    if args.two_position:
        from ..sim.two_position import final_pose

        pose = final_pose(pose, args.turn_deg)
    roll, pitch, yaw = np.degrees([pose.roll_rad, pose.pitch_rad, pose.yaw_rad])
    return {
        "latitude_deg": pose.site.latitude_deg,
        "roll_deg": float(roll),
        "pitch_deg": float(pitch),
        "heading_deg": float(yaw % 360),
        "final_position": bool(args.two_position),
    }


def _driver_name(text: str) -> str:
    """An argparse type: an installed driver's name. The entry points are looked up only
    when ``simulate`` runs, not each time the parser is built (``--help``, ``replay``)."""
    names = driver_names()
    if text not in names:
        raise argparse.ArgumentTypeError(
            f"invalid choice: {text!r} (choose from {', '.join(repr(n) for n in names)})"
        )
    return text


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``simulate`` to the ``gyroservice`` parser."""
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
    s.add_argument(
        "--format",
        default="csv",
        type=_driver_name,
        metavar="DRIVER",
        help="an installed driver (gyroservice drivers); default csv",
    )
    s.add_argument("--output", "-o", help="output file")
    s.add_argument("--serial", help="pyserial URL to write frames to")
    s.add_argument("--can", help="INTERFACE:CHANNEL to send can-imu frames on")
    s.add_argument(
        "--speed", type=finite_float, default=1.0, help="times real time (0 = as fast as possible)"
    )
    s.add_argument(
        "--driver-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an encoder option of --format, as [input.<driver>] takes it (repeatable), "
        "e.g. gyro_output=delta for KVH 1750 delta-angle frames",
    )
    s.add_argument("--two-position", action="store_true", help="first window, a turn, a second window")
    s.add_argument("--turn-deg", type=finite_float, default=180.0)
    s.add_argument("--turn-s", type=finite_float, default=10.0)
    s.add_argument("--second-s", type=finite_float, help="second window, s (default: same as --duration)")
    s.add_argument(
        "--motion",
        metavar="NAME",
        help="base motion about the pose (gyroservice.sim.trajectory.NAMED_MOTIONS; an unknown name lists "
        "them): moored ship (quay, quay-surge), "
        "ISO 22090-1 settling table, a parked vehicle with its engine running (parked-engine), people "
        "boarding, a moored ship with yaw sway (moored-yaw, moored-yaw-2deg), a straight leg under way; "
        "-random / -sea: narrow-band random seas; the truth printed is the attitude at the last sample",
    )
    s.add_argument(
        "--motion-seed",
        type=int,
        help="draw the motion's phases and step signs from this seed (default: the named motion as is)",
    )
    s.add_argument(
        "--gyro-quantum-arcsec",
        type=finite_float,
        default=0.0,
        help="integer-count delta angles of this size, remainder carried (e.g. 0.1; 0: not quantised)",
    )
    s.add_argument(
        "--accel-quantum-ugs",
        type=finite_float,
        default=0.0,
        help="integer-count delta velocities of this size in ug*s, remainder carried (e.g. 125; "
        "0: not quantised)",
    )
    s.add_argument(
        "--gyro-bias-step-dph", metavar="X,Y,Z", help="a gyro bias step (deg/h, body FRD) at --bias-step-at"
    )
    s.add_argument(
        "--accel-bias-step-ug",
        metavar="X,Y,Z",
        help="an accelerometer bias step (ug, body FRD) at --bias-step-at",
    )
    s.add_argument(
        "--bias-step-at",
        type=finite_float,
        default=60.0,
        help="s from the first sample the bias steps start (default 60)",
    )
    s.set_defaults(func=cmd_simulate)
