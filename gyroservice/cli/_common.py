"""What several commands share: argparse types, the sensor-profile and config loaders,
the installed driver names and the exit codes of the command line."""

from __future__ import annotations

import argparse
import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from ..errors import EX_CONFIG as EXIT_CONFIG
from ..errors import EX_FAIL as EXIT_FAIL
from ..errors import EX_OK as EXIT_OK
from ..errors import EX_USAGE as EXIT_USAGE
from ..errors import ConfigError, ProfileError

if TYPE_CHECKING:
    from ..config import Config
    from ..sensor_profile import SensorProfile

__all__ = ["EXIT_CONFIG", "EXIT_FAIL", "EXIT_OK", "EXIT_USAGE", "driver_names", "finite_float", "load_config", "load_profile",
           "quiet_plugin_warnings"]


def finite_float(text: str) -> float:
    """An argparse type: a float that is a number (NaN and +-inf are refused, exit 2)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def load_profile(name: str | None) -> SensorProfile | None:
    """The sensor profile ``name`` (a built-in name or a path; None or ``"none"``: no
    profile); :class:`~gyroservice.errors.ProfileError` naming the keys that are wrong."""
    if name is None or name == "none":
        return None
    from ..config import load_sensor_profile

    try:
        return load_sensor_profile(name)
    except ConfigError as exc:
        # the keys and what is wrong with each, on one line
        what = "; ".join(f"{k}: {m}" if k else m for k, m in exc.problems) or str(exc).splitlines()[0]
        raise ProfileError(f"sensor profile {name!r}: {what}") from None
    except (OSError, ValueError) as exc:
        raise ProfileError(f"sensor profile {name!r}: {str(exc).splitlines()[0]}") from None


def load_config(path: str) -> tuple[Config | None, str | None]:
    """``(config, None)``, or ``(None, the refusal's text)`` when the config is refused."""
    from ..config import load_config as _load_config

    try:
        return _load_config(path), None
    except ConfigError as exc:
        return None, str(exc)


@contextmanager
def quiet_plugin_warnings() -> Iterator[None]:
    """No "entry point ... is ignored" warnings from :mod:`gyroservice.plugins` inside: for
    the parser's choices (the command that uses the group warns) and for ``gyroservice
    drivers``, which lists the ignored entry points itself."""
    log = logging.getLogger("gyroservice.plugins")
    was, log.disabled = log.disabled, True
    try:
        yield
    finally:
        log.disabled = was


def driver_names() -> list[str]:
    """The installed drivers' names, sorted (the ``gyroservice.drivers`` entry points)."""
    from ..drivers import available_drivers

    with quiet_plugin_warnings():
        return sorted(available_drivers())
