"""Supervision: an unexpected exception in any daemon task ends the process with 70
(EX_SOFTWARE) within 2 s, the traceback logged at once and the watchdog pings stopped;
expected conditions (a device that is missing) stay handled. Real processes, faults
injected by monkeypatching in the child (tests/helpers/daemon_proc.py)."""

from __future__ import annotations

import time
import uuid

import pytest

from gyroservice.daemon.status import query_status
from tests.helpers.daemon_proc import DaemonProc, FogFeeder, fog_config, wait_status
from tests.helpers.harness import PtyLink

EX_SOFTWARE = 70


def _poll(pred, daemon, timeout_s=15.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and daemon.proc.poll() is None:
        if pred():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def pty(short_dir):
    link = PtyLink(str(short_dir / "tty"))
    yield link
    link.close()


def _config(d, url, inject):
    extra = ""
    if inject == "nmea0183":
        extra = '[output.nmea0183]\nenabled = true\nurl = "loop://"\nrate_hz = 5\n'
    elif inject == "recorder":
        extra = f'[recorder]\nenabled = true\ndirectory = "{d / "rec"}"\n'
    return fog_config(d, url, channel=f"sv-{uuid.uuid4().hex[:8]}", extra=extra)


# (a driver that raises while decoding is not among them: it is a plugin's bug, handled as a
# lost input with backoff, tests/test_plugin_failures.py)
@pytest.mark.parametrize("inject", ["publisher", "status", "nmea0183", "recorder", "watchdog"])
def test_unexpected_exception_in_a_task_exits_70_within_2s(short_dir, pty, inject):
    cfg = _config(short_dir, pty.path, inject)
    sock = short_dir / "status.sock"
    daemon = DaemonProc(cfg, short_dir, inject=inject)
    feeder = None
    try:
        if inject == "status":  # asking would trigger the fault: wait for the socket file
            wait_for = lambda: sock.exists() and daemon.notes.times("READY=1")  # noqa: E731
            assert _poll(wait_for, daemon), daemon.stderr
        else:
            wait_status(sock, lambda s: True, proc=daemon)
        feeder = FogFeeder(pty)
        if inject == "status":
            with pytest.raises((OSError, ValueError)):  # the handler died: no JSON for this client
                query_status(str(sock))
        rc = daemon.wait(timeout_s=15.0)
    finally:
        if feeder is not None:
            feeder.halt()
        daemon.close()
    fault_s = daemon.fault_at()
    log = daemon.stderr
    assert rc == EX_SOFTWARE, log
    assert daemon.t_exit - fault_s < 2.0, (daemon.t_exit - fault_s, log)
    # the traceback, at once: logged before the shutdown starts
    assert "Traceback (most recent call last)" in log and f"RuntimeError: injected fault ({inject})" in log, (
        log
    )
    assert "exiting with 70 (EX_SOFTWARE)" in log
    assert log.index("injected fault") < log.index("stopping")
    # watchdog pings stop with the fault (one already on its way may still arrive)
    pings = daemon.notes.times("WATCHDOG=1")
    assert pings and pings[0] < fault_s, "no watchdog ping before the fault"
    assert [t for t in pings if t > fault_s + 0.05] == []
    texts = daemon.notes.texts()
    assert any("STATUS=fault:" in m and "injected fault" in m for m in texts), texts
    assert "STOPPING=1" in texts[-1]
    assert not sock.exists()  # a clean shutdown even after a crash


def test_a_missing_device_is_retried_not_fatal(short_dir):
    """The expected condition next to the faults above: a device that is not there is
    retried with backoff, the process stays up and pings the watchdog."""
    cfg = fog_config(short_dir, str(short_dir / "no-such-tty"), channel=f"sv-{uuid.uuid4().hex[:8]}")
    daemon = DaemonProc(cfg, short_dir)
    try:
        st = wait_status(short_dir / "status.sock", lambda s: s["input_error"] is not None, proc=daemon)
        assert not st["connected"] and "no-such-tty" in st["input_error"]
        n = len(daemon.notes.times("WATCHDOG=1"))
        wait_status(
            short_dir / "status.sock", lambda s: len(daemon.notes.times("WATCHDOG=1")) > n + 3, proc=daemon
        )
        daemon.proc.terminate()
        assert daemon.wait() == 0
    finally:
        daemon.close()
    assert "Traceback" not in daemon.stderr


# ---------------------------------------------------------------- SIGHUP: reload
def test_sighup_reloads_a_good_config_and_keeps_the_old_one_on_a_bad_one(short_dir, pty):
    import signal

    cfg = fog_config(short_dir, pty.path, channel=f"sv-{uuid.uuid4().hex[:8]}", duration_s=5.0)
    sock = short_dir / "status.sock"
    good = cfg.read_text()
    daemon = DaemonProc(cfg, short_dir)
    feeder = FogFeeder(pty)
    try:
        st = wait_status(sock, lambda s: s["samples"] > 100, proc=daemon)
        assert st["needed_samples"] == 500 and st["reloads"] == 0
        # a good new config: applied (pipeline rebuilt, input reopened), same process
        cfg.write_text(good.replace("duration_s = 5.0", "duration_s = 7.0"))
        daemon.proc.send_signal(signal.SIGHUP)
        st = wait_status(
            sock, lambda s: s["reloads"] == 1 and s["connected"] and s["samples"] > 50, proc=daemon
        )
        assert st["needed_samples"] == 700 and st["pid"] == daemon.proc.pid
        # bad new configs: refused, the running one kept
        for bad in (
            good.replace("rate_hz = 100.0", "rate_hz = -5.0"),
            good.replace(f'socket = "{sock}"', f'socket = "{short_dir / "other.sock"}"'),
        ):
            n_ready = len(daemon.notes.times("READY=1"))
            cfg.write_text(bad)
            daemon.proc.send_signal(signal.SIGHUP)
            assert _poll(lambda n=n_ready: len(daemon.notes.times("READY=1")) > n, daemon)
            st = wait_status(sock, lambda s: True, proc=daemon)
            assert st["reloads"] == 1 and st["needed_samples"] == 700 and st["connected"]
        daemon.proc.send_signal(signal.SIGTERM)
        rc = daemon.wait()
    finally:
        feeder.halt()
        daemon.close()
    log = daemon.stderr
    assert rc == 0, log
    assert not sock.exists()
    assert (
        log.count("event=reloaded") == 1 and log.count("reload refused, the running config is kept") == 2
    ), log
    assert "input.rate_hz" in log and "status.socket: cannot change on a reload" in log
    assert "Traceback" not in log
    texts = daemon.notes.texts()
    hup = [i for i, m in enumerate(texts) if "RELOADING=1" in m]
    assert len(hup) == 3 and all(any("READY=1" in m for m in texts[i + 1 :]) for i in hup)


def test_issue_baudrate_fault_is_loud_and_non_zero(short_dir, pty):
    """The fault measured for R-RELIABILITY: `baudrate = 9223372036854775807` passed the config and
    killed the input task for good while the process stayed up, exit 0. Now it ends the
    process non-zero with the cause in the log: the config checks the range, so it is 78
    naming input.baudrate (the crash path it used to take, 70 with the traceback, is covered
    by the injected faults above)."""
    cfg = fog_config(
        short_dir,
        pty.path,
        channel=f"sv-{uuid.uuid4().hex[:8]}",
        input_extra="baudrate = 9223372036854775807",
    )
    daemon = DaemonProc(cfg, short_dir)
    try:
        rc = daemon.wait(timeout_s=15.0)
    finally:
        daemon.close()
    log = daemon.stderr
    assert rc == 78, log
    assert "input.baudrate" in log and "Traceback" not in log, log
