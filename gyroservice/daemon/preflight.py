"""The start-up checks: everything ``run`` refuses a loaded config for before it starts,
in one function that ``gyroservice check-config`` calls too, so the two never disagree.

:func:`check_startup` raises one :class:`~gyroservice.errors.ConfigError` listing every
problem by its key (``status.socket: ...``): the input driver and the engine built from
the config (:func:`~gyroservice.daemon.refusals.make_pipeline`), the status socket path
(not a socket, a parent that cannot be made, a socket another program listens on), the
NMEA 2000 candump log and its rotated files (only files gyroservice created, unless
``append = true``), the recorder's directory (no recording-named file it did not create,
unless ``append = true``). What the config file itself holds (ranges, types, paths that
are not regular files, control characters) is refused earlier by
:func:`gyroservice.config.load_config`, which both commands call first.

Not checked here, because they are not the config's fault: another gyroservice holding the
status socket (``run`` exits 75), a device that is unplugged now (``run`` reconnects with
backoff).
"""

from __future__ import annotations

import errno
from collections.abc import Callable
from typing import Any

from ..config._base import _format
from ..engine.pipeline import Pipeline
from ..errors import ConfigError, UnsafeStatusPath
from ..output.candump import check_rotation_set
from ..output.nmea0183_net import parse_url
from ..safe_io import NOT_CREATED_HERE, UnsafeFileError, created_here
from .recorder import foreign_recordings
from .refusals import make_pipeline
from .status import check_status_socket

#: ``status_path`` left out: the config's ``[status] socket``
CONFIG_SOCKET = "config"


def check_startup(
    cfg: Any, *, status_path: str | None = CONFIG_SOCKET, pipeline: Pipeline | None = None
) -> None:
    """Raise ConfigError naming every key of ``cfg`` that ``run`` would refuse at start.
    ``status_path``: the socket the daemon will serve (None: none); ``pipeline``: the one
    already built from ``cfg`` (the daemon's), else it is built here and dropped."""
    if pipeline is None:
        make_pipeline(cfg)  # raises its own ConfigError naming [input.<driver>]
    path = cfg.status.socket if status_path == CONFIG_SOCKET else status_path
    checks: list[tuple[str, Callable[[], None]]] = []
    if path:
        checks.append(("status.socket", lambda: check_status_socket(path)))
    n2k = cfg.output.nmea2000
    if n2k.enabled and n2k.log and not n2k.append:
        checks.append(("output.nmea2000.log", lambda: check_rotation_set(n2k.log, n2k.log_max_files)))
    o183 = cfg.output.nmea0183
    if o183.enabled and o183.url:
        checks.append(("output.nmea0183.url", lambda: _check_file_output(o183.url)))
    rec = cfg.recorder
    if rec.enabled and not rec.append:
        checks.append(("recorder.directory", lambda: _check_recordings(rec.directory)))
    problems: list[tuple[str, str]] = []
    for key, check in checks:
        try:
            check()
        except (UnsafeStatusPath, OSError) as exc:  # UnsafeFileError is an OSError
            problems.append((key, str(exc).removeprefix(f"{key}: ")))
    if problems:
        source = getattr(cfg, "_source", None)
        raise ConfigError(_format(source, problems), problems, source)


def _check_file_output(url: str) -> None:
    """A ``file:`` output never appends to a file gyroservice did not create."""
    parsed = parse_url(url)
    if parsed is not None and parsed.scheme == "file" and created_here(parsed.path) is False:
        raise UnsafeFileError(parsed.path, NOT_CREATED_HERE, errno.EEXIST)


def _check_recordings(directory: str) -> None:
    foreign = foreign_recordings(directory)
    if foreign:
        raise UnsafeFileError(
            directory,
            f"holds {len(foreign)} file(s) named like recordings that gyroservice did not create "
            f"(first: {foreign[0].name}); the rotation would delete them: move them, or set "
            f"recorder.append = true to hand them to the rotation",
        )


__all__ = ["check_startup"]
