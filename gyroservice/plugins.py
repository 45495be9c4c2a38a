"""The one plugin loader: the entry points of a group (drivers, aligners), their load checks,
and what happens when two distributions declare the same name.

Drivers (``gyroservice.drivers``) and aligners (``gyroservice.aligners``) are found only
through their entry-point groups, as python-can finds its interfaces; the built-ins are
declared by gyroservice's own distribution in the same groups.

**A name is the built-in's.** A third-party entry point with a built-in's name (a plugin
declaring ``kvh1750``) is *ignored* under that bare name: the built-in is used, and the
ignored entry point is reported once per process as a warning on the ``gyroservice.plugins``
logger naming its distribution and target, and listed by ``gyroservice drivers``. It is not
refused outright because one stray package must not stop a daemon whose configured driver
is fine; it is never silent, because a vessel's heading must not depend on which package
was installed last. Two *third-party* distributions declaring the same name are a conflict
the bare name cannot settle: loading that name raises the group's load error naming both
distributions.

**The qualified name** ``"distribution:name"`` (``"shadow-imu:kvh1750"``) names one
distribution's entry point whatever else declares the name: it is how a user selects a
shadowed or conflicting plugin on purpose (:func:`find_qualified`; the distribution's
name compared as packaging normalises it, ``Shadow_IMU`` = ``shadow-imu``).

The load checks, the same for every group: the entry point imports; it is a class, a
subclass of the group's base; its ``name`` is the entry point's name; its ``Options`` is a
subclass of the group's options base; it implements every abstract method.
"""

from __future__ import annotations

import importlib.metadata
import logging
import re
import sys
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "BUILTIN_DISTRIBUTION",
    "Ignored",
    "Resolved",
    "distribution_of",
    "find_qualified",
    "group_entry_points",
    "load",
    "qualified_name",
    "resolve",
    "split_qualified",
]

#: the distribution whose entry points are the built-ins
BUILTIN_DISTRIBUTION = "gyroservice"

log = logging.getLogger("gyroservice.plugins")
_reported: set[tuple[str, str, str]] = set()  # (group, name, target) already warned about

#: what :func:`group_entry_points` and :func:`resolve` found, by (group, scanner, sys.path)
_ScanKey = tuple[str, object, tuple[str, ...]]
_scanned: dict[_ScanKey, tuple[importlib.metadata.EntryPoint, ...]] = {}
_resolved: dict[tuple[_ScanKey, bool], Resolved] = {}


def _scan_key(group: str) -> _ScanKey:
    # a changed sys.path (a site directory added) or a replaced scanner (a test's
    # monkeypatch of importlib.metadata.entry_points) is a new scan
    return (group, importlib.metadata.entry_points, tuple(sys.path))


def group_entry_points(group: str) -> tuple[importlib.metadata.EntryPoint, ...]:
    """The entry points of ``group`` (nothing is imported), scanned once per process: a scan
    reads every installed distribution's metadata, and a replay or a ``--help`` would
    otherwise repeat it for every driver name looked up. Scanned again when ``sys.path`` or
    ``importlib.metadata.entry_points`` has changed since."""
    key = _scan_key(group)
    found = _scanned.get(key)
    if found is None:
        found = _scanned[key] = tuple(importlib.metadata.entry_points(group=group))
    return found


def distribution_of(ep: importlib.metadata.EntryPoint) -> str | None:
    """``"name version"`` of the distribution that declares ``ep`` (None: not known, e.g.
    an entry point built in code)."""
    dist = ep.dist
    return None if dist is None else f"{dist.name} {dist.version}"


def _normalised(dist_name: str) -> str:
    """A distribution's name as packaging compares them (PEP 503: case, ``_`` ``.`` ``-``)."""
    return re.sub(r"[-_.]+", "-", dist_name).lower()


def _is_builtin(ep: importlib.metadata.EntryPoint) -> bool:
    dist = ep.dist
    return dist is not None and _normalised(dist.name) == BUILTIN_DISTRIBUTION


def qualified_name(ep: importlib.metadata.EntryPoint) -> str | None:
    """``"distribution:name"`` of ``ep`` (None: no distribution known)."""
    dist = ep.dist
    return None if dist is None else f"{_normalised(dist.name)}:{ep.name}"


def split_qualified(name: str) -> tuple[str, str] | None:
    """``(distribution, entry-point name)`` of a qualified name, None for a bare name."""
    dist, sep, bare = name.partition(":")
    return (_normalised(dist), bare) if sep and dist and bare else None


def find_qualified(group: str, name: str) -> importlib.metadata.EntryPoint | None:
    """The entry point of ``group`` a qualified name ``"distribution:name"`` selects (None:
    no such distribution declares it, or ``name`` is not qualified)."""
    parts = split_qualified(name)
    if parts is None:
        return None
    dist, bare = parts
    for ep in group_entry_points(group):
        if ep.name == bare and ep.dist is not None and _normalised(ep.dist.name) == dist:
            return ep
    return None


