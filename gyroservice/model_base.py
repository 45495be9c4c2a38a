"""What every options model shares, below the config floor: the strict pydantic base and
the path fields resolved against the config file's folder.

The config sections (:mod:`gyroservice.config`), the sensor profile
(:mod:`gyroservice.sensor_profile`) and the drivers' option models
(:mod:`gyroservice.drivers`) all build on it, so none of the lower floors imports
``config/`` for it. The validation context (``base_dir``, ``check_files``) is set by
:func:`gyroservice.config.load_config`.
"""

from __future__ import annotations

from pathlib import Path
from typing import overload

from pydantic import BaseModel, ConfigDict, ValidationInfo

#: Longest string value in a config: PATH_MAX on Linux; names and notes are far shorter.
MAX_STRING_CHARS = 4096


class StrictModel(BaseModel):
    """The base of every options model: unknown keys refused, NaN and inf refused in every
    float field, no string longer than a path."""

    # NaN and inf are refused in every float field; no string longer than a path
    model_config = ConfigDict(extra="forbid", populate_by_name=True, allow_inf_nan=False,
                              str_max_length=MAX_STRING_CHARS)


def base_dir(info: ValidationInfo) -> Path | None:
    ctx = info.context or {}
    base = ctx.get("base_dir")
    return Path(base) if base is not None else None


def check_files(info: ValidationInfo) -> bool:
    """True when validating a config file (load_config), not a model built in code:
    then the files a config names are opened and checked."""
    return bool(info.context and info.context.get("check_files"))


@overload
def resolve_path(value: str, info: ValidationInfo) -> str: ...


@overload
def resolve_path(value: None, info: ValidationInfo) -> None: ...


def resolve_path(value: str | None, info: ValidationInfo) -> str | None:
    """Relative filesystem path -> absolute, relative to the config file's directory."""
    if value is None:
        return None
    p = Path(value).expanduser()
    base = base_dir(info)
    if not p.is_absolute() and base is not None:
        p = base / p
    return str(p)


def is_url(value: str) -> bool:
    return "://" in value


def resolve_url(value: str | None, info: ValidationInfo) -> str | None:
    """A pyserial URL (socket://, loop://) as written; a path resolved against the config
    file's folder (a device like /dev/ttyUSB0 is absolute already)."""
    if value is None or is_url(value):
        return value
    return resolve_path(value, info)
