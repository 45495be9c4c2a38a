"""The project's exceptions under one root, and the exit code each one means.

Every exception the project raises derives from :class:`GyroserviceError` (with the stdlib
base its callers catch kept beside it, e.g. ``AlignmentError(GyroserviceError, ValueError)``),
so ``except GyroserviceError`` tells the project's refusals from a bug. This module holds the
root, the errors that decide an exit code and the ones raised in one part of the package and
caught in another; an error private to one parser (``CsvFormatError``, ``PsinsFormatError``,
``UnsafeFileError``, ``NonFiniteError``, ``UnknownDriver``, ``InputLost`` ...) stays beside
its raiser, under the same root. Core floor: no I/O, imports nothing of the project.

:func:`exit_code` is the one map from an exception to a process exit status (sysexits.h where
systemd reads it: ``RestartPreventExitStatus=78``).
"""

from __future__ import annotations

from pathlib import Path

#: stopped as asked (SIGTERM / SIGINT), or a command that did what it was asked
EX_OK = 0
#: a command's negative answer (replay found no solution, no daemon answers, a driver broken)
EX_FAIL = 1
#: the user's input is wrong (argparse's code, kept for every input refusal of the CLI)
EX_USAGE = 2
#: an unexpected exception, a bug (os.EX_SOFTWARE): systemd restarts the daemon
EX_SOFTWARE = 70
#: another daemon holds the status socket (os.EX_TEMPFAIL): systemd retries later
EX_TEMPFAIL = 75
#: the configuration (or a sensor profile, or the status socket path) was refused
#: (os.EX_CONFIG): restarting cannot help
EX_CONFIG = 78
#: interrupted by the user (128 + SIGINT, what a shell reports)
EX_INTERRUPTED = 130
#: the reader of stdout went away (``gyroservice align F | head -1``): 128 + SIGPIPE, what a
#: shell reports for a process SIGPIPE ended, as coreutils under the same pipe give
EX_BROKEN_PIPE = 141


class GyroserviceError(Exception):
    """The root of every exception the project raises on purpose."""


class UserError(GyroserviceError):
    """A problem with the user's input: printed as one line, exit 2."""


class ProfileError(UserError):
    """A sensor profile refused (unreadable, a key out of range): exit 78, the key named."""


class ConfigError(GyroserviceError):
    """A configuration (or sensor profile) file is missing, unparsable or invalid: exit 78
    from the daemon, 2 from a command that takes the file as its argument (check-config,
    replay, status).

    ``str(err)`` is the full human-readable report. ``problems`` is the list of
    ``(dotted_path, message)`` pairs; ``path`` the file concerned (may be None).
    """

    def __init__(
        self, message: str, problems: list[tuple[str, str]] | None = None, path: Path | str | None = None
    ) -> None:
        super().__init__(message)
        self.problems = list(problems or [])
        self.path = Path(path) if path is not None else None


class AlignmentError(GyroserviceError, ValueError):
    """The data cannot give an alignment (too few samples, moving, degenerate)."""


class UnsafeStatusPath(GyroserviceError):
    """``[status] socket`` names something that is not a socket (a regular file, a
    directory, a symlink ...): the daemon refuses to touch it (exit 78, EX_CONFIG)."""


class AlreadyRunning(GyroserviceError):
    """Another daemon holds the lock of this status socket path (exit 75, EX_TEMPFAIL)."""


#: (type, exit code), the first match wins: a subclass before its base
_EXIT_CODES: tuple[tuple[type[BaseException], int], ...] = (
    (ProfileError, EX_CONFIG),
    (UserError, EX_USAGE),
    (ConfigError, EX_CONFIG),
    (UnsafeStatusPath, EX_CONFIG),
    (AlreadyRunning, EX_TEMPFAIL),
    (KeyboardInterrupt, EX_INTERRUPTED),
    (BrokenPipeError, EX_BROKEN_PIPE),
)


def exit_code(exc: BaseException, *, config_is_argument: bool = False) -> int:
    """The process exit status that ``exc`` ends a command or the daemon with.

    ``config_is_argument``: the command takes the config file as its argument (check-config,
    replay, status), so a refused config is a usage error (2), not the daemon's 78. Anything
    not in the map is a bug: 70 (EX_SOFTWARE)."""
    if config_is_argument and isinstance(exc, ConfigError):
        return EX_USAGE
    for kind, code in _EXIT_CODES:
        if isinstance(exc, kind):
            return code
    return EX_SOFTWARE


def refusal_code(exc: BaseException) -> int | None:
    """The daemon's exit code for an expected start-up refusal (78 a config or an unsafe
    status path, 75 another daemon running), None for anything else (a bug: 70)."""
    code = exit_code(exc)
    return code if code in (EX_CONFIG, EX_TEMPFAIL) else None