@dataclass(frozen=True)
class Ignored:
    """A third-party entry point not used because a built-in has its name."""

    group: str
    name: str
    target: str  # "module:attr"
    distribution: str | None

    #: the qualified name that selects it anyway (``"shadow-imu:kvh1750"``), in a group
    #: that accepts qualified names (drivers); None otherwise
    select_as: str | None = None

    def __str__(self) -> str:
        how = f"; select it as {self.select_as!r}" if self.select_as else ""
        return (
            f"entry point {self.name!r} ({self.target}) of {self.distribution or 'an unknown distribution'} "
            f"in group {self.group!r} is ignored: {self.name!r} is a built-in's name (the built-in is used; "
            f"rename the plugin's entry point{how})"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "target": self.target,
            "distribution": self.distribution,
            "ignored": "a built-in has this name",
            "select_as": self.select_as,
        }


@dataclass
class Resolved:
    """The entry points of one group after the name rule: ``used`` name -> entry point,
    ``ignored`` the third-party ones a built-in's name shadows, ``conflicts`` name -> the
    third-party entry points that declare it more than once."""

    group: str
    used: dict[str, importlib.metadata.EntryPoint] = field(default_factory=dict)
    ignored: list[Ignored] = field(default_factory=list)
    conflicts: dict[str, list[importlib.metadata.EntryPoint]] = field(default_factory=dict)

    def conflict_text(self, name: str) -> str:
        """Why ``name`` cannot be loaded: the distributions that declare it."""
        who = "; ".join(
            f"{distribution_of(ep) or 'an unknown distribution'} ({ep.value})" for ep in self.conflicts[name]
        )
        return (
            f"entry point {name!r} in group {self.group!r} is declared by more than one distribution: {who}; "
            "uninstall one or rename its entry point"
        )


def resolve(group: str, qualified: bool = False) -> Resolved:
    """The entry points of ``group`` (nothing is imported), built-ins first: see the module
    docstring. Each ignored entry point is logged once per process. ``qualified``: the
    group accepts qualified names (the warning says how to select an ignored one). Worked
    out once per scan (:func:`group_entry_points`); the caller must not change the result."""
    key = (_scan_key(group), qualified)
    out = _resolved.get(key)
    if out is None:
        out = _resolved[key] = _resolve(group, qualified)
    for ign in out.ignored:
        # once per process, counted only when it was said (not while silenced)
        if (group, ign.name, ign.target) not in _reported and log.isEnabledFor(logging.WARNING):
            _reported.add((group, ign.name, ign.target))
            log.warning("%s", ign)
    return out


def _resolve(group: str, qualified: bool) -> Resolved:
    out = Resolved(group)
    builtin: dict[str, importlib.metadata.EntryPoint] = {}
    third: dict[str, list[importlib.metadata.EntryPoint]] = {}
    for ep in group_entry_points(group):
        if _is_builtin(ep):
            builtin.setdefault(ep.name, ep)
            continue
        same = third.setdefault(ep.name, [])
        if all(e.value != ep.value for e in same):  # the same target seen twice is one declaration
            same.append(ep)
    out.used.update(builtin)
    for name, eps in sorted(third.items()):
        if name in builtin:
            for ep in eps:
                out.ignored.append(
                    Ignored(
                        group, name, ep.value, distribution_of(ep), qualified_name(ep) if qualified else None
                    )
                )
        elif len(eps) > 1:
            out.conflicts[name] = eps
        else:
            out.used[name] = eps[0]
    return out


def load(
    ep: importlib.metadata.EntryPoint, bases: tuple[type, ...], options_base: type, error: type[Exception]
) -> type:
    """The class ``ep`` names, after the load checks (module docstring); ``error`` (the
    group's load error) naming the entry point, its module and class and what is wrong.
    ``bases``: the classes a plugin may derive from (a driver: stream or CAN)."""
    where = f"entry point {ep.name!r} ({ep.value}) in group {ep.group!r}"
    try:
        cls = ep.load()
    except Exception as e:
        raise error(
            f"{where}: cannot import module {ep.module!r} / class {ep.attr!r}: {type(e).__name__}: {e}"
        ) from e
    what = f"{ep.module}.{ep.attr}"
    if not (isinstance(cls, type) and issubclass(cls, bases)):
        raise error(f"{where}: {what} is not a {' or '.join(b.__name__ for b in bases)} subclass")
    if getattr(cls, "name", None) != ep.name:
        raise error(f"{where}: class {what} declares name {getattr(cls, 'name', None)!r}, not {ep.name!r}")
    options = getattr(cls, "Options", None)
    if not (isinstance(options, type) and issubclass(options, options_base)):
        raise error(f"{where}: {what}.Options is not a {options_base.__name__} subclass")
    abstract = getattr(cls, "__abstractmethods__", None)
    if abstract:
        raise error(f"{where}: {what} does not implement {', '.join(sorted(abstract))}")
    return cls
