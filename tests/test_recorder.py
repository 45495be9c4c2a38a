"""Raw-input recorder: rotation bound, content, candump lines, disk-full behaviour."""

from __future__ import annotations

import logging
import os
import random
import re

import can
import pytest

from gyroservice.daemon import recorder as R  # noqa: N812  (short alias, used throughout)
from gyroservice.daemon.recorder import RawRecorder
from gyroservice.wire.candump import format_line

MB = 1024 * 1024


def disk_usage(d) -> int:
    return sum(p.stat().st_size for p in d.iterdir() if p.is_file())


def test_rotation_bound_and_tail_content(tmp_path):
    max_file_mb, max_files = 0.01, 5  # 10 KiB files, 50 KiB budget
    rec = RawRecorder(tmp_path, max_file_mb=max_file_mb, max_files=max_files)
    budget = rec.budget_bytes
    rng = random.Random(1)
    data = bytearray()
    with rec:
        while len(data) < 10 * budget:
            chunk = rng.randbytes(rng.randint(1, 3000))
            data += chunk
            rec.write(chunk)
            # the bound holds at every moment, not just at the end
            assert len(list(tmp_path.iterdir())) <= max_files
            assert disk_usage(tmp_path) <= budget
    files = rec.files()
    assert len(files) == max_files
    assert all(f.stat().st_size <= rec.max_file_bytes for f in files)
    assert disk_usage(tmp_path) <= budget
    joined = b"".join(f.read_bytes() for f in files)
    assert len(joined) > budget - rec.max_file_bytes
    assert bytes(data).endswith(joined)
    assert rec.stats.files_deleted == rec.stats.files_opened - max_files
    assert rec.stats.bytes_written == len(data)
    assert rec.stats.write_errors == 0


def test_file_names_utc_start_time_and_order(tmp_path):
    t = [1_700_000_000.0]
    rec = RawRecorder(tmp_path, max_file_mb=1 / MB * 10, max_files=100, wallclock=lambda: t[0])
    for _ in range(5):
        rec.write(b"0123456789")  # exactly one file each
    rec.close()
    names = [f.name for f in rec.files()]
    assert len(names) == 5
    assert names[0] == "raw-20231114T221320.000000Z.bin"  # 1.7e9 s in UTC
    assert names == sorted(names) and len(set(names)) == 5  # same clock: still unique and ordered
    for n in names:
        assert re.fullmatch(r"raw-\d{8}T\d{6}\.\d{6}Z\.bin", n)


def test_clock_step_back_keeps_order(tmp_path):
    t = [1_700_000_000.0]
    rec = RawRecorder(tmp_path, max_file_mb=10 / MB, max_files=10, wallclock=lambda: t[0])
    rec.write(b"a" * 10)
    t[0] -= 3600
    rec.write(b"b" * 10)
    rec.close()
    assert [f.read_bytes() for f in rec.files()] == [b"a" * 10, b"b" * 10]


def test_old_runs_count_toward_budget(tmp_path):
    for _run in range(3):
        with RawRecorder(tmp_path, max_file_mb=100 / MB, max_files=4) as rec:
            for _ in range(3):
                rec.write(b"x" * 100)
    assert len(list(tmp_path.iterdir())) == 4
    # unrelated files are never touched
    (tmp_path / "notes.txt").write_text("keep")
    with RawRecorder(tmp_path, max_file_mb=100 / MB, max_files=2) as rec:
        rec.write(b"y" * 300)
    assert (tmp_path / "notes.txt").read_text() == "keep"
    assert len(rec.files()) == 2


def test_flush_policy_no_fsync_per_write(tmp_path, monkeypatch):
    syncs = []
    real = os.fsync
    monkeypatch.setattr(R.os, "fsync", lambda fd: (syncs.append(fd), real(fd)))
    now = [0.0]
    rec = RawRecorder(tmp_path, max_file_mb=1, max_files=2, flush_interval_s=1.0, clock=lambda: now[0])
    for _ in range(1000):
        rec.write(b"abc")
    assert syncs == []
    path = rec.current_path
    assert path.stat().st_size == 0  # still buffered: no flush per write
    now[0] = 1.5
    rec.write(b"abc")  # interval elapsed: flushed, not fsynced
    assert path.stat().st_size == 3003 and syncs == []
    rec.close()
    assert len(syncs) == 1  # once on close


