"""``gyroservice mounting-estimate RAW --config FILE``: the roll and pitch mounting offsets
from a recording where the ship is level (or at its mean attitude over the window): the
IMU's mean tilt over the window, with its 1-sigma, and the ``[mounting]`` lines to paste
(docs/guide/mounting.md)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from ._common import EXIT_CONFIG, EXIT_FAIL, EXIT_OK, load_config

if TYPE_CHECKING:
    import numpy as np

    from ..config import Config


def _specific_force(
    cfg: Config, rate_hz: float, raw: str, start_s: float, duration_s: float | None
) -> np.ndarray:
    """The valid samples' specific force (m/s^2, IMU FRD) of ``raw`` from ``start_s`` s after
    its first sample, for ``duration_s`` s (None: to the end), through the config's driver."""
    import numpy as np

    from ..drivers import make_driver

    driver: Any = make_driver(cfg.input.driver, rate_hz, cfg.input.driver_options)

    def blocks() -> Iterator[Any]:
        if driver.kind == "can":
            from ..output.candump import CandumpReader

            batch: list[Any] = []
            for msg in CandumpReader(raw):
                batch.append(msg)
                if len(batch) >= 4096:
                    yield driver.feed_can(batch)
                    batch = []
            if batch:
                yield driver.feed_can(batch)
        else:
            from ..safe_io import open_regular

            with open_regular(raw) as f:
                while data := f.read(1 << 16):
                    yield driver.feed(data)

    pieces: list[np.ndarray] = []
    t0: float | None = None
    for block in blocks():
        t, f, ok = block.t_s, block.accel_mps2, block.valid
        if not len(t):
            continue
        if t0 is None:
            t0 = float(t[0])
        rel = t - t0
        keep = ok & (rel >= start_s)
        if duration_s is not None:
            keep &= rel < start_s + duration_s
        pieces.append(f[keep])
    return np.concatenate(pieces) if pieces else np.zeros((0, 3))


def cmd_mounting_estimate(args: argparse.Namespace) -> int:
    cfg, err = load_config(args.config)
    if cfg is None:
        print(err, file=sys.stderr)
        return EXIT_CONFIG
    from ..engine.mounting import estimate_tilt

    if cfg.input.rate_hz is None:  # neither [input] nor the sensor profile gives it
        print("gyroservice mounting-estimate: error: input.rate_hz: needed for the window", file=sys.stderr)
        return EXIT_CONFIG
    rate_hz = float(cfg.input.rate_hz)
    try:
        f = _specific_force(cfg, rate_hz, args.raw, args.start, args.duration)
        est = estimate_tilt(f, rate_hz)
    except (OSError, ValueError) as exc:  # an OSError names the file already
        what = exc if isinstance(exc, OSError) else f"{args.raw}: {exc}"
        print(f"gyroservice mounting-estimate: error: {what}", file=sys.stderr)
        return EXIT_FAIL
    roll, pitch = math.degrees(est.roll_rad), math.degrees(est.pitch_rad)
    sr, sp = math.degrees(est.roll_sigma_rad), math.degrees(est.pitch_sigma_rad)
    mo = cfg.mounting
    print(f"IMU tilt over {est.pieces} s of data: roll {roll:+.3f} deg (1 sigma {sr:.3f}), ", end="")
    print(f"pitch {pitch:+.3f} deg (1 sigma {sp:.3f})")
    print("on a level ship these are the roll and pitch offsets; paste into the config:")
    print()
    print("[mounting]")
    print(f"roll_deg = {roll:.3f}")
    print(f"pitch_deg = {pitch:.3f}")
    print(f"heading_deg = {mo.heading_deg:g}  # measured, not estimated (docs/guide/mounting.md)")
    x, y, z = mo.lever_arm_m
    print(f"lever_arm_m = [{x:g}, {y:g}, {z:g}]")
    return EXIT_OK


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``mounting-estimate`` to the ``gyroservice`` parser."""
    p = sub.add_parser(
        "mounting-estimate",
        help="roll and pitch mounting offsets from a recording of a level ship ([mounting] lines to paste)",
    )
    p.add_argument("raw", help="raw capture (.bin bytes for serial drivers, candump -L .log for CAN drivers)")
    p.add_argument("--config", "-c", required=True)
    p.add_argument("--start", type=float, default=0.0, help="s after the first sample to start the window at")
    p.add_argument("--duration", type=float, default=None, help="s of window (default: to the end)")
    p.set_defaults(func=cmd_mounting_estimate)
