"""``gyroservice check-config FILE``: validate a config file and print its summary."""

from __future__ import annotations

import argparse
import sys

from ..errors import ConfigError, exit_code
from ._common import EXIT_OK


def cmd_check_config(args: argparse.Namespace) -> int:
    """The config loaded, then every check ``run`` makes before it starts (the one
    function both call, :func:`~gyroservice.daemon.preflight.check_startup`), then the
    summary; a refusal exits 2 with its keys named (``run`` exits 78 for the same)."""
    from ..config import config_summary, load_config
    from ..daemon.preflight import check_startup

    try:
        cfg = load_config(args.file)
        check_startup(cfg)
        print(config_summary(cfg))
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return exit_code(exc, config_is_argument=True)
    return EXIT_OK


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``check-config`` to the ``gyroservice`` parser."""
    c = sub.add_parser("check-config", help="validate a config file and print a summary")
    c.add_argument("file")
    c.set_defaults(func=cmd_check_config)
