"""``gyroservice run``: the north-finding daemon in the foreground (as systemd starts it)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from ._common import EXIT_CONFIG, EXIT_OK, load_config

if TYPE_CHECKING:
    from ..config import Config


def cmd_run(args: argparse.Namespace) -> int:
    """Exit codes (docs/guide/daemon.md): 0 stopped by SIGTERM/SIGINT, 70 an unexpected exception,
    75 another daemon holds the status socket, 78 the config was refused (systemd's
    RestartPreventExitStatus=78: restarting cannot help)."""
    from ..daemon.service import run_service

    cfg, err = load_config(args.config)
    if cfg is None:
        print(err, file=sys.stderr)
        return EXIT_CONFIG
    from ..daemon.logging_setup import setup_logging

    def apply_logging(c: Config) -> None:  # at start and after a SIGHUP reload; the CLI flags win
        setup_logging(args.log_level or c.logging.level, args.log_format or c.logging.format)

    apply_logging(cfg)
    try:
        return run_service(cfg, config_path=args.config, on_reload=apply_logging)
    except KeyboardInterrupt:  # pragma: no cover - SIGINT is handled by the loop
        return EXIT_OK


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``run`` to the ``gyroservice`` parser."""
    r = sub.add_parser("run", help="run the north-finding daemon")
    r.add_argument(
        "--config", "-c", required=True, help="config TOML (e.g. /etc/gyroservice/gyroservice.toml)"
    )
    r.add_argument("--log-level", default=None, help="override [logging] level")
    r.add_argument("--log-format", choices=("json", "text"), default=None, help="override [logging] format")
    r.set_defaults(func=cmd_run)
