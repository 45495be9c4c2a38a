"""The `physics` marker (tests/conftest.py) marks only pure numerics: no marked test, nor any
fixture it uses, reaches for what installation can break (CLI, console script, subprocess,
daemon, pty, drivers, entry points), so the wheel job may deselect them (scripts/test-wheel.sh)."""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from tests.conftest import PHYSICS_EXCEPT, PHYSICS_MODULES

TESTS = Path(__file__).resolve().parent
#: what a physics test may not name: the installed surface the wheel job is for
INSTALLED_SURFACE = re.compile(
    r"\bsubprocess\b|\bcli\b|\bmain\(|\bGyroService\b|\bDaemonThread\b|\bDaemonProc\b|\bPtyLink\b|\bFogFeeder\b"
    r"|\bDaemonCycle\b|\bentry_points\b|\bgyroservice_drivers\b|\bmake_driver\b|\bemit\(|\bconsole_script"
    r"|\bmethods\(\)|\bavailable_drivers\b|\bimportlib\.metadata\b")


def _physics_tests() -> list[tuple[str, str, Callable[..., object], ModuleType]]:
    """(module file, test name, function, module) of every test the marker marks."""
    out = []
    for name in sorted(PHYSICS_MODULES):
        mod = importlib.import_module(f"tests.{name[:-3]}")
        for attr, fn in vars(mod).items():
            if attr.startswith("test_") and inspect.isfunction(fn) and f"{name}::{attr}" not in PHYSICS_EXCEPT:
                out.append((name, attr, fn, mod))
    return out


def _fixture_sources(fn: Callable[..., object], mod: ModuleType) -> list[str]:
    """Sources of the fixtures of ``mod`` and of tests/conftest.py that ``fn`` asks for, and of
    the fixtures those ask for."""
    import tests.conftest as shared

    out, todo, seen = [], list(inspect.signature(fn).parameters), set()
    while todo:
        arg = todo.pop()
        if arg in seen:
            continue
        seen.add(arg)
        fix = getattr(mod, arg, None) or getattr(shared, arg, None)
        get = getattr(fix, "_get_wrapped_function", None)
        if callable(get):
            f = get()
            out.append(inspect.getsource(f))
            todo.extend(inspect.signature(f).parameters)
    return out


def test_every_physics_module_exists_and_every_exception_names_a_test():
    for name in PHYSICS_MODULES:
        assert (TESTS / name).is_file(), f"PHYSICS_MODULES names {name}, which is not in tests/"
    for entry in PHYSICS_EXCEPT:
        name, _, test = entry.partition("::")
        assert name in PHYSICS_MODULES, f"{entry}: its module is not a physics module"
        assert f"def {test}(" in (TESTS / name).read_text(), f"{entry}: no such test"


def test_no_physics_test_reaches_for_the_installed_surface():
    found = []
    for name, attr, fn, mod in _physics_tests():
        for src in [inspect.getsource(fn), *_fixture_sources(fn, mod)]:
            code = "\n".join(line.split("#", 1)[0] for line in src.splitlines())  # not comments
            code = re.sub(r'"""(.|\n)*?"""', "", code)  # not docstrings
            m = INSTALLED_SURFACE.search(code)
            if m:
                found.append(f"{name}::{attr} uses {m.group(0)!r}")
    assert not found, "marked physics but touches the installed surface (add to PHYSICS_EXCEPT):\n" + "\n".join(found)


def test_the_surface_check_sees_a_cli_call_and_the_marker_is_applied(request):
    """The check above can fail: a test calling the CLI is seen; and the hook marks what it says."""

    def test_fake():
        from gyroservice.cli import main

        return main(["--help"])

    assert INSTALLED_SURFACE.search(inspect.getsource(test_fake))
    items = request.session.items
    physics = [i for i in items if i.get_closest_marker("physics")]
    for i in physics:
        assert i.path.name in PHYSICS_MODULES
    for i in items:
        if i.path.name in PHYSICS_MODULES and f"{i.path.name}::{i.originalname}" not in PHYSICS_EXCEPT:
            assert i.get_closest_marker("physics"), i.nodeid
