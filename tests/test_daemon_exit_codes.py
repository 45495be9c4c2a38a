"""Exit codes of ``gyroservice run`` as a process: every config refusal is 78 (EX_CONFIG,
the key named, no traceback); the status socket path never replaces what is not a socket;
one daemon per status socket (a second one exits 75, EX_TEMPFAIL) and per serial port."""

from __future__ import annotations

import os
import socket
import time
import uuid

import pytest

from tests.helpers.daemon_proc import DaemonProc, FogFeeder, fog_config, wait_status
from tests.helpers.harness import PtyLink

EX_TEMPFAIL, EX_CONFIG = 75, 78


def _channel() -> str:
    return f"ec-{uuid.uuid4().hex[:8]}"


def _run(cfg, d, timeout_s=15.0) -> DaemonProc:
    p = DaemonProc(cfg, d)
    try:
        p.wait(timeout_s)
    finally:
        p.close()
    return p


def _set(cfg, old: str, new: str) -> None:
    text = cfg.read_text()
    assert old in text
    cfg.write_text(text.replace(old, new, 1))


def _bad_dbc(d, cfg):
    (d / "imu.dbc").write_text("this is not a DBC file\n")
    text = (
        cfg.read_text()
        .replace('driver = "fog100"', 'driver = "can-imu"')
        .replace('transport = "serial"', 'transport = "can"')
        .replace(f'url = "{d / "tty"}"\n', "")
    )
    text = text.replace(
        "[alignment]",
        f'[input.can]\ninterface = "virtual"\nchannel = "{_channel()}"\n\n'
        f'[input.can-imu]\ndbc = "{d / "imu.dbc"}"\n\n[alignment]',
    )
    cfg.write_text(text)


