"""``gyroservice replay LOG --config FILE``: the daemon pipeline over a recorded raw log,
as fast as it goes (:func:`gyroservice.daemon.commands.replay`), and its result as JSON."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from ._common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, load_config

if TYPE_CHECKING:
    from ..config import Config


def cmd_replay(args: argparse.Namespace) -> int:
    from ..jsonsafe import dumps, nonfinite_paths

    cfg, err = load_config(args.config)
    if cfg is None:
        print(err, file=sys.stderr)
        return EXIT_USAGE
    problem = _replay_log_problem(cfg, args.log)
    if problem:
        print(f"gyroservice replay: error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    from ..daemon.commands import replay
    from ..daemon.logging_setup import setup_logging

    setup_logging(args.log_level or "WARNING", "text")
    skipped: dict[str, int] = {}
    aid_skipped: dict[str, int] = {}
    try:
        pipe, pub = replay(
            cfg,
            args.log,
            out=args.out,
            publish=not args.no_publish,
            skipped=skipped,
            aiding=args.aiding,
            aiding_skipped=aid_skipped,
            state_dir=args.state_dir,
        )
    except OSError as exc:
        print(f"gyroservice replay: error: {exc}", file=sys.stderr)
        return EXIT_FAIL
    result = {
        "state": pipe.state,
        "state_reason": pipe.state_reason,
        "samples": pipe.samples_in,
        "aligned_samples": pipe.aligned_samples,
        "motion_events": pipe.motion_events,
        "last_motion_reason": pipe.last_motion_reason,
        "driver": pipe.driver.stats.as_dict(),
        "rejects": pipe.rejects(),
        "log_lines_skipped": skipped if pipe.driver.kind == "can" else None,
        "solution": pipe.solution.to_json_dict() if pipe.solution is not None else None,
        "nmea2000_frames_sent": None if pub is None else pub.frames_sent,
        "navigation": pipe.navigation_status(),  # the measurement counters per kind, as the status has them
        **pipe.start_info.as_dict(),  # start: cold / restored / under way; first_heading_t_s
    }
    if args.aiding:
        result["aiding"] = pipe.replayed_aiding.status()
        result["aiding"]["pipeline_received"] = dict(sorted(pipe.aid_received.items()))
        result["aiding_log_lines_skipped"] = aid_skipped
    bad = nonfinite_paths(result)
    if bad:  # a bug upstream; the JSON stays strict and the exit says it
        print(f"gyroservice replay: error: not finite, written as null: {', '.join(bad)}", file=sys.stderr)
    print(dumps(result, nonfinite="null", indent=2))
    return EXIT_OK if pipe.solution is not None and not bad else EXIT_FAIL


def _replay_log_problem(cfg: Config, log_path: str) -> str | None:
    """What is wrong with ``log_path`` as a replay input, or None: not a regular file
    (directory, FIFO, device, missing), or binary data given to a CAN driver, which
    reads candump -L text."""
    from ..safe_io import UnsafeFileError, open_regular

    try:
        with open_regular(log_path) as f:
            head = f.read(4096)
    except UnsafeFileError as exc:
        return str(exc)
    except OSError as exc:
        return f"{log_path}: cannot read: {exc.strerror or exc}"
    from ..drivers import load_driver

    if b"\0" in head and getattr(load_driver(cfg.input.driver), "kind", None) == "can":
        return (
            f"{log_path}: is binary data, not a candump -L text log (driver {cfg.input.driver!r} "
            f"replays candump lines; a raw .bin capture is for a serial driver)"
        )
    return None


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``replay`` to the ``gyroservice`` parser."""
    p = sub.add_parser("replay", help="run the daemon pipeline over a recorded raw log, as fast as it goes")
    p.add_argument("log", help="raw capture (.bin bytes for serial drivers, candump -L .log for CAN drivers)")
    p.add_argument("--config", "-c", required=True)
    p.add_argument("--out", default=None, help="write NMEA 2000 to this candump -L file only (no bus)")
    p.add_argument("--no-publish", action="store_true", help="do not publish NMEA 2000 at all")
    p.add_argument(
        "--aiding",
        default=None,
        metavar="FILE",
        help="the aiding log of the same session (aiding-*.log from the recorder): "
        "replayed at its data times",
    )
    p.add_argument(
        "--state-dir",
        default=None,
        metavar="DIR",
        help="the hot start's state directory, read at the start and written as `run` does "
        "(on the data clock; docs/guide/start.md)",
    )
    p.add_argument("--log-level", default=None)
    p.set_defaults(func=cmd_replay)
