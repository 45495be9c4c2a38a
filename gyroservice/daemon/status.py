"""Local status socket: AF_UNIX stream; connect, read one JSON object, the server closes.

Protocol: the client connects (it sends nothing, anything it sends is ignored);
the server writes one UTF-8 JSON object followed by ``\\n`` and closes the
connection. Keys (see :func:`status_dict`): ``state``, ``state_reason``,
``progress`` (0-100), ``input_rate_hz``, ``samples``, ``rejects`` (reason ->
count), ``heading_deg``, ``heading_sigma_deg`` (null unless aligned),
``motion_events``, ``last_motion_reason``, ``base_motion`` (still, swaying, moving),
``method_used``, ``connected``, ``uptime_s``, ``ths_mode`` (A / E / V) and
``ths_mode_reason``, ``aiding`` (counters per aiding input, docs/guide/aiding.md),
``alerts`` (id, name, state, since_s, acknowledged: docs/guide/outputs.md), ...

The path is guarded (see :func:`start_status_server`): anything there that is not a
socket is refused, never unlinked, ``<socket>.lock`` (flock) keeps a second daemon
with the same config from starting, and a socket some other program listens on (it
accepts a connection) is refused too: only a stale one (connection refused) is replaced.

Try it with ``socat - UNIX-CONNECT:/run/gyroservice/status.sock`` or
``gyroservice status``.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import fcntl
import json
import logging
import math
import os
import socket
import stat
import time
from collections.abc import Callable
from typing import Any, Protocol

from ..engine.pipeline import ALIGNED, ALIGNING, MOTION, Pipeline
from ..errors import AlreadyRunning, UnsafeStatusPath
from ..integrity import IntegrityRule
from ..state import DaemonState
from ..wire.nmea0183 import THS_MODE
from .input import InputTask
from .outputs import Outputs

log = logging.getLogger("gyroservice.daemon.status")


def lock_path(path: str) -> str:
    """The lock file beside the status socket: ``<socket>.lock``."""
    return path + ".lock"


class StatusPathLock:
    """``fcntl.flock`` on ``<socket>.lock``, held for the process lifetime: one daemon
    per status socket. The lock file holds the holder's PID (for the refusal message)
    and is never unlinked (unlinking a lock file lets two processes lock two files).
    The kernel drops the lock when the process dies, however it dies, so a lock file
    left by a crashed daemon never blocks the next one."""

    def __init__(self, path: str) -> None:
        self.socket_path = path
        self.path = lock_path(path)
        self.fd: int | None = None

    def acquire(self) -> None:
        """Take the lock or raise AlreadyRunning / UnsafeStatusPath."""
        try:
            # O_NOFOLLOW: a symlink planted at the lock path is refused, not followed
            fd = os.open(
                self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK, 0o640
            )
        except OSError as exc:
            raise UnsafeStatusPath(
                f"status.socket: cannot open the lock file {self.path}: {exc.strerror or exc}"
            ) from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise UnsafeStatusPath(f"status.socket: the lock file {self.path} is not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise AlreadyRunning(
                f"another gyroservice (pid {holder}) is running with status.socket = {self.socket_path}: "
                f"it holds {self.path}; stop it first"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self.fd = fd

    def release(self) -> None:
        fd, self.fd = self.fd, None
        if fd is not None:
            os.close(fd)  # drops the flock; the file stays (see the class docstring)


def check_status_path(path: str) -> None:
    """Refuse anything at ``path`` that is not a socket (lstat: a symlink is refused
    too, even one to a socket). Nothing there, or a socket: fine."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:  # a parent that is a file (ENOTDIR), not searchable (EACCES), ...
        raise UnsafeStatusPath(f"status.socket: {path}: {exc.strerror or exc}") from None
    if not stat.S_ISSOCK(st.st_mode):
        kind = (
            "a symlink"
            if stat.S_ISLNK(st.st_mode)
            else "a directory"
            if stat.S_ISDIR(st.st_mode)
            else "a regular file"
            if stat.S_ISREG(st.st_mode)
            else "not a socket"
        )
        raise UnsafeStatusPath(
            f"status.socket: {path} exists and is {kind}, not a socket; "
            f"refusing to replace it (remove it or choose another path)"
        )


