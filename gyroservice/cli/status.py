"""``gyroservice status``: query a running daemon over its status socket."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ._common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, load_config

DEFAULT_SOCKET = "/run/gyroservice/status.sock"


def cmd_status(args: argparse.Namespace) -> int:
    from ..daemon.status import query_status
    from ..jsonsafe import dumps

    path = args.socket
    if path is None and args.config:
        cfg, err = load_config(args.config)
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
        f"start:     {st.get('start') or '-'}"
        + (
            ""
            if st.get("first_heading_t_s") is None
            else f", first heading after {st['first_heading_t_s']} s"
        ),
        f"THS mode:  {st.get('ths_mode')}"
        + (f" ({st.get('ths_mode_reason')})" if st.get("ths_mode_reason") else ""),
        _aiding_line(st.get("aiding") or {}),
        f"uptime:    {st.get('uptime_s')} s",
    ]
    print("\n".join(lines))
    return EXIT_OK


def _aiding_line(a: dict[str, Any]) -> str:
    if not a.get("enabled"):
        return "aiding:    disabled"
    parts = []
    for name in ("nmea2000", "nmea0183"):
        src = a.get(name)
        if src is not None:
            parts.append(
                f"{name} {'connected' if src.get('connected') else 'NOT connected'}, "
                f"{sum(src.get('received', {}).values())} received, {sum(src.get('rejected', {}).values())} "
                "rejected"
            )
    age = a.get("age_s")
    return f"aiding:    {'; '.join(parts)}; last {'-' if age is None else f'{age:.1f} s'} ago" + (
        " (LOST)" if a.get("lost") else ""
    )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``status`` to the ``gyroservice`` parser."""
    s = sub.add_parser("status", help="query a running daemon over its status socket")
    s.add_argument(
        "--socket", default=None, help=f"status socket (default: from --config, else {DEFAULT_SOCKET})"
    )
    s.add_argument("--config", "-c", default=None)
    s.add_argument("--json", action="store_true", help="print the raw JSON object")
    s.set_defaults(func=cmd_status)
