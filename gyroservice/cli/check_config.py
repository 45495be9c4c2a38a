"""``gyroservice check-config FILE``: validate a config file and print its summary."""

from __future__ import annotations

import argparse
import sys

from ..errors import ConfigError, exit_code
from ._common import EXIT_OK


def cmd_check_config(args: argparse.Namespace) -> int:
    from ..config import check_config

    try:
        print(check_config(args.file))
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return exit_code(exc, config_is_argument=True)
    return EXIT_OK


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``check-config`` to the ``gyroservice`` parser."""
    c = sub.add_parser("check-config", help="validate a config file and print a summary")
    c.add_argument("file")
    c.set_defaults(func=cmd_check_config)
