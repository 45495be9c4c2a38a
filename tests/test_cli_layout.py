"""The command line's layout: one module per command, each adding its subparser, and the
package imported by nothing but ``python -m gyroservice`` (the console script names it)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import gyroservice
from gyroservice.cli import main as cli_main
from gyroservice.cli.main import COMMANDS, build_parser

PACKAGE = Path(gyroservice.__file__).resolve().parent


def _imports_of(path: Path) -> set[str]:
    """The absolute module names ``path`` imports (relative imports resolved)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    pkg = parts[:-1]  # the package a relative import starts from (for __init__.py: its own)
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def test_nothing_in_the_package_imports_the_cli():
    importers = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "cli" or rel == Path("__main__.py"):
            continue
        if any(m == "gyroservice.cli" or m.startswith("gyroservice.cli.") for m in _imports_of(path)):
            importers.append(str(rel))
    assert importers == []


def test_the_import_scanner_sees_an_import_of_the_cli():
    """The scan above can fail: __main__.py imports the cli, relatively."""
    assert "gyroservice.cli.main" in _imports_of(PACKAGE / "__main__.py")


def test_one_module_per_command():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    names = list(sub.choices)
    assert names == [
        "simulate",
        "align",
        "drivers",
        "bench",
        "run",
        "check-config",
        "replay",
        "status",
        "characterize",
        "mounting-estimate",
        "install-systemd",
    ]
    for module, name in zip(COMMANDS, names, strict=True):
        assert module.__name__ == "gyroservice.cli." + name.replace("-", "_")
        assert sub.choices[name].get_default("func").__module__ == module.__name__
    assert cli_main.__module__ == "gyroservice.cli.main"


def test_every_subpackage_is_in_the_wheel_list():
    """pyproject.toml lists the packages by name: a new one (as cli/ was) left out of the list
    is missing from the wheel, and the console script with it."""
    import tomllib

    pyproject = PACKAGE.parent / "pyproject.toml"
    if not pyproject.exists():
        pytest.skip("the wheel job runs the tests without the checkout's pyproject.toml")
    listed = set(tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(PACKAGE.parent).parts) for p in PACKAGE.rglob("__init__.py")}
    assert "gyroservice.cli" in found
    assert found - listed == set()