CASES = {
    # name: (edit(d, cfg), text the message must contain)
    "missing-file": (lambda d, cfg: cfg.unlink(), "gyroservice.toml"),
    "toml-syntax": (lambda d, cfg: cfg.write_text("[input\n"), "gyroservice.toml"),
    "negative-rate": (lambda d, cfg: _set(cfg, "rate_hz = 100.0", "rate_hz = -5.0"), "input.rate_hz"),
    "unknown-profile": (
        lambda d, cfg: _set(cfg, 'sensor = "fog100"', 'sensor = "no-such-imu"'),
        "input.sensor",
    ),
    "unknown-driver": (lambda d, cfg: _set(cfg, 'driver = "fog100"', 'driver = "fog999"'), "input.driver"),
    "dbc-not-a-dbc": (_bad_dbc, "dbc"),
    "0183-too-fast-for-baud": (
        lambda d, cfg: cfg.write_text(
            cfg.read_text() + '\n[output.nmea0183]\nenabled = true\nurl = "loop://"\nrate_hz = 20\n'
        ),
        "output.nmea0183.rate_hz",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_config_refusal_exits_78_naming_the_key(short_dir, case):
    edit, key = CASES[case]
    cfg = fog_config(short_dir, str(short_dir / "tty"), channel=_channel())
    edit(short_dir, cfg)
    p = _run(cfg, short_dir)
    assert p.proc.returncode == EX_CONFIG, p.stderr
    assert key in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert p.notes.times("READY=1") == []  # refused before start-up completed
    assert not (short_dir / "status.sock").exists()


# ---------------------------------------------------------------- the status socket path
def _regular(path):
    path.write_text("root:x:0:0:precious\n")
    return lambda: path.read_text() == "root:x:0:0:precious\n" and path.is_file()


def _directory(path):
    path.mkdir()
    (path / "keep").write_text("x")
    return lambda: path.is_dir() and (path / "keep").read_text() == "x"


def _symlink(path):
    target = path.parent / "target.txt"
    target.write_text("target content\n")
    path.symlink_to(target)
    return lambda: path.is_symlink() and target.read_text() == "target content\n"


def _dangling_symlink(path):
    path.symlink_to(path.parent / "nowhere")
    return lambda: path.is_symlink() and not (path.parent / "nowhere").exists()


def _symlink_to_socket(path):
    real = path.parent / "real.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(real))
    s.close()
    path.symlink_to(real)
    return lambda: path.is_symlink() and real.is_socket()


@pytest.mark.parametrize(
    "make",
    [_regular, _directory, _symlink, _dangling_symlink, _symlink_to_socket],
    ids=["regular-file", "directory", "symlink", "dangling-symlink", "symlink-to-socket"],
)
def test_status_path_that_is_not_a_socket_is_refused_and_left_intact(short_dir, make):
    path = short_dir / "status.sock"
    intact = make(path)
    cfg = fog_config(short_dir, str(short_dir / "no-tty"), channel=_channel())
    p = _run(cfg, short_dir)
    assert p.proc.returncode == EX_CONFIG, p.stderr
    assert "status.socket" in p.stderr and str(path) in p.stderr and "not a socket" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert intact(), "the thing at the status path was changed"


def test_stale_socket_of_a_crashed_daemon_is_replaced(short_dir):
    path = short_dir / "status.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))  # bound and never unlinked: what a SIGKILLed daemon leaves
    s.close()
    (short_dir / "status.sock.lock").write_text("4194303\n")  # its lock file, nobody holds it
    cfg = fog_config(short_dir, str(short_dir / "no-tty"), channel=_channel())
    p = DaemonProc(cfg, short_dir)
    try:
        st = wait_status(path, lambda s: True, proc=p)
        assert st["pid"] == p.proc.pid
        assert (short_dir / "status.sock.lock").read_text().strip() == str(p.proc.pid)
        p.proc.terminate()
        assert p.wait() == 0
    finally:
        p.close()
    assert "replacing the stale status socket" in p.stderr
    assert not path.exists() and (short_dir / "status.sock.lock").exists()  # the lock file stays


# ---------------------------------------------------------------- one instance
def test_second_daemon_with_the_same_config_refuses_with_75(short_dir):
    link = PtyLink(str(short_dir / "tty"))
    cfg = fog_config(short_dir, link.path, channel=_channel())
    sock = short_dir / "status.sock"
    first = DaemonProc(cfg, short_dir, name="notify1")
    feeder = None
    try:
        wait_status(sock, lambda s: True, proc=first)
        feeder = FogFeeder(link)
        before = wait_status(sock, lambda s: s["samples"] > 100, proc=first)
        t0 = time.monotonic()
        second = DaemonProc(cfg, short_dir, name="notify2")
        try:
            rc = second.wait(15.0)
        finally:
            second.close()
        assert rc == EX_TEMPFAIL, second.stderr
        assert time.monotonic() - t0 < 10.0
        assert f"another gyroservice (pid {first.proc.pid})" in second.stderr, second.stderr
        assert f"{sock}.lock" in second.stderr and "Traceback" not in second.stderr
        # the first one did not notice: same socket, still its pid, data still flowing, nothing lost
        after = wait_status(sock, lambda s: s["samples"] > before["samples"] + 100, proc=first)
        assert after["pid"] == first.proc.pid and after["connected"]
        assert after["bytes_skipped"] == 0 and after["rejects"] == {} and after["gaps"] == 0
        first.proc.terminate()
        assert first.wait() == 0
    finally:
        if feeder is not None:
            feeder.halt()
        first.close()
        link.close()


def test_second_daemon_on_the_same_serial_port_cannot_open_it(short_dir):
    """Different status sockets, one serial port: the port is opened exclusively, so the
    second daemon cannot read (it retries, saying why) and steals nothing from the first."""
    link = PtyLink(str(short_dir / "tty"))
    d2 = short_dir / "two"
    d2.mkdir()
    cfg1 = fog_config(short_dir, link.path, channel=_channel())
    cfg2 = fog_config(d2, link.path, channel=_channel())
    first = DaemonProc(cfg1, short_dir, name="notify1")
    second = None
    feeder = None
    try:
        wait_status(short_dir / "status.sock", lambda s: s["connected"], proc=first)
        second = DaemonProc(cfg2, short_dir, name="notify2")
        st2 = wait_status(d2 / "status.sock", lambda s: s["input_error"] is not None, proc=second)
        assert not st2["connected"] and "exclusively lock" in st2["input_error"], st2
        feeder = FogFeeder(link)
        st1 = wait_status(short_dir / "status.sock", lambda s: s["samples"] > 300, proc=first)
        assert st1["bytes_skipped"] == 0 and st1["rejects"] == {} and st1["gaps"] == 0
        assert wait_status(d2 / "status.sock", lambda s: True)["samples"] == 0
        for p in (first, second):
            p.proc.terminate()
            assert p.wait() == 0
    finally:
        if feeder is not None:
            feeder.halt()
        for p in (first, second):
            if p is not None:
                p.close()
        link.close()
    assert os.path.exists(link.path) is False  # closed by link.close()
