"""The ``gyroservice`` argparse tree, built from the command modules, and :func:`main`.

Errors in the user's input are one line on stderr and exit code 2 (a sensor profile
refused: 78), never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import EX_BROKEN_PIPE, UserError, exit_code
from . import (
    align,
    bench,
    characterize,
    check_config,
    drivers,
    install_systemd,
    mounting_estimate,
    replay,
    run,
    simulate,
    status,
)

#: the commands in the order ``gyroservice --help`` lists them
COMMANDS = (
    simulate,
    align,
    drivers,
    bench,
    run,
    check_config,
    replay,
    status,
    characterize,
    mounting_estimate,
    install_systemd,
)


def version() -> str:
    """The installed distribution's version (its metadata), else the package's own."""
    import importlib.metadata

    try:
        return importlib.metadata.version("gyroservice")
    except importlib.metadata.PackageNotFoundError:  # imported from a tree that was never installed
        return __version__


class _VersionAction(argparse.Action):
    """``--version``, as argparse's own, with the metadata read only when it is asked for
    (not at every command's start-up)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS, **kw: object) -> None:
        super().__init__(
            option_strings, dest, nargs=0, default=argparse.SUPPRESS, help="show the version and exit"
        )

    def __call__(self, parser: argparse.ArgumentParser, *args: object, **kw: object) -> None:
        print(f"gyroservice {version()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The ``gyroservice`` parser: one subcommand per module of :data:`COMMANDS`."""
    p = argparse.ArgumentParser(prog="gyroservice", description="North finding for strapdown IMUs")
    p.add_argument("--version", action=_VersionAction)
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command ``argv`` names (default: ``sys.argv[1:]``); its exit status."""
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
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    finally:
        os.close(devnull)
    return EX_BROKEN_PIPE
