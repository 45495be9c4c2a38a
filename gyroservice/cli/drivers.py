"""``gyroservice drivers``: the installed IMU drivers, their kind, options and the
distribution each name comes from."""

from __future__ import annotations

import argparse
import sys

from .. import jsonsafe


def cmd_drivers(args) -> int:
    """The installed drivers (the ``gyroservice.drivers`` entry points). A broken entry point
    is listed with its error and makes the exit status 1."""
    from ..drivers import DriverInfo, installed_drivers

    found = installed_drivers()
    broken = [str(d) for d in found if not isinstance(d, DriverInfo)]
    good = [d for d in found if isinstance(d, DriverInfo)]
    if args.json:
        print(jsonsafe.dumps([d.as_dict() for d in good] + [{"error": e} for e in broken], indent=2))
    else:
        w_name = max((len(d.name) for d in good), default=4)
        w_dist = max((len(d.distribution or "?") for d in good), default=1)
        for d in good:
            keys = ", ".join(d.options_schema.get("properties", {})) or "-"
            print(f"{d.name:{w_name}s}  {d.kind:6s}  {d.distribution or '?':{w_dist}s}  options: {keys}")
        for e in broken:
            print(f"broken: {e}", file=sys.stderr)
    return 1 if broken else 0



def register(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    """Add ``drivers`` to the ``gyroservice`` parser."""
    d = sub.add_parser("drivers", help="list the installed IMU drivers: name, kind, options, distribution")
    d.add_argument("--json", action="store_true", help="one JSON array: name, kind, options_schema, distribution")
    d.set_defaults(func=cmd_drivers)
