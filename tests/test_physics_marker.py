"""The `physics` marker (tests/conftest.py) marks only pure numerics: no marked test, nor any
fixture it uses or function of its module it calls, reaches for what installation can break
(CLI, console script, subprocess, daemon, pty, drivers, entry points), so the wheel job may
deselect them (scripts/test-wheel.sh)."""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable
from pathlib import Path
from types import ModuleType, SimpleNamespace

import pytest

from tests.conftest import PHYSICS_EXCEPT, PHYSICS_MODULES, is_physics

TESTS = Path(__file__).resolve().parent
#: what a physics test may not name: the installed surface the wheel job is for
INSTALLED_SURFACE = re.compile(
    r"\bsubprocess\b|\bcli\b|\bmain\(|\bGyroService\b|\bDaemonThread\b|\bDaemonProc\b|\bPtyLink\b|\bFogFeeder\b"
    r"|\bDaemonCycle\b|\bentry_points\b|\bgyroservice_drivers\b|\bmake_driver\b|\bemit\(|\bconsole_script"
    r"|\bmethods\(\)|\bavailable_drivers\b|\bimportlib\.metadata\b"
)


def _physics_tests() -> list[tuple[str, str, Callable[..., object], ModuleType]]:
    """(module file, test name, function, module) of every test the marker marks."""
    out: list[tuple[str, str, Callable[..., object], ModuleType]] = []
    for name in sorted(PHYSICS_MODULES):
        mod = importlib.import_module(f"tests.{name[:-3]}")
        for attr, fn in vars(mod).items():
            if (
                attr.startswith("test_")
                and inspect.isfunction(fn)
                and f"{name}::{attr}" not in PHYSICS_EXCEPT
            ):
                out.append((name, attr, fn, mod))
    return out


def _sources(fn: Callable[..., object], mod: ModuleType) -> list[str]:
    """Sources of ``fn``, of the fixtures (of ``mod`` and tests/conftest.py) it asks for, and of
    the functions of ``mod`` it calls, transitively."""
    import tests.conftest as shared

    out: list[str] = []
    todo: list[Callable[..., object]] = [fn]
    seen: set[object] = set()
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        src = inspect.getsource(f)
        out.append(src)
        names = set(inspect.signature(f).parameters) | set(re.findall(r"\b(\w+)\(", src))
        for name in names:
            obj = getattr(mod, name, None) or getattr(shared, name, None)
            get = getattr(obj, "_get_wrapped_function", None)  # a fixture
            if callable(get):
                todo.append(get())
            elif inspect.isfunction(obj) and obj.__module__ == mod.__name__:
                todo.append(obj)
    return out


def _surface_used(src: str) -> str | None:
    """The first name of the installed surface in the code of ``src`` (not in comments or
    docstrings), or None."""
    code = "\n".join(line.split("#", 1)[0] for line in src.splitlines())
    code = re.sub(r'"""(.|\n)*?"""', "", code)
    m = INSTALLED_SURFACE.search(code)
    return m.group(0) if m else None


def test_every_physics_module_exists_and_every_exception_names_a_test() -> None:
    for name in PHYSICS_MODULES:
        assert (TESTS / name).is_file(), f"PHYSICS_MODULES names {name}, which is not in tests/"
    for entry in PHYSICS_EXCEPT:
        name, _, test = entry.partition("::")
        assert name in PHYSICS_MODULES, f"{entry}: its module is not a physics module"
        assert f"def {test}(" in (TESTS / name).read_text(), f"{entry}: no such test"


def test_no_physics_test_reaches_for_the_installed_surface() -> None:
    found: list[str] = []
    for name, attr, fn, mod in _physics_tests():
        for src in _sources(fn, mod):
            used = _surface_used(src)
            if used:
                found.append(f"{name}::{attr} uses {used!r}")
    assert not found, (
        "marked physics but touches the installed surface (add to PHYSICS_EXCEPT):\n" + "\n".join(found)
    )


def test_the_surface_check_sees_a_cli_call() -> None:
    """The check above can fail: a test calling the CLI is seen, its docstring is not."""

    def test_fake() -> int:
        """Not the cli in a docstring."""
        from gyroservice.cli import main

        return main(["--help"])

    def test_quiet() -> float:
        """subprocess, cli, main() named in a docstring only."""
        return 1.0  # subprocess in a comment

    assert _surface_used(inspect.getsource(test_fake)) == "cli"
    assert _surface_used(inspect.getsource(test_quiet)) is None


def test_the_hook_marks_the_listed_modules_but_the_exceptions(request: pytest.FixtureRequest) -> None:
    physics_module = sorted(PHYSICS_MODULES)[0]
    excepted_module, _, excepted = sorted(PHYSICS_EXCEPT)[0].partition("::")

    def item(module: str, name: str) -> SimpleNamespace:
        return SimpleNamespace(path=TESTS / module, originalname=name, name=name)

    assert is_physics(item(physics_module, "test_anything"))
    assert not is_physics(item(excepted_module, excepted))
    assert not is_physics(item("test_packaging.py", "test_anything"))
    # and what this session collected carries the marker exactly where is_physics says
    for i in request.session.items:
        assert bool(i.get_closest_marker("physics")) == is_physics(i), i.nodeid
