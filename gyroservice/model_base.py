"""What every options model shares, below the config floor: the strict pydantic base and
the path fields resolved against the config file's folder.

The config sections (:mod:`gyroservice.config`), the sensor profile
(:mod:`gyroservice.sensor_profile`) and the drivers' option models
(:mod:`gyroservice.drivers`) all build on it, so none of the lower floors imports
``config/`` for it. The validation context (``base_dir``, ``check_files``) is set by
:func:`gyroservice.config.load_config`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, overload

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator

#: Longest string value in a config: PATH_MAX on Linux; names and notes are far shorter.
MAX_STRING_CHARS = 4096


#: What a path may not hold: NUL (the kernel cuts the path there, or Python refuses it) and
#: the other C0 controls and DEL (a newline in a log path splits the log's own lines).
_CONTROL_CHARS = re.compile(r"[\x00-\x1f\x7f]")


class StrictModel(BaseModel):
    """The base of every options model: unknown keys refused, NaN and inf refused in every
    float field, no string longer than a path, a bool only from ``true`` / ``false``."""

    # NaN and inf are refused in every float field; no string longer than a path
    model_config = ConfigDict(
        extra="forbid", populate_by_name=True, allow_inf_nan=False, str_max_length=MAX_STRING_CHARS
    )

    @field_validator("*", mode="before")
    @classmethod
    def _strict_bool(cls, value: Any, info: ValidationInfo) -> Any:
        # pydantic's lax bool takes "yes", "off", 0 and 1: a typo or a number where a switch
        # belongs would turn a feature on or off unseen
        if info.field_name is not None and not isinstance(value, bool):
            field = cls.model_fields.get(info.field_name)
            if field is not None and (
                field.annotation is bool or (value is not None and field.annotation == bool | None)
            ):
                raise ValueError(f"must be a valid boolean, true or false (got {value!r})")
        return value


def refuse_control_chars(value: str) -> str:
    """``value`` unchanged, or ValueError when it holds NUL or another control character
    (U+0000..U+001F, U+007F): no path a config names may hold one."""
    bad = _CONTROL_CHARS.search(value)
    if bad is not None:
        raise ValueError(
            f"must not contain control characters (found {bad.group()!r} at position {bad.start()} "
            f"in {value!r})"
        )
    return value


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
    p = Path(refuse_control_chars(value)).expanduser()
    base = base_dir(info)
    if not p.is_absolute() and base is not None:
        p = base / p
    return str(p)


def is_url(value: str) -> bool:
    return "://" in value


def resolve_url(value: str | None, info: ValidationInfo) -> str | None:
    """A pyserial URL (socket://, loop://) as written; a path resolved against the config
    file's folder (a device like /dev/ttyUSB0 is absolute already)."""
    if value is None:
        return None
    if is_url(refuse_control_chars(value)):
        return value
    return resolve_path(value, info)
