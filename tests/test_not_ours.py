"""Never touch what is not ours: a live socket of another program at ``[status] socket`` is
refused (the connect probe, exit 78, the listener named) and keeps answering; the NMEA 2000
candump log and the recorder write, append to and rotate away only files gyroservice
created (the creation mark, an extended attribute), unless the config says
``append = true``."""

from __future__ import annotations

import os
import socket
import threading
import uuid
from pathlib import Path

import can
import pytest

from gyroservice.daemon.recorder import RawRecorder
from gyroservice.errors import ConfigError
from gyroservice.file_rotation import SizeBudget
from gyroservice.output.candump import CandumpWriter
from gyroservice.safe_io import UnsafeFileError
from tests.helpers.daemon_proc import DaemonProc, fog_config, wait_status

EX_CONFIG = 78
FOREIGN = b"(1700000000.000000) can9 123#DEADBEEF\nsomebody else's precious log\n"


def _channel() -> str:
    return f"no-{uuid.uuid4().hex[:8]}"


class ForeignServer:
    """Another program's AF_UNIX stream server at ``path``: answers every client with
    ``b"foreign\\n"``."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(path))
        self.sock.listen(16)
        self.path = path
        self._t = threading.Thread(target=self._serve, daemon=True)
        self._t.start()

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            try:
                c.sendall(b"foreign\n")
            except OSError:
                pass  # a probe that hung up at once
            finally:
                c.close()

    def answers(self) -> bool:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(2.0)
            s.connect(str(self.path))
            return s.recv(64) == b"foreign\n"

    def close(self) -> None:
        self.sock.close()


def _run(cfg: Path, d: Path, timeout_s: float = 15.0) -> DaemonProc:
    p = DaemonProc(cfg, d)
    try:
        p.wait(timeout_s)
    finally:
        p.close()
    return p


# ---------------------------------------------------------------- the status socket
def test_live_socket_of_another_program_is_refused_and_keeps_answering(short_dir):
    path = short_dir / "status.sock"
    srv = ForeignServer(path)
    try:
        cfg = fog_config(short_dir, str(short_dir / "no-tty"), channel=_channel())
        p = _run(cfg, short_dir)
        assert p.proc.returncode == EX_CONFIG, p.stderr
        assert "status.socket" in p.stderr and str(path) in p.stderr, p.stderr
        assert f"pid {os.getpid()}" in p.stderr, "the listener is named"
        assert "Traceback" not in p.stderr
        assert p.notes.times("READY=1") == []
        assert path.is_socket() and srv.answers(), "the foreign server was cut off"
    finally:
        srv.close()


def test_connect_probe_tells_a_live_socket_from_a_stale_one(short_dir):
    from gyroservice.daemon.status import socket_listener

    live, stale = short_dir / "live.sock", short_dir / "stale.sock"
    srv = ForeignServer(live)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(stale))  # bound, never listened on, closed: what a killed daemon leaves
    s.close()
    try:
        assert socket_listener(str(live)) == f"pid {os.getpid()} ({_comm()})"
        assert socket_listener(str(stale)) is None
        assert socket_listener(str(short_dir / "nothing.sock")) is None
    finally:
        srv.close()


def _comm() -> str:
    return Path(f"/proc/{os.getpid()}/comm").read_text().strip()


def test_check_config_refuses_the_live_socket_too(short_dir, capsys):
    from gyroservice import cli

    path = short_dir / "status.sock"
    srv = ForeignServer(path)
    try:
        cfg = fog_config(short_dir, str(short_dir / "no-tty"), channel=_channel())
        assert cli.main(["check-config", str(cfg)]) == 2
        err = capsys.readouterr().err
        assert any(ln.startswith("status.socket: ") and str(path) in ln for ln in err.splitlines()), err
        assert srv.answers()
    finally:
        srv.close()


# ---------------------------------------------------------------- the candump log
def created_here(path: Path) -> bool | None:
    from gyroservice.safe_io import created_here as created

    return created(path)


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def test_foreign_log_is_refused_by_run_and_left_intact(short_dir):
    log = short_dir / "n2k.log"
    log.write_bytes(FOREIGN)
    cfg = fog_config(short_dir, str(short_dir / "no-tty"), channel=_channel())
    cfg.write_text(cfg.read_text().replace("bitrate = 250000\n", f'bitrate = 250000\nlog = "{log}"\n', 1))
    p = _run(cfg, short_dir)
    assert p.proc.returncode == EX_CONFIG, p.stderr
    assert "output.nmea2000.log: " in p.stderr and str(log) in p.stderr, p.stderr
    assert "append = true" in p.stderr
    assert "Traceback" not in p.stderr
    assert log.read_bytes() == FOREIGN
    assert not (short_dir / "n2k.log.1").exists()


def _frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x09F11280 + i, data=bytes([i] * 8), is_extended_id=True)


def test_our_log_is_appended_across_a_restart_and_reads_as_plain_candump(tmp_path):
    log = tmp_path / "n2k.log"
    with CandumpWriter(log, "can0", budget=SizeBudget(10_000, 3), append=False) as w:
        w.write(_frame(1), 1.0)
    assert created_here(log) is True
    with CandumpWriter(log, "can0", budget=SizeBudget(10_000, 3), append=False) as w:  # the restart
        w.write(_frame(2), 2.0)
    got = list(can.CanutilsLogReader(str(log)))  # the mark is not in the bytes: python-can reads it
    assert [m.arbitration_id for m in got] == [0x09F11281, 0x09F11282]
    assert [m.timestamp for m in got] == [1.0, 2.0]


def test_a_foreign_log_is_refused_unless_append_is_true(tmp_path):
    log = tmp_path / "n2k.log"
    log.write_bytes(FOREIGN)
    with pytest.raises(UnsafeFileError, match="not created by gyroservice"):
        CandumpWriter(log, "can0", budget=SizeBudget(10_000, 3), append=False)
    assert log.read_bytes() == FOREIGN
    with CandumpWriter(log, "can0", budget=SizeBudget(10_000, 3), append=True) as w:
        w.write(_frame(3), 3.0)
    text = log.read_bytes()
    assert text.startswith(FOREIGN) and text[len(FOREIGN) :].startswith(b"(0000000003.000000) can0 ")


def test_rotation_never_moves_or_overwrites_a_foreign_file(tmp_path):
    log = tmp_path / "n2k.log"
    line_bytes = len(b"(0000000001.000000) can0 09F11281#0101010101010101\n")
    w = CandumpWriter(log, "can0", budget=SizeBudget(2 * line_bytes, 3), append=False)
    try:
        for i in range(1, 7):  # two rotations: n2k.log.1 and n2k.log.2 are ours, n2k.log full
            w.write(_frame(1), float(i))
        assert created_here(tmp_path / "n2k.log.2") is True
        foreign = tmp_path / "n2k.log.1"
        os.replace(foreign, tmp_path / "ours-moved-away")
        foreign.write_bytes(FOREIGN)  # another program's file where the rotation moves next
        with pytest.raises(UnsafeFileError, match=r"n2k\.log\.1: exists and was not created by gyroservice"):
            w.write(_frame(1), 7.0)  # the rotation is refused, the line not written
        assert foreign.read_bytes() == FOREIGN
        assert len(_lines(log)) == 2
    finally:
        w.close()


def test_a_log_not_reopened_after_a_rotation_retries_and_never_crashes(tmp_path, monkeypatch):
    from gyroservice.output import candump

    log = tmp_path / "n2k.log"
    line_bytes = len(b"(0000000001.000000) can0 09F11281#0101010101010101\n")
    real, calls = candump.open_append_owned, []

    def refused_once(*args, **kwargs):
        calls.append(args)
        if len(calls) == 2:  # the first open after the rotation's renames
            raise UnsafeFileError(log, "refused for the test")
        return real(*args, **kwargs)

    monkeypatch.setattr(candump, "open_append_owned", refused_once)
    with CandumpWriter(log, "can0", budget=SizeBudget(2 * line_bytes, 3), append=False) as w:
        w.write(_frame(1), 1.0)
        w.write(_frame(1), 2.0)
        with pytest.raises(UnsafeFileError, match="refused for the test"):
            w.write(_frame(1), 3.0)
        w.flush()  # an OSError the publisher counts, or nothing: never a ValueError on a closed file
        w.write(_frame(1), 4.0)
    assert len(calls) == 3
    assert [ln.split()[0] for ln in _lines(log)] == ["(0000000004.000000)"]
    assert len(_lines(tmp_path / "n2k.log.1")) == 2


def test_check_startup_names_a_foreign_rotated_file(tmp_path):
    from gyroservice.config import load_config
    from gyroservice.daemon.preflight import check_startup
    from tests.test_config import BASE, to_toml, with_

    log = tmp_path / "n2k.log"
    (tmp_path / "n2k.log.2").write_bytes(FOREIGN)
    d = with_(with_(BASE, "output.nmea2000.log", str(log)), "status.socket", str(tmp_path / "s.sock"))
    (tmp_path / "gs.toml").write_text(to_toml(d))
    with pytest.raises(ConfigError) as ei:
        check_startup(load_config(tmp_path / "gs.toml"))
    assert ("output.nmea2000.log", f"{tmp_path}/n2k.log.2: {ei.value.problems[0][1].split(': ', 1)[1]}") == (
        ei.value.problems[0]
    )
    (tmp_path / "gs.toml").write_text(to_toml(with_(d, "output.nmea2000.append", True)))
    check_startup(load_config(tmp_path / "gs.toml"))  # append = true: taken as the log's own
    assert (tmp_path / "n2k.log.2").read_bytes() == FOREIGN


def test_check_startup_refuses_a_foreign_file_as_the_nmea0183_file_output(tmp_path):
    """``[output.nmea0183] url = "file:PATH"`` naming a file gyroservice did not create is a
    start-up refusal naming the key, the file left intact; a file the output created itself
    is taken (a restart appends to its own file)."""
    from gyroservice.config import load_config
    from gyroservice.daemon.preflight import check_startup
    from gyroservice.output.nmea0183_net import FileSink
    from tests.test_config import BASE, to_toml, with_

    out = tmp_path / "heading.nmea"
    out.write_bytes(FOREIGN)
    d = with_(BASE, "status.socket", str(tmp_path / "s.sock"))
    d = with_(with_(d, "output.nmea0183.enabled", True), "output.nmea0183.url", f"file:{out}")
    (tmp_path / "gs.toml").write_text(to_toml(d))
    with pytest.raises(ConfigError) as ei:
        check_startup(load_config(tmp_path / "gs.toml"))
    assert [k for k, _ in ei.value.problems] == ["output.nmea0183.url"]
    assert str(out) in ei.value.problems[0][1]
    assert out.read_bytes() == FOREIGN
    out.unlink()
    FileSink(out).close()  # created (and marked) by the output itself
    check_startup(load_config(tmp_path / "gs.toml"))


# ---------------------------------------------------------------- the recorder
FOREIGN_NAME = "raw-20200101T000000.000000Z.bin"


def _fill(rec: RawRecorder, n_files: int) -> None:
    for _ in range(n_files):
        rec.write(b"x" * rec.max_file_bytes)


def test_recorder_rotation_never_deletes_a_file_it_did_not_create(tmp_path):
    foreign = tmp_path / FOREIGN_NAME
    foreign.write_bytes(b"another unit's recording")
    clock = iter(range(10**6))
    rec = RawRecorder(tmp_path, max_file_mb=0.01, max_files=2, wallclock=lambda: 1.7e9 + next(clock))
    with rec:
        _fill(rec, 5)
    assert foreign.read_bytes() == b"another unit's recording"
    assert len([f for f in rec.files() if f != foreign]) == 2  # the budget holds for ours
    assert rec.stats.files_deleted == 3


def test_recorder_with_adopt_rotates_the_foreign_file_away(tmp_path):
    foreign = tmp_path / FOREIGN_NAME
    foreign.write_bytes(b"handed over")
    clock = iter(range(10**6))
    with RawRecorder(
        tmp_path, max_file_mb=0.01, max_files=2, wallclock=lambda: 1.7e9 + next(clock), adopt=True
    ) as rec:
        _fill(rec, 3)
    assert not foreign.exists()


def test_recorder_files_carry_the_mark(tmp_path):
    from gyroservice.daemon.recorder import foreign_recordings
    from gyroservice.safe_io import CREATED_XATTR

    with RawRecorder(tmp_path, kind="can", prefix="aiding") as rec:
        rec.write_line("(0000000001.000000) can0 123#00")
    (f,) = rec.files()
    assert os.getxattr(f, CREATED_XATTR) == b"recorder"
    assert f.read_text() == "(0000000001.000000) can0 123#00\n"  # the bytes as they were
    foreign = tmp_path / "aiding-20200101T000000.000000Z.log"
    foreign.write_text("theirs\n")
    assert foreign_recordings(tmp_path) == [foreign]  # ours carry the mark, theirs does not


def test_run_refuses_beside_foreign_recordings_unless_append(short_dir):
    rec_dir = short_dir / "rec"
    rec_dir.mkdir()
    foreign = rec_dir / FOREIGN_NAME
    foreign.write_bytes(b"precious")
    cfg = fog_config(
        short_dir,
        str(short_dir / "no-tty"),
        channel=_channel(),
        extra=f'[recorder]\nenabled = true\ndirectory = "{rec_dir}"\n',
    )
    p = _run(cfg, short_dir)
    assert p.proc.returncode == EX_CONFIG, p.stderr
    assert "recorder.directory: " in p.stderr and FOREIGN_NAME in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    cfg.write_text(
        cfg.read_text().replace("enabled = true\ndirectory", "enabled = true\nappend = true\ndirectory")
    )
    p = DaemonProc(cfg, short_dir, name="notify2")
    try:
        st = wait_status(short_dir / "status.sock", lambda s: True, proc=p)
        assert st["pid"] == p.proc.pid
        p.proc.terminate()
        assert p.wait() == 0
    finally:
        p.close()
    assert foreign.read_bytes() == b"precious"  # appended beside, not deleted (the budget is not full)


def test_a_reload_to_a_foreign_log_is_refused_and_the_running_config_kept(tmp_path):
    import asyncio
    import time

    from gyroservice.config import load_config
    from tests.helpers.harness import DaemonThread, write_config

    foreign = tmp_path / "theirs.log"
    foreign.write_bytes(FOREIGN)
    kw = dict(driver="fog100", url="/nonexistent", rate_hz=100.0, channel=_channel(), duration_s=5.0)
    cfg_path = write_config(tmp_path, level="WARNING", n2k_log=str(tmp_path / "ours.log"), **kw)
    daemon = DaemonThread(load_config(cfg_path), status_socket=False)
    svc = daemon.service
    try:
        end = time.monotonic() + 10.0
        while svc.state.loop is None or svc.publisher is None:
            assert time.monotonic() < end, "the daemon did not start"
            time.sleep(0.01)
        write_config(tmp_path, level="WARNING", n2k_log=str(foreign), **kw)  # the same file, edited
        applied = asyncio.run_coroutine_threadsafe(svc.reload(), svc.state.loop).result(10.0)
        assert applied is False
        assert svc.cfg.output.nmea2000.log == str(tmp_path / "ours.log")
        assert daemon.alive and svc.failure is None
    finally:
        assert daemon.stop() == 0
    assert foreign.read_bytes() == FOREIGN


def test_check_config_beside_the_running_daemon_is_not_a_refusal(short_dir, capsys):
    """The daemon of this config holds ``<socket>.lock`` and listens: check-config of the same
    config is fine (a second ``run`` would exit 75, not 78)."""
    from gyroservice import cli
    from gyroservice.daemon.status import StatusPathLock

    path = short_dir / "status.sock"
    lock = StatusPathLock(str(path))
    lock.acquire()
    srv = ForeignServer(path)  # stands for the running daemon's socket
    try:
        cfg = fog_config(short_dir, str(short_dir / "no-tty"), channel=_channel())
        assert cli.main(["check-config", str(cfg)]) == 0, capsys.readouterr().err
        lock.release()  # nobody holds the lock now: the listener is not a gyroservice
        assert cli.main(["check-config", str(cfg)]) == 2
        assert "is a live socket of another program" in capsys.readouterr().err
    finally:
        srv.close()
        lock.release()