#: How long the probe waits for a connection at the status path (s): a listener answers
#: at once, even a busy one (the kernel completes the connection from its backlog).
PROBE_TIMEOUT_S = 0.5
#: connect() errors that mean nothing listens there: the socket is stale (or gone).
_STALE_ERRNOS = {errno.ECONNREFUSED, errno.ENOENT}


def socket_listener(path: str) -> str | None:
    """None when no program listens on the unix socket ``path`` (nothing there, or a
    stale socket: connection refused), else what listens, as far as ``/proc`` tells
    (``"pid 123 (socat)"``, or ``"unknown"``). Every other connect() outcome (accepted,
    timed out, permission denied, backlog full) counts as a listener: only a socket known
    to be dead may be replaced."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC) as s:
        s.settimeout(PROBE_TIMEOUT_S)
        try:
            s.connect(path)
        except OSError as exc:
            if exc.errno in _STALE_ERRNOS:
                return None
    return _socket_holder(path) or "unknown"


def _socket_holder(path: str) -> str | None:
    """``"pid N (comm)"`` of a process holding the listening unix socket bound at ``path``
    (from /proc/net/unix and /proc/<pid>/fd), or None when /proc does not tell."""
    inodes: set[str] = set()
    with contextlib.suppress(OSError), open("/proc/net/unix", encoding="utf-8", errors="replace") as f:
        next(f, None)
        for line in f:
            cols = line.split(None, 7)
            # Num RefCount Protocol Flags Type St Inode Path; flag 0x10000 = __SO_ACCEPTCON
            if len(cols) == 8 and cols[7].rstrip("\n") == path and int(cols[3], 16) & 0x10000:
                inodes.add(f"socket:[{cols[6]}]")
    if not inodes:
        return None
    for pid in filter(str.isdigit, os.listdir("/proc")):
        with contextlib.suppress(OSError):
            fd_dir = f"/proc/{pid}/fd"
            if any(os.readlink(f"{fd_dir}/{fd}") in inodes for fd in os.listdir(fd_dir)):
                with open(f"/proc/{pid}/comm", encoding="utf-8", errors="replace") as f:
                    return f"pid {pid} ({f.read().strip()})"
    return None


def check_no_listener(path: str) -> None:
    """Raise UnsafeStatusPath when another program listens on ``path`` (the connect probe,
    :func:`socket_listener`); the caller holds ``<path>.lock`` or found it free, so the
    listener is not a gyroservice with this status path."""
    holder = socket_listener(path)
    if holder is not None:
        raise UnsafeStatusPath(
            f"status.socket: {path} is a live socket of another program ({holder} accepts "
            f"connections on it); refusing to replace it (stop that program or choose another path)"
        )


def lock_is_held(path: str) -> bool:
    """True when a daemon holds ``<path>.lock`` now (tried without creating the lock file
    and released at once: for a check before the start, e.g. check-config)."""
    try:
        fd = os.open(lock_path(path), os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # drops the lock if it was taken
    return False


def check_status_socket(path: str) -> None:
    """What :func:`start_status_server` refuses, checked without binding or taking the lock
    (for the start-up checks, :mod:`gyroservice.daemon.preflight`): a non-socket at
    ``path``, a parent directory that cannot be made, a socket another program listens
    on. A daemon holding the lock is not a refusal of the config (``run`` says 75), nor
    is a permission the user running the check lacks."""
    parent = os.path.dirname(os.path.abspath(path))
    ancestor = parent
    while not os.path.lexists(ancestor):
        ancestor = os.path.dirname(ancestor)
    if not os.path.isdir(ancestor):
        raise UnsafeStatusPath(f"status.socket: cannot create {parent}: {ancestor} is not a directory")
    # no permission check: check-config may run as another user than the service (whose
    # RuntimeDirectory systemd makes); run refuses what it cannot create or bind anyway
    check_status_path(path)
    if os.path.lexists(path) and not lock_is_held(path):
        check_no_listener(path)


class StatusServer:
    """The listening socket and its lock. ``close()`` removes the socket only if it is
    still the one this process bound (same inode), then releases the lock."""

    def __init__(self, server: asyncio.AbstractServer, path: str, lock: StatusPathLock, ino: int) -> None:
        self.server, self.path, self.lock, self._ino = server, path, lock, ino

    def close(self) -> None:
        self.server.close()
        try:
            st = os.lstat(self.path)
            if stat.S_ISSOCK(st.st_mode) and st.st_ino == self._ino:
                os.unlink(self.path)
        except OSError:
            pass
        self.lock.release()


async def start_status_server(
    path: str, snapshot: Callable[[], dict[str, Any]], on_error: Callable[[BaseException], None] | None = None
) -> StatusServer:
    """Listen on ``path``; mode 0660. Order: refuse a non-socket at the path
    (UnsafeStatusPath), take ``<path>.lock`` (AlreadyRunning when another daemon holds
    it), refuse a socket another program listens on (UnsafeStatusPath, the connect probe),
    then replace a stale socket (one left by a crashed daemon: nobody holds the lock,
    nothing accepts a connection) and bind. ``on_error``: called with an exception raised by ``snapshot``
    (a bug, for the daemon's supervisor); a client that goes away is only logged."""
    d = os.path.dirname(path)
    if d:
        try:
            os.makedirs(d, exist_ok=True)
        except OSError as exc:  # permission denied, read-only file system, a file in the way
            raise UnsafeStatusPath(f"status.socket: cannot create {d}: {exc.strerror or exc}") from None
    check_status_path(path)
    lock = StatusPathLock(path)
    lock.acquire()
    try:
        check_status_path(path)  # again, under the lock
        if os.path.lexists(path):
            check_no_listener(path)  # the lock is ours: a listener there is not a gyroservice
            log.info("replacing the stale status socket %s (no daemon holds %s)", path, lock.path)
            os.unlink(path)

        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            try:
                try:
                    payload = status_json(snapshot()).encode("utf-8") + b"\n"
                except Exception as exc:  # a bug in the daemon, not a client problem
                    if on_error is None:
                        raise
                    on_error(exc)
                    return
                try:
                    writer.write(payload)
                    await writer.drain()
                except OSError as exc:  # a client problem must not hurt the daemon
                    log.debug("status client: %s", exc)
            finally:
                try:
                    writer.close()
                except OSError:  # pragma: no cover
                    pass

        try:
            server = await asyncio.start_unix_server(handle, path=path)
        except OSError as exc:  # EACCES, EROFS, ...: the path cannot serve (78, not a crash)
            raise UnsafeStatusPath(f"status.socket: cannot listen on {path}: {exc.strerror or exc}") from None
        try:
            os.chmod(path, 0o660)
        except OSError:  # pragma: no cover
            pass
        return StatusServer(server, path, lock, os.lstat(path).st_ino)
    except BaseException:
        lock.release()
        raise


def status_json(snap: dict[str, Any]) -> str:
    """The status as strict JSON: a value that is NaN or inf (a bug upstream: no figure
    the daemon reports may be one) is written as null and its key listed under
    ``nonfinite_nulled``, and logged, never sent as ``NaN`` (which is not JSON)."""
    from ..jsonsafe import dumps, nonfinite_paths

    bad = nonfinite_paths(snap)
    if bad:
        log.warning(
            "status: not finite, written as null: %s",
            ", ".join(bad),
            extra={"event": "nonfinite", "fields": bad},
        )
        snap = dict(snap, nonfinite_nulled=bad)
    return dumps(snap, nonfinite="null", default=_default)


def _default(o: Any) -> Any:
    try:
        import numpy as np

        if isinstance(o, (np.floating, np.integer)):
            return o.item()
    except ImportError:  # pragma: no cover
        pass
    return str(o)


def query_status(path: str, timeout_s: float = 2.0) -> dict[str, Any]:
    """Connect to the daemon's status socket and return its JSON object.

    Raises OSError (FileNotFoundError / ConnectionRefusedError ...) when no daemon
    answers, ValueError when the answer is not a JSON object.
    """
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(timeout_s)
        s.connect(path)
        chunks = []
        while True:
            b = s.recv(65536)
            if not b:
                break
            chunks.append(b)
    obj = json.loads(b"".join(chunks).decode("utf-8"))
    if not isinstance(obj, dict):
        raise ValueError("status answer is not a JSON object")
    return obj


class StatusSource(Protocol):
    """What the status reads of the running daemon (:class:`~gyroservice.daemon.service.GyroService`)."""

    @property
    def pipeline(self) -> Pipeline: ...
    @property
    def input(self) -> InputTask: ...
    @property
    def outputs(self) -> Outputs: ...
    @property
    def aiding(self) -> Any: ...  # AidingReaders (gyroservice.daemon.aiding) or None
    @property
    def reloads(self) -> int: ...
    @property
    def started_monotonic(self) -> float: ...


def status_dict(src: StatusSource) -> dict[str, Any]:
    """The status object the socket serves (angles in degrees, rates in deg/s and Hz, times
    in s): the state and its reason, the heading, attitude and rate of turn while one may go
    out, their integrity, the input's and the aiding's counters, the engine's details."""
    p = src.pipeline
    link = src.input.link
    silence = src.input.silence()
    # a stall seen before the poll task could hand the outputs its verdict is one already
    stall_s = src.input.stall_s()
    shows = p.state.publishes_heading and silence is None and stall_s is None
    # restored: the saved solution stands in for the alignment's until it comes
    sol = (p.solution or p.state is DaemonState.RESTORED) if shows else None
    snap = p.snapshot
    sigma_rad = snap.sigma_rad if sol else None  # the one 65420 and THS carry
    pub = snap if sol else None  # navigating: the navigator's, at the latest sample
    integrity = src.outputs.integrity if stall_s is None else IntegrityRule.stalled(stall_s)
    heading_age_s = src.input.heading_age_s()
    reason = p.state_reason
    if silence is not None:
        reason = f"input silent since {silence[1]} ({silence[0]:.1f} s): no heading"
    rate_hz = link.rate.rate_hz
    return {
        "state": p.state.value,  # DaemonState: its string value, as users read it
        "state_reason": reason,
        "input_silent_s": None if silence is None else round(silence[0], 2),
        "progress": round(p.progress, 1),
        "input_rate_hz": None if rate_hz is None else round(rate_hz, 2),
        "nominal_rate_hz": p.rate_hz,
        "samples": p.samples_in,
        "aligned_samples": p.aligned_samples,
        "needed_samples": p.needed_samples,
        "rejects": p.rejects(),
        "frames_ok": int(p.driver.stats.frames_ok),
        "bytes_skipped": int(p.driver.stats.bytes_skipped),
        "gaps": int(p.driver.stats.gaps),
        "heading_deg": None if pub is None or pub.heading_rad is None else math.degrees(pub.heading_rad),
        "heading_sigma_deg": None if sigma_rad is None else math.degrees(sigma_rad),
        # host seconds since the sample the solution is as of (time honesty after a stall)
        "heading_age_s": None if heading_age_s is None else round(heading_age_s, 3),
        "ths_mode": THS_MODE[integrity.verdict],
        "ths_mode_reason": integrity.reason,
        "roll_deg": None if pub is None or pub.roll_rad is None else math.degrees(pub.roll_rad),
        "pitch_deg": None if pub is None or pub.pitch_rad is None else math.degrees(pub.pitch_rad),
        "rate_of_turn_dps": None if pub is None or pub.rate_rad_s is None else math.degrees(pub.rate_rad_s),
        "motion_events": p.motion_events,
        "last_motion_reason": p.last_motion_reason,
        # the classifier's verdict on the last window (still, swaying, moving) and the
        # method of the last solution (auto: the part it used)
        "base_motion": None if p.base_motion is None else p.base_motion.value,
        "method_used": p.method_used,
        # the data the last solution used, of the window ("300 of 300 s")
        "data_used": p.data_used,
        # the gate's noise floor (from the profile, or learned from the data) and the
        # windows of zero-mean vibration it tolerated
        "noise_floor": p.monitor.noise_floor,
        "vibration_windows": p.monitor.vibration_windows,
        # robust means: blocks the last solution dropped as outliers (glitches, knocks)
        "rejected_blocks": _means_detail(p.solution, "rejected_blocks"),
        "rejected_s": _means_detail(p.solution, "rejected_s"),
        # sensor faults: bias steps flagged (gyroservice.faults), the last one, tilts seen
        "bias_steps": p.bias_steps.status(),
        "aiding": _aiding_status(src),
        "navigation": p.navigation_status(),
        # the angles above are the vessel's ([mounting]); its offsets and reference point
        "mounting": p.mounting_status(),
        # heave, surge, sway at the reference point (null: no output reads them)
        "heave": p.heave_status(),
        # how this run started (cold / restored / under way), the data time to its first
        # heading, the hot start's account, the state file's counters
        **p.start_info.as_dict(),
        "state_file": _state_file_status(src),
        "restarts": getattr(p, "restarts", 0),
        "last_restart_reason": getattr(p, "last_restart_reason", None),
        "connected": link.connected,
        "input_error": link.error,
        "driver_faults": link.driver_faults,
        "reconnects": link.reconnects,
        "reloads": src.reloads,
        # the alerts (id, name, state, since_s, acknowledged: gyroservice/engine/alerts.py)
        "alerts": _alerts_status(src),
        "alert_commands_refused": getattr(getattr(src.outputs, "alerts", None), "commands_refused", 0),
        "uptime_s": round(time.monotonic() - src.started_monotonic, 3),
        "pid": os.getpid(),
    }


def _state_file_status(src: StatusSource) -> dict[str, Any] | None:
    keeper = getattr(src, "state_keeper", None)  # gyroservice.daemon.state_keeper
    return None if keeper is None else dict(keeper.status())


def _aiding_status(src: StatusSource) -> dict[str, Any]:
    """``[aiding]`` inputs: per input connected / counters (received per record source,
    rejected by reason); what the pipeline took, per record source."""
    st: dict[str, Any] = src.aiding.status() if src.aiding is not None else {"enabled": False}
    st["pipeline_received"] = dict(sorted(getattr(src.pipeline, "aid_received", {}).items()))
    return st


def _alerts_status(src: StatusSource) -> list[dict[str, Any]]:
    """The alerts' list (an outputs object without alerts, a test's stand-in: none)."""
    alerts = getattr(src.outputs, "alerts", None)
    return [] if alerts is None else alerts.status()


def _means_detail(sol: Any, key: str) -> Any:
    """``sol.details["means"][key]`` (the robust-means record of a static solution), or None."""
    means = getattr(sol, "details", {}).get("means") if sol is not None else None
    return means.get(key) if isinstance(means, dict) else None


def status_line(src: StatusSource) -> str:
    """The one-line status sd_notify carries (STATUS=): the heading and its 1 sigma in
    degrees while one may go out, else what the daemon is waiting for."""
    p = src.pipeline
    silence = src.input.silence()
    if silence is not None:
        return f"input silent since {silence[1]} ({silence[0]:.1f} s): no heading ({p.state.lower()})"
    stall_s = src.input.stall_s()
    if stall_s is not None:
        return f"stalled {stall_s:.1f} s: no heading until fresh samples ({p.state.lower()})"
    snap = p.snapshot
    if snap.publishes_heading and snap.heading_rad is not None:
        sigma = snap.sigma_rad
        sd = "n/a" if sigma is None else f"{math.degrees(sigma):.2f}"
        mode = " (estimated)" if src.outputs.integrity.estimated else ""
        what = {ALIGNED: "aligned"}.get(p.state, p.state.value.lower())
        return f"{what}: heading {math.degrees(snap.heading_rad):.2f} deg (1 sigma {sd}){mode}"
    if p.state == ALIGNING:
        return f"aligning: {p.aligned_samples / p.rate_hz:.0f} s of {p.needed_samples / p.rate_hz:.0f} s"
    if p.state == MOTION:
        return f"motion: {p.last_motion_reason}"
    return f"waiting: {p.state_reason}"
