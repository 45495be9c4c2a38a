"""``gyroservice drivers``: the installed IMU drivers, their kind, options and the
distribution each name comes from."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ._common import quiet_plugin_warnings


def cmd_drivers(args: argparse.Namespace) -> int:
    """The installed drivers (the ``gyroservice.drivers`` entry points). A broken entry point
    is listed with its error and makes the exit status 1; a third-party entry point that a
    built-in's name shadows is listed as ignored, with its distribution (exit status 0: the
    built-in is used, :mod:`gyroservice.plugins`)."""
    from .. import jsonsafe
    from ..drivers import DriverInfo, ignored_drivers, installed_drivers

    with quiet_plugin_warnings():  # the listing names the ignored entry points itself
        found = installed_drivers()
        ignored = ignored_drivers()
    broken = [str(d) for d in found if not isinstance(d, DriverInfo)]
    good = [d for d in found if isinstance(d, DriverInfo)]
    if args.json:
        rows: list[dict[str, Any]] = [d.as_dict() for d in good]
        rows += [i.as_dict() for i in ignored] + [{"error": e} for e in broken]
        print(jsonsafe.dumps(rows, indent=2))
    else:
        w_name = max((len(d.name) for d in good), default=4)
        w_dist = max((len(d.distribution or "?") for d in good), default=1)
        for d in good:
            keys = ", ".join(d.options_schema.get("properties", {})) or "-"
            print(f"{d.name:{w_name}s}  {d.kind:6s}  {d.distribution or '?':{w_dist}s}  options: {keys}")
        for i in ignored:
            print(f"ignored: {i}", file=sys.stderr)
        for e in broken:
            print(f"broken: {e}", file=sys.stderr)
    return 1 if broken else 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``drivers`` to the ``gyroservice`` parser."""
    d = sub.add_parser("drivers", help="list the installed IMU drivers: name, kind, options, distribution")
    d.add_argument(
        "--json", action="store_true", help="one JSON array: name, kind, options_schema, distribution"
    )
    d.set_defaults(func=cmd_drivers)
