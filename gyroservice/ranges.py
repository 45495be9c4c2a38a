"""Bounded numbers: every number in a config or an options model has a physical range
and a unit. ``Annotated[float, Bounded(0.01, 60, "s")]`` (or ``real(0.01, 60, "s")``) is
the whole validator; the range shows in errors, in the JSON schema (``gyroservice drivers
--json``) and in the docs table of ranges (docs/guide/configuration.md, checked against it).

Public for option models of aligners and driver plugins; imports nothing of the
service (the config package, which reads the aligner registry, imports this)."""

from __future__ import annotations

import typing
from typing import Annotated, Any, TypeAlias

from pydantic_core import core_schema


class Range:
    """The closed range ``lo..hi`` (in ``unit``) of a config number; the validator of the
    annotated types :func:`real` and :func:`integer` build, and their metadata (the docs
    table of ranges is checked against it)."""

    def __init__(self, lo: float, hi: float, unit: str = "") -> None:
        self.lo, self.hi, self.unit = lo, hi, unit

    def text(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        return f"{_num(self.lo)}..{_num(self.hi)}{u}"

    def __call__(self, v: float) -> float:
        if not (self.lo <= v <= self.hi):
            u = f" {self.unit}" if self.unit else ""
            raise ValueError(f"{_num(v)}{u} is outside {self.text()}")
        return v

    def __repr__(self) -> str:
        return f"Range({self.text()})"

    def __get_pydantic_json_schema__(self, core_schema: Any, handler: Any) -> dict[str, Any]:
        """The range (and unit) in the JSON schema (``gyroservice drivers --json``)."""
        schema = dict(handler(core_schema))
        schema.update(minimum=self.lo, maximum=self.hi)
        if self.unit:
            schema["unit"] = self.unit
        return schema


class Bounded(Range):
    """A :class:`Range` that is the whole validator by itself: ``Annotated[float,
    Bounded(0.01, 60, "s")]`` is a strict (an int is accepted, a bool or a string is not),
    finite, range-checked float (``Annotated[int, ...]``: a strict int). :func:`real` and
    :func:`integer` build exactly this; models that type checkers read (the aligners' and
    plugins' options) write it out, since a call is not a type to mypy."""

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> Any:
        inner = (core_schema.int_schema(strict=True) if source is int
                 else core_schema.float_schema(strict=True, allow_inf_nan=False))
        return core_schema.no_info_after_validator_function(self, inner)


def real(lo: float, hi: float, unit: str) -> Any:
    """A float config value in ``lo..hi`` ``unit`` (an integer in the TOML is accepted,
    a bool or a string is not)."""
    return typing.Annotated[float, Bounded(lo, hi, unit)]


def integer(lo: int, hi: int, unit: str = "") -> Any:
    """An integer config value in ``lo..hi`` (a float or bool in the TOML is refused)."""
    return typing.Annotated[int, Bounded(lo, hi, unit)]


def _num(v: Any) -> str:
    """A number as short as it is exact enough for an error message: 120, 1e+300, 0.05."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return _short(v)
    if isinstance(v, int):
        return str(v) if abs(v) < 10**24 else f"{v:.6g}"  # any TOML integer in full
    return f"{v:.10g}"


def _short(v: Any, limit: int = 60) -> str:
    """repr(v), cut to ``limit`` characters (a 1 MB string must not fill the error)."""
    r = repr(v)
    return r if len(r) <= limit else f"{r[:limit]}... ({len(r)} characters)"


#: IMU output rate: 1 Hz (slow logging units) to 10 kHz (above any strapdown IMU's
#: output rate; the KVH 1750 tops out at 5 kHz). The daemon's buffers scale with it.
SampleRateHz: TypeAlias = Annotated[float, Bounded(1, 10_000, "Hz")]
