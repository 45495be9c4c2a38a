"""Strict JSON for every writer of the program: no ``NaN``, ``Infinity`` or ``-Infinity``
(they are not JSON, and a reader that accepts them hands a NaN heading on).

Two ways, chosen by the caller on purpose:

- ``nonfinite="error"`` (the default): a non-finite number is an error that names where
  it is (:class:`NonFiniteError`, a ValueError): for results that must be finite (an
  alignment's JSON, a characterisation).
- ``nonfinite="null"``: it is written as ``null`` (not available), and the caller gets the
  places it nulled (:func:`nonfinite_paths`) to say so: for diagnostics (the status
  socket, structured log records, bench tables) that must go out whatever they hold.
"""

from __future__ import annotations

import json
import math
from typing import Any, Literal

import numpy as np

from .errors import GyroserviceError


class NonFiniteError(GyroserviceError, ValueError):
    """A value that must be written as JSON is NaN or infinite; the message names where."""


def _is_nonfinite(v: Any) -> bool:
    return isinstance(v, (float, np.floating)) and not math.isfinite(float(v))


def nonfinite_paths(obj: Any, prefix: str = "", limit: int = 20) -> list[str]:
    """Where ``obj`` (dicts, lists, tuples, numpy arrays and scalars) holds NaN or +-inf:
    dotted keys with ``[i]`` for list items (``solution.heading_deg``, ``adev[3]``), at most
    ``limit`` of them."""
    out: list[str] = []

    def walk(o: Any, p: str) -> None:
        if len(out) >= limit:
            return
        if isinstance(o, dict):
            for k, v in o.items():
                walk(v, f"{p}.{k}" if p else str(k))
        elif isinstance(o, (list, tuple)):
            for i, v in enumerate(o):
                walk(v, f"{p}[{i}]")
        elif isinstance(o, np.ndarray):
            if o.dtype.kind in "fc" and not np.all(np.isfinite(o)):
                walk(o.tolist(), p)
        elif _is_nonfinite(o):
            out.append(p or "(value)")

    walk(obj, prefix)
    return out


def finite_or_null(obj: Any) -> Any:
    """A copy of ``obj`` (dicts, lists, tuples, numpy arrays and scalars made plain Python)
    with every NaN or +-inf replaced by None."""
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_null(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_or_null(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: Any, *, nonfinite: Literal["error", "null"] = "error", **kwargs: Any) -> str:
    """``json.dumps(obj, allow_nan=False, **kwargs)``; a non-finite number is an error naming
    its place (``nonfinite="error"``) or written as null (``nonfinite="null"``)."""
    if nonfinite == "null":
        obj = finite_or_null(obj)
    elif nonfinite != "error":
        raise ValueError(f"nonfinite={nonfinite!r}: 'error' or 'null'")
    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError as exc:
        where = nonfinite_paths(obj)
        if not where:  # a ValueError of another kind (a circular reference)
            raise
        raise NonFiniteError(f"not finite, cannot be written as JSON: {', '.join(where)}") from exc


_warned: set[tuple[str, str]] = set()


def null_nonfinite_fields(obj: Any, logger: Any, what: str = "") -> list[str]:
    """Set every float attribute of ``obj`` (a mutable dataclass) that is NaN or +-inf to
    None ("not available") and say so: the first time per class and field on ``logger`` at
    WARNING, then at DEBUG (a navigator gone bad must not flood the journal). Returns the
    fields nulled. The last guard before a value is published or written to the status."""
    bad = [k for k, v in vars(obj).items() if _is_nonfinite(v)]
    for k in bad:
        setattr(obj, k, None)
        key = (type(obj).__name__, k)
        level = 10 if key in _warned else 30  # DEBUG, WARNING
        _warned.add(key)
        logger.log(
            level,
            "%s%s was not finite: withheld (published as not available)",
            what,
            k,
            extra={"event": "nonfinite", "field": k},
        )
    return bad
