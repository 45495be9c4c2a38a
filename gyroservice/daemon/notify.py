"""Minimal pure-Python ``sd_notify(3)`` sender.

systemd passes ``$NOTIFY_SOCKET`` to a ``Type=notify`` service: an AF_UNIX
datagram socket, either a filesystem path or, when it starts with ``@``, a name
in the abstract namespace (leading NUL byte). Each datagram is a newline
separated list of ``KEY=VALUE`` assignments.

Usage in the daemon::

    from gyroservice.daemon import notify
    notify.status("aligning: 12 s of 120 s")
    notify.ready()
    period = notify.watchdog_interval_s()      # None when no watchdog
    ...  every `period` s from the main loop:  notify.watchdog()
    notify.stopping()

Everything is a no-op (returning False) when ``$NOTIFY_SOCKET`` is unset, so the
daemon runs unchanged from a shell. Send errors are logged at DEBUG and
swallowed, and a send never blocks (a full receive queue drops the message):
notification must never take the service down or stall it.

With ``NotifyAccess=main`` (our unit), systemd accepts messages only from the
main PID: send from the daemon process itself (any thread), not from a child.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time

__all__ = [
    "Notifier",
    "notify",
    "ready",
    "reloading",
    "status",
    "stopping",
    "watchdog",
    "watchdog_interval_s",
    "watchdog_usec",
]

log = logging.getLogger(__name__)


def _address(path: str) -> str | bytes:
    if path.startswith("@"):
        return b"\0" + os.fsencode(path[1:])
    return path


def watchdog_usec(environ: os._Environ[str] | dict[str, str] | None = None) -> int | None:
    """``$WATCHDOG_USEC`` if the watchdog is enabled for this process, else None.

    Honours ``$WATCHDOG_PID``: when set, the value is meant for that PID only.
    """
    env = os.environ if environ is None else environ
    raw = env.get("WATCHDOG_USEC")
    if not raw:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid:
        try:
            if int(pid) != os.getpid():
                return None
        except ValueError:
            return None
    try:
        usec = int(raw)
    except ValueError:
        return None
    return usec if usec > 0 else None


def watchdog_interval_s(environ: os._Environ[str] | dict[str, str] | None = None) -> float | None:
    """How often to call :func:`watchdog`: half of ``$WATCHDOG_USEC``, in seconds.

    None when systemd did not enable a watchdog for this process (no ping needed).
    """
    usec = watchdog_usec(environ)
    return None if usec is None else usec / 2e6


class Notifier:
    """Sender bound to one notify socket (default: ``$NOTIFY_SOCKET`` at construction)."""

    def __init__(self, socket_path: str | None = None) -> None:
        self.socket_path = socket_path if socket_path is not None else os.environ.get("NOTIFY_SOCKET")
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self.errors = 0

    @property
    def enabled(self) -> bool:
        return bool(self.socket_path)

    def notify(self, *assignments: str, **fields: object) -> bool:
        """Send ``KEY=VALUE`` lines; True when the datagram was sent."""
        if not self.socket_path:
            return False
        lines = list(assignments)
        for k, v in fields.items():
            lines.append(f"{k}={v}")
        payload = "\n".join(lines).encode("utf-8")
        if not payload:
            return False
        with self._lock:
            try:
                if self._sock is None:
                    self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # MSG_DONTWAIT: a receiver that does not read (its queue holds only
                # net.unix.max_dgram_qlen = 10 datagrams) must not block the event loop;
                # the message is dropped and counted instead
                self._sock.sendto(payload, socket.MSG_DONTWAIT, _address(self.socket_path))
                return True
            except BlockingIOError as e:
                self.errors += 1
                log.debug("sd_notify to %s: queue full, message dropped: %s", self.socket_path, e)
                return False
            except OSError as e:
                self.errors += 1
                log.debug("sd_notify to %s failed: %s", self.socket_path, e)
                self._close_locked()
                return False

    def ready(self, status: str | None = None) -> bool:
        """``READY=1``: start-up finished (systemctl start returns, dependants start)."""
        extra = [f"STATUS={_one_line(status)}"] if status else []
        return self.notify("READY=1", *extra)

    def status(self, text: str) -> bool:
        """Free-form status line shown by ``systemctl status`` (newlines are flattened)."""
        return self.notify(f"STATUS={_one_line(text)}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> bool:
        extra = [f"STATUS={_one_line(status)}"] if status else []
        return self.notify("STOPPING=1", *extra)

    def reloading(self) -> bool:
        """``RELOADING=1`` with ``MONOTONIC_USEC=`` (CLOCK_MONOTONIC, which systemd >= 253
        requires with it); ``ready()`` ends the reload."""
        return self.notify(
            "RELOADING=1", f"MONOTONIC_USEC={time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000}"
        )

    def close(self) -> None:
        with self._lock:
            self._close_locked()

    def _close_locked(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None


def _one_line(text: str) -> str:
    return " ".join(str(text).splitlines())


_default: Notifier | None = None
_default_lock = threading.Lock()


def _get() -> Notifier:
    """The process-wide notifier; re-created if ``$NOTIFY_SOCKET`` changed (tests)."""
    global _default  # noqa: PLW0603  (the process-wide notifier, re-made when $NOTIFY_SOCKET changes)
    with _default_lock:
        want = os.environ.get("NOTIFY_SOCKET")
        if _default is None or _default.socket_path != want:
            if _default is not None:
                _default.close()
            _default = Notifier(want)
        return _default


def notify(*assignments: str, **fields: object) -> bool:
    return _get().notify(*assignments, **fields)


def ready(status: str | None = None) -> bool:
    return _get().ready(status)


def status(text: str) -> bool:
    return _get().status(text)


def watchdog() -> bool:
    return _get().watchdog()


def stopping(status: str | None = None) -> bool:
    return _get().stopping(status)


def reloading() -> bool:
    return _get().reloading()
