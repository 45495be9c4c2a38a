"""Daemon subcommands: ``run``, ``check-config``, ``replay``, ``status``.

``register(subparsers)`` adds them to the ``gyroservice`` argparse parser; each
sets ``func=`` to a function taking ``args`` and returning an exit code.
Also runnable alone: ``python -m gyroservice.daemon.commands run --config FILE``.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import EX_CONFIG, ConfigError, exit_code
from ..errors import EX_FAIL as EXIT_FAIL
from ..errors import EX_OK as EXIT_OK
from ..errors import EX_USAGE as EXIT_USAGE
from ..jsonsafe import dumps, nonfinite_paths


def _load(path):
    from ..config import load_config

    try:
        return load_config(path), None
    except ConfigError as exc:
        return None, str(exc)


# ---------------------------------------------------------------- run
def cmd_run(args) -> int:
    """Exit codes (docs/daemon.md): 0 stopped by SIGTERM/SIGINT, 70 an unexpected exception,
    75 another daemon holds the status socket, 78 the config was refused (systemd's
    RestartPreventExitStatus=78: restarting cannot help)."""
    from .service import run_service

    cfg, err = _load(args.config)
    if cfg is None:
        print(err, file=sys.stderr)
        return EX_CONFIG
    from .logging_setup import setup_logging

    def apply_logging(c) -> None:  # at start and after a SIGHUP reload; the CLI flags win
        setup_logging(args.log_level or c.logging.level, args.log_format or c.logging.format)

    apply_logging(cfg)
    try:
        return run_service(cfg, config_path=args.config, on_reload=apply_logging)
    except KeyboardInterrupt:  # pragma: no cover - SIGINT is handled by the loop
        return EXIT_OK


# ---------------------------------------------------------------- check-config
def cmd_check_config(args) -> int:
    from ..config import check_config

    try:
        print(check_config(args.file))
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return exit_code(exc, config_is_argument=True)
    return EXIT_OK


# ---------------------------------------------------------------- replay
REPLAY_CHUNK = 1 << 20  # bytes parsed per driver call (the vectorised batch path)
REPLAY_CAN_BATCH = 4096  # frames fed at once when not publishing
REPLAY_STEP_S = 0.05  # data time per pipeline step while publishing: the live poll period


def replay(cfg, log_path: str, *, out: str | None = None, publish: bool = True, chunk: int = REPLAY_CHUNK,
           skipped: dict | None = None, aiding: str | None = None, aiding_skipped: dict | None = None):
    """Run the daemon pipeline over a recorded raw log as fast as it goes.

    Stream drivers read the raw bytes; CAN drivers read candump -L lines. NMEA 2000 is
    published to the configured interface, or with ``out`` only to that candump file
    (no bus; lines carry the configured channel name). The publisher is driven by the
    data clock (``now`` = time of the last sample fed + one sample period, i.e. the
    data time covered so far), so the output has the rates of a live run.
    Returns ``(pipeline, publisher_or_None)``.

    Stream logs are parsed ``chunk`` bytes at a time (one vectorised driver call) and
    each block goes through the pipeline at once. With a publisher the output is what
    steps of ``REPLAY_STEP_S`` of data would give, each followed by a poll at the data
    time (:meth:`Pipeline.process_stepped` replays the state after every step from the
    pipeline's record of its window ends); polls that cannot send are skipped.

    The log must be a regular file (:class:`~gyroservice.safe_io.UnsafeFileError`, an
    OSError, names what it is otherwise). candump lines are read at most
    ``candump.MAX_LINE_BYTES`` at a time: memory stays bounded whatever the file holds.
    Skipped lines are counted in ``skipped`` (if given): ``too_long``, ``malformed``.

    ``aiding``: the aiding log of the same session (``aiding-*.log``, docs/aiding.md): its
    frames and sentences reach ``Pipeline.aid`` through the live path, stamped with their
    logged data time, once the pipeline has processed the sample at that time (a stream
    log's blocks are cut there). The replay's aiding counters are ``pipe.replayed_aiding``;
    the log's skipped lines are counted in ``aiding_skipped``.
    """
    from .pipeline import Pipeline

    pipe = Pipeline(cfg)
    aid = None
    if aiding is not None:
        from ..aiding.inputs import ReplayedAiding, read_aiding_log

        aid = ReplayedAiding(pipe, read_aiding_log(aiding, aiding_skipped), channel=cfg.output.nmea2000.channel)
        pipe.replayed_aiding = aid
    pub = None
    n = cfg.output.nmea2000
    if publish and (n.enabled or out):
        from ..output.publisher import publisher_from_config

        t_ref = [0.0]
        pub = publisher_from_config(cfg, to_file=out or None, wall_clock=lambda: t_ref[0])

    dt = 1.0 / pipe.rate_hz

    def on_step(t_s, view, rate_rad_s):
        # publisher clock = data time at the end of the last sample fed (its time + one
        # sample period): N samples from t0 have been seen at t0 + N / rate_hz
        now = t_s + dt
        if now < pub.idle_until_s():  # nothing can be sent yet (no bus): skip the poll
            return
        t_ref[0] = now
        view.publish_to(pub, rate_rad_s)
        pub.poll(now)

    def after_chunk():
        if pub is not None and pipe.last_t_s is not None:
            on_step(pipe.last_t_s, pipe.view(), pipe.published.rate_rad_s)

    counts = skipped if skipped is not None else {}
    counts.setdefault("too_long", 0)
    counts.setdefault("malformed", 0)
    try:
        if pipe.driver.kind == "can":
            _replay_can(pipe, _candump_messages(log_path, counts), pub is not None, after_chunk, aid)
        else:
            _replay_stream(pipe, log_path, chunk, on_step if pub is not None else None, aid)
        if aid is not None:
            aid.deliver_rest()
    finally:
        if pub is not None:
            pub.close()
    return pipe, pub


def _candump_messages(log_path: str, counts: dict):
    """The frames of a candump -L log, in order; over-long and malformed lines are
    counted in ``counts`` (``too_long``, ``malformed``) and skipped."""
    from ..output.candump import CandumpReader

    reader = CandumpReader(log_path)
    try:
        yield from reader
    finally:
        counts["too_long"] += reader.too_long
        counts["malformed"] += reader.malformed


def _replay_can(pipe, messages, publishing: bool, after_chunk, aid=None) -> None:
    """Feed CAN frames in batches: REPLAY_STEP_S of log time while publishing (the
    publisher clock must advance at the live poll rate), larger ones otherwise. Aiding
    entries go on after the batch that passes their time."""
    batch, t_first = [], None
    for msg in messages:
        if batch and (len(batch) >= REPLAY_CAN_BATCH or
                      (publishing and msg.timestamp - t_first >= REPLAY_STEP_S - 1e-6)):  # candump: us
            pipe.feed_can(batch)
            batch = []
            if aid is not None:
                aid.deliver_due()
            after_chunk()
        if not batch:
            t_first = msg.timestamp
        batch.append(msg)
    if batch:
        pipe.feed_can(batch)
        if aid is not None:
            aid.deliver_due()
        after_chunk()


def _replay_stream(pipe, log_path: str, chunk: int, on_step, aid=None) -> None:
    """Feed a raw byte log ``chunk`` bytes at a time; with ``on_step`` (publishing) in
    steps of REPLAY_STEP_S of data, each followed by ``on_step``. With ``aid`` the
    blocks are cut after the sample each aiding entry arrived at, and the entry is
    handed on there (as live: between two reads)."""
    from ..safe_io import open_regular

    step = max(1, int(round(pipe.rate_hz * REPLAY_STEP_S)))
    with open_regular(log_path) as f:
        while data := f.read(chunk):
            block = pipe.driver.feed(data)
            while len(block):
                k = len(block) if aid is None else aid.split_at(block.t_s)
                if k == 0:  # an entry between the last sample processed and this block
                    aid.deliver_next()
                    continue
                piece, block = (block, block.select(slice(0, 0))) if k == len(block) else (
                    block.select(slice(0, k)), block.select(slice(k, None)))
                if on_step is None:
                    pipe.process(piece)
                else:
                    pipe.process_stepped(piece, step, on_step)
                if aid is not None:
                    aid.deliver_due()


def cmd_replay(args) -> int:
    cfg, err = _load(args.config)
    if cfg is None:
        print(err, file=sys.stderr)
        return EXIT_USAGE
    problem = _replay_log_problem(cfg, args.log)
    if problem:
        print(f"gyroservice replay: error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    from .logging_setup import setup_logging

    setup_logging(args.log_level or "WARNING", "text")
    skipped: dict = {}
    aid_skipped: dict = {}
    try:
        pipe, pub = replay(cfg, args.log, out=args.out, publish=not args.no_publish, skipped=skipped,
                           aiding=args.aiding, aiding_skipped=aid_skipped)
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


def _replay_log_problem(cfg, log_path: str) -> str | None:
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
        return (f"{log_path}: is binary data, not a candump -L text log (driver {cfg.input.driver!r} "
                f"replays candump lines; a raw .bin capture is for a serial driver)")
    return None


# ---------------------------------------------------------------- status
DEFAULT_SOCKET = "/run/gyroservice/status.sock"


def cmd_status(args) -> int:
    from .status import query_status

    path = args.socket
    if path is None and args.config:
        cfg, err = _load(args.config)
        if cfg is None:
            print(err, file=sys.stderr)
            return EXIT_USAGE
        path = cfg.status.socket
    path = path or DEFAULT_SOCKET
    try:
        st = query_status(path)
    except (OSError, ValueError) as exc:
        print(f"gyroservice status: no daemon answering on {path}: {exc}", file=sys.stderr)
        return EXIT_FAIL
    if args.json:
        print(dumps(st, nonfinite="null", indent=2, sort_keys=True))
        return EXIT_OK
    h = st.get("heading_deg")
    s = st.get("heading_sigma_deg")
    lines = [
        f"state:     {st.get('state')} ({st.get('state_reason')}), progress {st.get('progress')} %",
        f"heading:   {'n/a' if h is None else f'{h:.3f} deg'}"
        + ("" if s is None else f"  (1 sigma {s:.3f} deg)"),
        f"input:     {'-' if st.get('input_rate_hz') is None else st.get('input_rate_hz')} Hz, "
        f"{st.get('samples')} samples, "
        f"{'connected' if st.get('connected') else 'NOT connected'}"
        + (f" ({st.get('input_error')})" if st.get("input_error") else ""),
        f"rejects:   {dumps(st.get('rejects', {}), nonfinite='null', sort_keys=True)}",
        f"motion:    {st.get('motion_events')} events; last: {st.get('last_motion_reason') or '-'}",
        f"THS mode:  {st.get('ths_mode')}" + (f" ({st.get('ths_mode_reason')})" if st.get("ths_mode_reason") else ""),
        _aiding_line(st.get("aiding") or {}),
        f"uptime:    {st.get('uptime_s')} s",
    ]
    print("\n".join(lines))
    return EXIT_OK


def _aiding_line(a: dict) -> str:
    if not a.get("enabled"):
        return "aiding:    disabled"
    parts = []
    for name in ("nmea2000", "nmea0183"):
        src = a.get(name)
        if src is not None:
            parts.append(f"{name} {'connected' if src.get('connected') else 'NOT connected'}, "
                         f"{sum(src.get('received', {}).values())} received, {sum(src.get('rejected', {}).values())} rejected")
    age = a.get("age_s")
    return (f"aiding:    {'; '.join(parts)}; last {'-' if age is None else f'{age:.1f} s'} ago"
            + (" (LOST)" if a.get("lost") else ""))


# ---------------------------------------------------------------- wiring
def register(subparsers) -> None:
    r = subparsers.add_parser("run", help="run the north-finding daemon")
    r.add_argument("--config", "-c", required=True, help="config TOML (e.g. /etc/gyroservice/gyroservice.toml)")
    r.add_argument("--log-level", default=None, help="override [logging] level")
    r.add_argument("--log-format", choices=("json", "text"), default=None, help="override [logging] format")
    r.set_defaults(func=cmd_run)

    c = subparsers.add_parser("check-config", help="validate a config file and print a summary")
    c.add_argument("file")
    c.set_defaults(func=cmd_check_config)

    p = subparsers.add_parser("replay", help="run the daemon pipeline over a recorded raw log, as fast as it goes")
    p.add_argument("log", help="raw capture (.bin bytes for serial drivers, candump -L .log for CAN drivers)")
    p.add_argument("--config", "-c", required=True)
    p.add_argument("--out", default=None, help="write NMEA 2000 to this candump -L file only (no bus)")
    p.add_argument("--no-publish", action="store_true", help="do not publish NMEA 2000 at all")
    p.add_argument("--aiding", default=None, metavar="FILE",
                   help="the aiding log of the same session (aiding-*.log from the recorder): replayed at its data times")
    p.add_argument("--log-level", default=None)
    p.set_defaults(func=cmd_replay)

    s = subparsers.add_parser("status", help="query a running daemon over its status socket")
    s.add_argument("--socket", default=None, help=f"status socket (default: from --config, else {DEFAULT_SOCKET})")
    s.add_argument("--config", "-c", default=None)
    s.add_argument("--json", action="store_true", help="print the raw JSON object")
    s.set_defaults(func=cmd_status)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gyroservice")
    sub = ap.add_subparsers(dest="command", required=True)
    register(sub)
    args = ap.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
