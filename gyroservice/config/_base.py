"""Shared parts of the config models: constants, the strict base model, value checks,
and turning pydantic's errors into one line per dotted key."""

from __future__ import annotations

import difflib
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, TypeAlias

from pydantic import BaseModel, ValidationError

# the bounded numbers live outside this package, so that the aligners' and drivers' option
# models can use them without importing the config (which reads the aligner registry)
from ..ranges import Bounded, Range, SampleRateHz, _num, _short, integer, real  # noqa: F401  (re-exported)
from ..constants import G0_MPS2, OMEGA_IE_RAD_S, RAD_PER_DEG, SQRT_S_PER_SQRT_H
from ..errors import ConfigError
from ..safe_io import MIB, UnsafeFileError, read_capped

#: Beyond this |latitude| the service refuses to gyrocompass (see SiteConfig).
POLAR_LIMIT_DEG = 89.5
# Standard gravity (m/s^2), Earth rate (rad/s) and unit factors: gyroservice.constants.
STANDARD_GRAVITY = G0_MPS2
EARTH_RATE_RAD_S = OMEGA_IE_RAD_S
_DEG = RAD_PER_DEG
_SQRT_HOUR = SQRT_S_PER_SQRT_H

# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
#: Largest config or sensor profile file read (a real one is a few kB).
MAX_CONFIG_BYTES = 1 * MIB
def field_range(model: type[BaseModel], name: str) -> Range | None:
    """The :class:`Range` of ``model.<name>``, or None for a field that is not a number."""
    f = model.model_fields[name]
    for m in list(f.metadata) + [a for arg in typing.get_args(f.annotation) for a in getattr(arg, "__metadata__", ())]:
        if isinstance(m, Range):
            return m
    return None


# --------------------------------------------------------------------------
# error formatting
# --------------------------------------------------------------------------
def _unwrap_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        m = _unwrap_model(arg)
        if m is not None:
            return m
    return None


def _keys_of(model: type[BaseModel]) -> list[str]:
    keys = []
    for name, f in model.model_fields.items():
        if f.exclude:
            continue
        keys.append(f.alias or name)
    table_names = getattr(model, "table_names", None)  # tables validated by name ([input.<driver>])
    return keys + (table_names() if table_names is not None else [])


def _model_at(root: type[BaseModel], loc: tuple[str, ...]) -> type[BaseModel] | None:
    model: type[BaseModel] | None = root
    for part in loc:
        if model is None:
            return None
        fields = {(f.alias or n): f for n, f in model.model_fields.items()}
        fields.update(model.model_fields)
        f = fields.get(part)
        if f is None:  # a table the model validates by name ([input.<driver>])
            table_model = getattr(model, "table_model", None)
            model = table_model(part) if table_model is not None else None
            continue
        model = _unwrap_model(f.annotation)
    return model


def _problems(
    err: ValidationError, root: type[BaseModel], prefix: tuple[str, ...] = ()
) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for e in err.errors(include_url=False):
        # drop pydantic's union-member tags ("str", "list[int]") from the key path
        loc = tuple(str(p) for p in e["loc"] if not _is_union_tag(p))
        typ = e["type"]
        msg = e["msg"]
        inp = e.get("input")
        if typ == "value_error":
            msg = msg.removeprefix("Value error, ")
            # model-level validators name their key as "key: message"
            head, sep, rest = msg.partition(": ")
            if sep and head.isidentifier():
                parent = _model_at(root, loc)
                if parent is not None and head in _keys_of(parent):
                    loc = loc + (head,)
                    msg = rest
        elif typ == "extra_forbidden":
            parent = _model_at(root, loc[:-1])
            hint = ""
            if parent is not None:
                close = difflib.get_close_matches(loc[-1], _keys_of(parent), n=1)
                if close:
                    hint = f"; did you mean {close[0]!r}?"
            msg = f"unknown key{hint}"
        elif typ == "missing":
            msg = "required key is missing"
        else:
            if msg.startswith("Input should be"):
                msg = "must be" + msg[len("Input should be"):]
            if typ == "string_too_long":
                msg = f"must be at most {e['ctx']['max_length']} characters (got {len(inp)} characters)"
            elif typ in ("model_type", "dict_type"):
                msg = f"must be a table (got {type(inp).__name__} {_short(inp)})"
            elif not isinstance(inp, (dict, list)):
                msg = f"{msg} (got {_short(inp)})"
        path = ".".join(prefix + loc) or "(top level)"
        for i, (p0, m0) in enumerate(out):
            if p0 == path:  # one line per key: union alternatives are merged
                out[i] = (p0, f"{m0}; or {msg}")
                break
        else:
            out.append((path, msg))
    return out


def _is_union_tag(part: Any) -> bool:
    return isinstance(part, str) and (part in ("str", "int", "float", "bool") or "[" in part)


def _format(path: Path | str | None, problems: list[tuple[str, str]]) -> str:
    n = len(problems)
    head = f"{path}: {n} problem{'s' if n != 1 else ''}" if path else f"{n} problem{'s' if n != 1 else ''}"
    return "\n".join([head] + [f"{k}: {m}" for k, m in problems])


def _read_toml(path: Path) -> dict[str, Any]:
    """Parse a config or sensor profile: a regular file of at most MAX_CONFIG_BYTES."""
    try:
        raw = read_capped(path, MAX_CONFIG_BYTES)
    except UnsafeFileError as e:
        raise ConfigError(str(e), [("", e.problem)], path) from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text ({e})", [("", "not UTF-8")], path) from None
    except tomllib.TOMLDecodeError as e:
        # tomllib's message ends in "(at line L, column C)"
        raise ConfigError(f"{path}: TOML syntax error: {e}", [("", str(e))], path) from None
    except RecursionError:  # arrays / inline tables nested thousands deep
        raise ConfigError(f"{path}: values nested too deeply", [("", "nested too deeply")], path) from None


# --------------------------------------------------------------------------
# kinds of quantity that appear in more than one table
# --------------------------------------------------------------------------
#: Serial line rate: termios's named rates span B50..B4000000 on Linux; pyserial
#: refuses what the tty driver cannot set, so nothing outside this can work.
Baudrate: TypeAlias = Annotated[int, Bounded(50, 4_000_000, "bit/s")]
