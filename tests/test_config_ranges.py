"""Every number in the config models has a finite range, and docs/guide/config-ranges.md lists
exactly those ranges (the page is generated from the models, whole: docs and code cannot differ,
and the page has no other writer).

Regenerate the page after changing a range:  python -m tests.test_config_ranges --write
"""

from __future__ import annotations

import math
import re
import sys
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel, TypeAdapter, ValidationError

from gyroservice.config import Config, SensorProfile
from gyroservice.config._base import _num, _unwrap_model, field_range
from gyroservice.drivers import available_drivers, load_driver

DOC = Path(__file__).resolve().parent.parent / "docs" / "guide" / "config-ranges.md"
HEADER = (
    "# Configuration ranges\n\n"
    "Generated from the config models by `python -m tests.test_config_ranges --write`; do not edit by hand\n"
    "(the test fails when the models and this page differ).\n"
    "What the keys mean: [configuration.md](configuration.md).\n\n"
)
#: numeric fields that are checked some other way (with the reason in the model)
EXACT = {"output.nmea2000.bitrate"}  # exactly 250000


def _is_number(annotation) -> bool:
    """int or float, possibly Annotated or Optional (a list of ints is not a number)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _is_number(typing.get_args(annotation)[0])
    if origin is typing.Union:
        return any(_is_number(a) for a in typing.get_args(annotation) if a is not type(None))
    return annotation in (int, float)


def numeric_fields(model: type[BaseModel], prefix: str = ""):
    """``(dotted key, field name, model)`` of every number in ``model`` and its tables."""
    for name, f in model.model_fields.items():
        if f.exclude:
            continue
        key = prefix + (f.alias or name)
        sub = _unwrap_model(f.annotation)
        if sub is not None:
            yield from numeric_fields(sub, key + ".")
        elif _is_number(f.annotation):
            yield key, name, model


def driver_fields():
    """The numbers of every built-in driver's ``[input.<name>]`` table, found through the
    registry (a third-party driver installed next to gyroservice documents its own)."""
    for ep in sorted(available_drivers().values(), key=lambda ep: ep.name):
        if ep.dist is not None and ep.dist.name == "gyroservice":
            yield from numeric_fields(load_driver(ep.name).Options, f"input.{ep.name}.")


ALL = list(numeric_fields(Config)) + list(driver_fields()) + list(numeric_fields(SensorProfile, "(profile) "))


def table() -> str:
    rows = ["| key | range | default |", "|---|---|---|"]
    for key, name, model in ALL:
        if key in EXACT:
            continue
        rng = field_range(model, name)
        d = model.model_fields[name].default
        default = "-" if d is None or repr(d) == "PydanticUndefined" else _num(d)
        rows.append(f"| `{key}` | {rng.text()} | {default} |")
    return "\n".join(rows)


def test_every_number_has_a_finite_range():
    assert len(ALL) >= 45  # the walk found the tables
    missing = [k for k, n, m in ALL if k not in EXACT and field_range(m, n) is None]
    assert not missing, f"numbers without a range: {missing}"
    for key, name, model in ALL:
        rng = field_range(model, name)
        if rng is not None:
            assert math.isfinite(rng.lo) and math.isfinite(rng.hi) and rng.lo <= rng.hi, key


def test_defaults_lie_inside_their_ranges():
    for key, name, model in ALL:
        rng, d = field_range(model, name), model.model_fields[name].default
        if rng is not None and isinstance(d, (int, float)):
            assert rng.lo <= d <= rng.hi, key


CHECKED = [a for a in ALL if a[0] not in EXACT]


@pytest.mark.parametrize("key,name,model", CHECKED, ids=[a[0] for a in CHECKED])
def test_the_field_refuses_just_outside_its_range_and_nan(key, name, model):
    """Through the field's own type: the ends pass, just outside either end is refused with
    the range named, and so are NaN and inf."""
    rng = field_range(model, name)
    f = model.model_fields[name]
    # pydantic keeps a plain field's Annotated metadata apart from its annotation
    adapter = TypeAdapter(typing.Annotated[(f.annotation, *f.metadata)] if f.metadata else f.annotation)
    is_int = "int" in repr(f.annotation)
    step = 1 if is_int else max(abs(rng.hi), abs(rng.lo), 1.0) * 1e-6
    for v in (rng.lo, rng.hi):
        assert adapter.validate_python(int(v) if is_int else float(v)) == v
    for v in (rng.lo - step, rng.hi + step):
        with pytest.raises(ValidationError, match=re.escape(f"is outside {rng.text()}")):
            adapter.validate_python(int(v) if is_int else v)
    for v in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValidationError):
            adapter.validate_python(v)


@pytest.mark.checkout(reason="reads docs/guide/config-ranges.md of the source tree")
def test_docs_list_the_ranges_of_the_code():
    assert DOC.read_text() == HEADER + table() + "\n", (
        "docs/guide/config-ranges.md differs from the models: run python -m tests.test_config_ranges --write"
    )


if __name__ == "__main__" and "--write" in sys.argv:
    DOC.write_text(HEADER + table() + "\n")
    print(f"wrote {len(ALL)} ranges to {DOC}")
