"""The daemon's saved state: one small JSON file in ``[state] directory``, written atomically.

The file is an envelope around a payload (what the payload means is the hot start's:
:mod:`gyroservice.engine.hot_start`)::

    {"schema": 1, "kind": "gyroservice-state", "payload": {...}, "sha256": "<hex>"}

``sha256`` is the digest of the canonical JSON of ``schema``, ``kind`` and ``payload``
(sorted keys, no spaces), so a file changed by hand, cut short by a full disk or written by
another program is told apart from a good one. It is written as a temporary file in the same
directory, flushed and ``fsync``-ed, then renamed over the old one and the directory
``fsync``-ed: a crash or a power cut at any point leaves the old file or the new one, never a
mix. Reads are capped at :data:`MAX_STATE_BYTES` and go through
:func:`gyroservice.safe_io.read_capped` (a FIFO, a device, a link or a huge file is refused
without reading it).

:func:`read_state` never raises for what it finds: it returns the payload, or None and the
reason it was not taken (for the one WARNING the caller logs). No logging, no configuration.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
from dataclasses import dataclass
from typing import Any

from .safe_io import UnsafeFileError, read_capped

__all__ = [
    "MAX_STATE_BYTES",
    "SCHEMA",
    "STATE_FILE_NAME",
    "StateRead",
    "read_state",
    "state_path",
    "write_state",
]

#: the version of the envelope and its payload; a file of another version is not read
SCHEMA = 1
KIND = "gyroservice-state"
STATE_FILE_NAME = "state.json"
#: a good file is about 1.5 KiB; anything past this is not ours
MAX_STATE_BYTES = 64 * 1024


def state_path(directory: str | os.PathLike[str]) -> str:
    """The state file's path in ``directory``."""
    return os.path.join(os.fspath(directory), STATE_FILE_NAME)


def _digest(schema: Any, kind: Any, payload: Any) -> str:
    canon = json.dumps(
        {"schema": schema, "kind": kind, "payload": payload},
        sort_keys=True,
        separators=(",", ":"),
        allow_nan=False,
    )
    return hashlib.sha256(canon.encode("utf-8")).hexdigest()


def write_state(directory: str | os.PathLike[str], payload: dict[str, Any]) -> str:
    """Write ``payload`` (JSON-able, finite numbers only) as the state file in ``directory``
    (created, mode 0750, when missing), atomically; returns the path. Raises OSError (the
    caller counts and logs it) and ValueError for a payload that is not finite JSON."""
    body = {"schema": SCHEMA, "kind": KIND, "payload": payload, "sha256": _digest(SCHEMA, KIND, payload)}
    data = (json.dumps(body, sort_keys=True, indent=1, allow_nan=False) + "\n").encode("utf-8")
    if len(data) > MAX_STATE_BYTES:
        raise ValueError(f"state of {len(data)} bytes is over the {MAX_STATE_BYTES} byte limit")
    d = os.fspath(directory)
    os.makedirs(d, mode=0o750, exist_ok=True)
    final = state_path(d)
    tmp = os.path.join(d, f".{STATE_FILE_NAME}.{os.getpid()}.tmp")
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)  # a leftover of a crashed writer of this pid
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o640)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    os.close(fd)
    try:
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    dfd = os.open(d, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    return final


@dataclass(frozen=True)
class StateRead:
    """What :func:`read_state` found: the payload, or None and why not (``missing``: no file
    at all, which is no warning: the first start)."""

    payload: dict[str, Any] | None
    problem: str | None = None
    missing: bool = False


def read_state(directory: str | os.PathLike[str]) -> StateRead:
    """The payload of the state file in ``directory`` if it is a regular file of at most
    :data:`MAX_STATE_BYTES`, JSON, of this schema and kind, with a matching digest; else
    None and the reason (the file is then never trusted)."""
    path = state_path(directory)
    try:
        raw = read_capped(path, MAX_STATE_BYTES)
    except UnsafeFileError as exc:
        if exc.errno == errno.ENOENT:
            return StateRead(None, None, missing=True)
        return StateRead(None, exc.problem)
    except OSError as exc:
        return StateRead(None, f"cannot read: {exc.strerror or exc}")
    try:
        body = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return StateRead(None, "not JSON (truncated or corrupt)")
    if not isinstance(body, dict):
        return StateRead(None, "not a state file (no JSON object)")
    if body.get("kind") != KIND:
        return StateRead(None, f"not a gyroservice state file (kind {body.get('kind')!r})")
    if body.get("schema") != SCHEMA:
        return StateRead(None, f"schema {body.get('schema')!r}, this version reads schema {SCHEMA}")
    payload = body.get("payload")
    if not isinstance(payload, dict):
        return StateRead(None, "no payload")
    try:
        digest = _digest(body["schema"], body["kind"], payload)
    except ValueError:
        return StateRead(None, "payload holds non-finite numbers")
    if body.get("sha256") != digest:
        return StateRead(None, "checksum mismatch (corrupt or edited)")
    return StateRead(payload)