def test_candump_lines(tmp_path):
    msgs = [
        can.Message(
            timestamp=1700000000.5,
            arbitration_id=0x09F11380,
            is_extended_id=True,
            data=bytes.fromhex("ff1234"),
        ),
        can.Message(timestamp=1.25, arbitration_id=0x123, is_extended_id=False, data=b"\xde\xad"),
        can.Message(timestamp=2.0, arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=4),
        can.Message(
            timestamp=3.0,
            arbitration_id=0x10,
            is_extended_id=False,
            is_fd=True,
            bitrate_switch=True,
            data=bytes(range(12)),
        ),
    ]
    assert format_line(msgs[0], "can0") == "(1700000000.500000) can0 09F11380#FF1234"
    assert format_line(msgs[1], "vcan0") == "(0000000001.250000) vcan0 123#DEAD"
    assert format_line(msgs[2], "can0") == "(0000000002.000000) can0 7FF#R4"
    assert format_line(msgs[3], "can0") == "(0000000003.000000) can0 010##1000102030405060708090A0B"
    with RawRecorder(tmp_path, kind="can", channel="can0") as rec:
        rec.write_can(msgs[0])
        rec.write_can(msgs[1:2])
    (f,) = rec.files()
    assert f.suffix == ".log"
    assert f.read_text().splitlines() == [format_line(m, "can0") for m in msgs[:2]]
    # python-can reads the files back
    back = list(can.CanutilsLogReader(str(f)))
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [
        (0x09F11380, b"\xff\x12\x34"),
        (0x123, b"\xde\xad"),
    ]


def test_can_lines_never_split_and_bounded(tmp_path):
    rec = RawRecorder(tmp_path, kind="can", max_file_mb=2000 / MB, max_files=3)
    lines = []
    for i in range(2000):
        m = can.Message(timestamp=i * 0.01, arbitration_id=0x09F11380 + i % 7, data=bytes([i % 256] * 8))
        lines.append(format_line(m, "can0"))
        rec.write_can(m)
    rec.close()
    files = rec.files()
    assert len(files) == 3 and disk_usage(tmp_path) <= rec.budget_bytes
    got = []
    for f in files:
        text = f.read_text()
        assert text.endswith("\n") and len(text) <= 2000
        got += text.splitlines()
    assert got == lines[-len(got) :]


def test_disk_full_never_raises(tmp_path, monkeypatch, caplog):
    real_open = open

    def full_open(path, mode="r", buffering=-1):
        real_open(path, mode).close()  # the file appears, as on a real disk
        return real_open("/dev/full", "wb", buffering=0)  # every write: ENOSPC

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this machine")
    monkeypatch.setattr(R, "open", full_open, raising=False)
    now = [0.0]
    rec = RawRecorder(tmp_path, max_file_mb=1, max_files=3, clock=lambda: now[0], retry_after_s=5.0)
    with caplog.at_level(logging.ERROR, logger=R.__name__):
        for _ in range(100):
            rec.write(b"z" * 100)  # must not raise
        rec.write_line("(1.0) can0 123#AB")
    assert rec.stats.write_errors == 1  # then backing off: no retry storm
    assert rec.stats.bytes_dropped == 100 * 100 + len("(1.0) can0 123#AB\n")
    assert sum("ENOSPC" in r.getMessage() for r in caplog.records) == 1
    now[0] = 6.0  # after the back-off it tries again (and fails again, counted)
    rec.write(b"z")
    assert rec.stats.write_errors == 2
    rec.close()


def test_directory_unwritable_never_raises(tmp_path):
    blocker = tmp_path / "file-not-dir"
    blocker.write_text("")
    rec = RawRecorder(blocker / "sub", max_file_mb=1, max_files=2)
    rec.write(b"abc")
    rec.close()
    assert rec.stats.write_errors == 1 and rec.stats.bytes_dropped == 3


def test_write_after_close_ignored(tmp_path):
    rec = RawRecorder(tmp_path)
    rec.write(b"a")
    rec.close()
    rec.write(b"b")
    rec.close()
    assert [f.read_bytes() for f in rec.files()] == [b"a"]


def test_from_config(tmp_path):
    from gyroservice.config import RecorderConfig

    assert R.recorder_from_config(RecorderConfig(enabled=False), "stream") is None
    rec = R.recorder_from_config(
        RecorderConfig(enabled=True, directory=str(tmp_path), max_file_mb=2, max_files=3),
        "can",
        channel="vcan0",
    )
    assert (
        rec.max_file_bytes == 2 * MB and rec.max_files == 3 and rec.kind == "can" and rec.channel == "vcan0"
    )
    rec.close()
