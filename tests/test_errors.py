"""One exception root and one exit-code map (gyroservice.errors)."""

from __future__ import annotations

import errno
import importlib
import os
import pkgutil
import subprocess
import sys

import pytest

import gyroservice
import gyroservice_drivers  # type: ignore[import-not-found]  # the bundled drivers: no py.typed
from gyroservice.errors import (
    EX_BROKEN_PIPE,
    EX_CONFIG,
    EX_FAIL,
    EX_INTERRUPTED,
    EX_OK,
    EX_SOFTWARE,
    EX_TEMPFAIL,
    EX_USAGE,
    AlignmentError,
    AlreadyRunning,
    ConfigError,
    GyroserviceError,
    ProfileError,
    UnsafeStatusPath,
    UserError,
    exit_code,
    refusal_code,
)

#: optional third-party packages a module may need (the analysis extra); nothing else may fail
OPTIONAL = {"matplotlib", "allantools", "tqdm", "nmea2000"}


def _project_exceptions() -> dict[str, type[BaseException]]:
    """Every exception class defined in the package and the bundled drivers."""
    found: dict[str, type[BaseException]] = {}
    for pkg in (gyroservice, gyroservice_drivers):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if info.name.endswith("__main__"):
                continue
            try:
                mod = importlib.import_module(info.name)
            except ModuleNotFoundError as exc:
                assert (exc.name or "").split(".")[0] in OPTIONAL, (info.name, exc)
                continue
            for obj in vars(mod).values():
                if (
                    isinstance(obj, type)
                    and issubclass(obj, BaseException)
                    and obj.__module__ == mod.__name__
                ):
                    found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


def test_every_project_exception_is_a_gyroservice_error() -> None:
    found = _project_exceptions()
    # the ones named in the layout, wherever they live: the walk must have seen them
    for name in (
        "UserError",
        "ProfileError",
        "ConfigError",
        "AlignmentError",
        "NonFiniteError",
        "CsvFormatError",
        "PsinsFormatError",
        "UnsafeFileError",
        "UnknownDriver",
        "DriverLoadError",
        "InputLost",
        "EndOfInput",
        "UnsafeStatusPath",
        "AlreadyRunning",
    ):
        assert any(k.endswith("." + name) for k in found), name
    outside = sorted(k for k, cls in found.items() if not issubclass(cls, GyroserviceError))
    assert outside == []


def test_stdlib_bases_are_kept_for_their_catchers() -> None:
    from gyroservice.drivers import DriverLoadError, UnknownDriver
    from gyroservice.io_csv import CsvFormatError
    from gyroservice.jsonsafe import NonFiniteError
    from gyroservice.safe_io import UnsafeFileError

    assert issubclass(AlignmentError, ValueError) and issubclass(CsvFormatError, ValueError)
    assert issubclass(NonFiniteError, ValueError) and issubclass(UnknownDriver, LookupError)
    assert issubclass(DriverLoadError, ImportError)
    e = UnsafeFileError("/x", "not a regular file", errno.EISDIR)
    assert (
        isinstance(e, OSError)
        and e.errno == errno.EISDIR
        and e.filename == "/x"
        and e.problem == "not a regular file"
    )


def test_config_error_keeps_problems_and_path() -> None:
    e = ConfigError("bad", [("site.latitude_deg", "out of range")], "/etc/g.toml")
    assert (
        str(e) == "bad"
        and e.problems == [("site.latitude_deg", "out of range")]
        and str(e.path) == "/etc/g.toml"
    )
    assert ConfigError("x").problems == [] and ConfigError("x").path is None


@pytest.mark.parametrize(
    ("exc", "code"),
    [
        (UserError("bad flag"), 2),
        (ProfileError("sensor profile 'x': key"), 78),  # a subclass of UserError, mapped before it
        (ConfigError("refused"), 78),
        (UnsafeStatusPath("a regular file"), 78),
        (AlreadyRunning("pid 12"), 75),
        (KeyboardInterrupt(), 130),
        (BrokenPipeError(), 141),
        (AlignmentError("too few samples"), 70),  # reaching the top unhandled is a bug
        (RuntimeError("bug"), 70),
    ],
)
def test_exit_code_map(exc: BaseException, code: int) -> None:
    assert exit_code(exc) == code


def test_exit_codes_are_sysexits_where_systemd_reads_them() -> None:
    assert (EX_OK, EX_SOFTWARE, EX_TEMPFAIL, EX_CONFIG) == (
        os.EX_OK,
        os.EX_SOFTWARE,
        os.EX_TEMPFAIL,
        os.EX_CONFIG,
    )
    assert (EX_FAIL, EX_USAGE, EX_INTERRUPTED, EX_BROKEN_PIPE) == (1, 2, 128 + 2, 128 + 13)


def test_a_config_given_as_an_argument_is_a_usage_error() -> None:
    assert exit_code(ConfigError("x"), config_is_argument=True) == EX_USAGE
    assert exit_code(AlreadyRunning("x"), config_is_argument=True) == EX_TEMPFAIL


def test_refusal_code_is_the_daemons_expected_refusals_only() -> None:
    assert refusal_code(ConfigError("x")) == 78 and refusal_code(UnsafeStatusPath("x")) == 78
    assert refusal_code(AlreadyRunning("x")) == 75
    assert refusal_code(RuntimeError("x")) is None and refusal_code(UserError("x")) is None


@pytest.mark.parametrize("module", ["gyroservice.errors", "gyroservice.quat"])
def test_core_modules_import_nothing_of_the_project(module: str) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            f"import sys, {module}; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('gyroservice'))))",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out == sorted(["gyroservice", module])
