"""sd_notify sender (gyroservice.daemon.notify) with real AF_UNIX datagram sockets,
and the journald log formatting (gyroservice.daemon.logging_setup), the other
systemd-facing daemon helper."""

from __future__ import annotations

import io
import json
import logging
import os
import socket
import time
import uuid

import pytest

from gyroservice.daemon import logging_setup, notify


@pytest.fixture
def listener(tmp_path):
    path = tmp_path / "notify.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(2.0)
    yield str(path), s
    s.close()


def recv(sock) -> list[str]:
    return sock.recv(4096).decode().split("\n")


def nothing_pending(sock) -> bool:
    sock.settimeout(0.05)
    try:
        sock.recv(4096)
    except (TimeoutError, BlockingIOError):
        return True
    finally:
        sock.settimeout(2.0)
    return False


def test_messages_reach_socket(listener, monkeypatch):
    path, sock = listener
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    assert notify.ready() is True
    assert recv(sock) == ["READY=1"]
    assert notify.status("aligning\n12 s of 120 s")
    assert recv(sock) == ["STATUS=aligning 12 s of 120 s"]  # one line: newline would split assignments
    assert notify.watchdog()
    assert recv(sock) == ["WATCHDOG=1"]
    assert notify.stopping()
    assert recv(sock) == ["STOPPING=1"]
    assert notify.ready(status="heading valid")
    assert recv(sock) == ["READY=1", "STATUS=heading valid"]
    assert notify.notify("ERRNO=5", EXTEND_TIMEOUT_USEC=1000000)
    assert recv(sock) == ["ERRNO=5", "EXTEND_TIMEOUT_USEC=1000000"]
    t_us = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
    assert notify.reloading()
    reload_msg = recv(sock)
    assert reload_msg[0] == "RELOADING=1" and reload_msg[1].startswith("MONOTONIC_USEC=")
    assert 0 <= int(reload_msg[1].split("=")[1]) - t_us < 1_000_000  # CLOCK_MONOTONIC, microseconds


def test_notifier_class_explicit_path(listener):
    path, sock = listener
    n = notify.Notifier(path)
    assert n.enabled
    assert n.watchdog() and recv(sock) == ["WATCHDOG=1"]
    n.close()


def test_abstract_namespace(monkeypatch):
    name = f"gyroservice-test-{uuid.uuid4().hex}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(b"\0" + name.encode())
    s.settimeout(2.0)
    try:
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        assert notify.ready()
        assert recv(s) == ["READY=1"]
    finally:
        s.close()


def test_noop_without_notify_socket(monkeypatch, listener):
    _path, sock = listener
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert notify.ready() is False
    assert notify.status("x") is False
    assert notify.watchdog() is False
    assert notify.stopping() is False
    assert not notify.Notifier().enabled
    assert nothing_pending(sock)


def test_send_error_is_swallowed(tmp_path, monkeypatch):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens.sock"))
    n = notify.Notifier()
    assert n.ready() is False
    assert n.errors == 1


def test_socket_reused_and_survives_listener_restart(tmp_path):
    path = tmp_path / "n.sock"
    n = notify.Notifier(str(path))
    for _ in range(2):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(str(path))
        s.settimeout(2.0)
        assert n.watchdog() and recv(s) == ["WATCHDOG=1"]
        s.close()
        path.unlink()


def test_watchdog_interval(monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "10000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert notify.watchdog_interval_s() == pytest.approx(5.0)
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert notify.watchdog_interval_s() == pytest.approx(5.0)
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))  # meant for another process
    assert notify.watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_PID")
    monkeypatch.setenv("WATCHDOG_USEC", "garbage")
    assert notify.watchdog_interval_s() is None
    monkeypatch.setenv("WATCHDOG_USEC", "0")
    assert notify.watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_USEC")
    assert notify.watchdog_interval_s() is None
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "3000000"}) == pytest.approx(1.5)


# --------------------------------------------------------------------------
# logging_setup
# --------------------------------------------------------------------------
@pytest.fixture
def restore_root_logger():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def test_json_lines(restore_root_logger, monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    buf = io.StringIO()
    logging_setup.setup_logging("INFO", "json", stream=buf)
    log = logging.getLogger("gyroservice.test")
    log.debug("hidden")
    log.info("aligned after %d s", 120, extra={"heading_deg": 123.4, "obj": object()})
    try:
        raise ValueError("boom")
    except ValueError:
        log.exception("failed")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2  # DEBUG filtered; traceback kept inside one JSON line
    a, b = (json.loads(x) for x in lines)
    assert a["level"] == "INFO" and a["logger"] == "gyroservice.test"
    assert a["msg"] == "aligned after 120 s" and a["heading_deg"] == 123.4
    assert isinstance(a["obj"], str)
    assert a["ts"].endswith("Z") and "T" in a["ts"]
    assert b["level"] == "ERROR" and "ValueError: boom" in b["exc"]


def test_text_format_and_idempotent(restore_root_logger, monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    buf = io.StringIO()
    logging_setup.setup_logging("DEBUG", "text", stream=buf)
    logging_setup.setup_logging("DEBUG", "text", stream=buf)  # replaces, does not duplicate
    logging.getLogger("g").warning("low rate", extra={"rate_hz": 99.5, "port": "/dev/tty USB"})
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1
    assert "WARNING g: low rate" in lines[0]
    assert "rate_hz=99.5" in lines[0] and 'port="/dev/tty USB"' in lines[0]
    assert lines[0][:4].isdigit()  # not under journald: timestamp kept


def test_journald_no_duplicate_timestamp_and_priority_prefix(restore_root_logger, monkeypatch, tmp_path):
    f = open(tmp_path / "stderr", "w+")
    st = os.fstat(f.fileno())
    monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
    assert logging_setup.stderr_is_journal(f)
    logging_setup.setup_logging("INFO", "text", stream=f)
    logging.getLogger("g").error("bus off")
    logging_setup.setup_logging("INFO", "json", stream=f)
    logging.getLogger("g").warning("slow")
    f.flush()
    f.seek(0)
    text_line, json_line = f.read().splitlines()
    f.close()
    assert text_line == "<3>ERROR g: bus off"  # journald adds the time itself
    assert json_line.startswith("<4>{")
    assert json.loads(json_line[3:])["msg"] == "slow"


def test_bad_format_rejected(restore_root_logger):
    with pytest.raises(ValueError):
        logging_setup.setup_logging("INFO", "xml")


def test_full_receive_queue_drops_instead_of_blocking(listener):
    """A receiver that does not read: its queue fills (net.unix.max_dgram_qlen, 10 by
    default); further sends return False at once instead of blocking the event loop."""
    path, sock = listener
    n = notify.Notifier(path)
    t0 = time.monotonic()
    results = [n.status(f"line {i}") for i in range(200)]
    assert time.monotonic() - t0 < 1.0
    assert results[0] is True and results[-1] is False and n.errors > 0
    assert recv(sock) == ["STATUS=line 0"]  # the queued ones arrive
    n.close()
