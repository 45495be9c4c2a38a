"""Safe paths: the candump log goes only to regular files and stays within its budget;
replay and the CSV reader read bounded lines and name what a bad input path is."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from gyroservice import cli
from gyroservice.config import load_config
from gyroservice.daemon import commands
from gyroservice.drivers import make_driver
from gyroservice.earth import Site
from gyroservice.file_rotation import SizeBudget
from gyroservice.io_csv import CsvFormatError, read_csv_blocks
from gyroservice.output import candump as candump_files
from gyroservice.safe_io import UnsafeFileError, capped_lines
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.wire import candump
from tests.helpers.harness import write_config


# ---------------------------------------------------------------- candump log: regular files only
def _fifo(tmp: Path) -> Path:
    os.mkfifo(tmp / "fifo")
    return tmp / "fifo"


def _link_to_file(tmp: Path) -> Path:
    (tmp / "precious").write_text("do not touch\n")
    (tmp / "link").symlink_to(tmp / "precious")
    return tmp / "link"


def _link_to_dev(tmp: Path) -> Path:
    (tmp / "link").symlink_to("/dev/null")
    return tmp / "link"


TARGETS = [
    ("chardev", lambda tmp: Path("/dev/null"), "is a character device"),
    ("fifo", _fifo, "FIFO"),
    ("directory", lambda tmp: tmp, "is a directory"),
    ("symlink-to-file", _link_to_file, "symbolic link"),
    ("symlink-to-device", _link_to_dev, "symbolic link"),
]


@pytest.mark.parametrize("name,make,problem", TARGETS, ids=[t[0] for t in TARGETS])
def test_candump_writer_refuses_what_is_not_a_regular_file(tmp_path, name, make, problem):
    path = make(tmp_path)
    with pytest.raises(UnsafeFileError, match=problem):
        candump_files.CandumpWriter(path, "can0")
    if name == "symlink-to-file":
        assert (tmp_path / "precious").read_text() == "do not touch\n"


def test_candump_log_stays_within_its_budget(tmp_path):
    path = tmp_path / "n2k.log"
    budget = SizeBudget(max_file_bytes=2000, max_files=3)
    with candump_files.CandumpWriter(path, "can0", budget=budget) as w:
        for i in range(5000):
            last = w.write_data(0x09F11223, bytes([i % 256]) * 8, 1.7e9 + i * 0.1)
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["n2k.log", "n2k.log.1", "n2k.log.2"]
    assert sum(f.stat().st_size for f in files) <= budget.budget_bytes
    assert all(f.stat().st_size <= budget.max_file_bytes for f in files)
    assert path.read_text().endswith(last)  # the newest line is in the current file
    # the rotated files hold whole, parsable lines, oldest in the highest number
    older = [candump.parse_line(ln).timestamp for ln in (tmp_path / "n2k.log.2").read_text().splitlines()]
    newer = [candump.parse_line(ln).timestamp for ln in (tmp_path / "n2k.log.1").read_text().splitlines()]
    assert max(older) < min(newer)


def test_recorder_and_candump_share_one_budget_rule():
    from gyroservice.daemon.recorder import RawRecorder

    rec = RawRecorder("/nonexistent-never-opened", max_file_mb=0.5, max_files=3)
    assert rec.budget == SizeBudget.from_mb(0.5, 3) and rec.budget_bytes == 3 * 512 * 1024


# ---------------------------------------------------------------- replay
RATE = 100.0


def _can_config(tmp_path: Path, log: Path, extra_n2k: str = "") -> Path:
    p = write_config(
        tmp_path,
        driver="can-imu",
        url=str(log),
        rate_hz=RATE,
        channel="x",
        duration_s=5.0,
        transport="can",
        level="WARNING",
        extra='[input.can]\ninterface = "virtual"\nchannel = "imu-unused"\n',
    )
    if extra_n2k:
        p.write_text(p.read_text().replace("bitrate = 250000\n", "bitrate = 250000\n" + extra_n2k, 1))
    return p


def _imu_lines(seconds: float) -> list[str]:
    drv = make_driver("can-imu", RATE, {})
    pose = Pose(Site.from_deg(45.0, 7.0, 100.0), 0.01, -0.02, np.radians(123.4))
    return [
        candump.format_line(m, "can0", 1.7e9 + m.timestamp)
        for b in simulate_static(pose, ImuErrors(), RATE, seconds, block_s=1.0)
        for m in drv.encode_can(b)
    ]


def test_replay_skips_and_counts_an_overlong_line(tmp_path, capsys):
    lines = _imu_lines(8.0)
    log = tmp_path / "imu.log"
    half = len(lines) // 2
    log.write_text(
        "\n".join(lines[:half]) + "\n" + "A" * (3 << 20) + "\nnot a frame\n" + "\n".join(lines[half:]) + "\n"
    )
    rc = cli.main(["replay", str(log), "--config", str(_can_config(tmp_path, log)), "--no-publish"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["state"] == "ALIGNED"
    assert res["log_lines_skipped"] == {"too_long": 1, "malformed": 1}
    assert res["samples"] == 800


def test_replay_publishing_rotates_the_n2k_log_within_its_budget(tmp_path):
    lines = _imu_lines(30.0)
    log = tmp_path / "imu.log"
    log.write_text("\n".join(lines) + "\n")
    n2k_log = tmp_path / "out" / "n2k.log"
    cfg = load_config(
        _can_config(tmp_path, log, f'log = "{n2k_log}"\nlog_max_file_mb = 0.01\nlog_max_files = 2\n')
    )
    pipe, pub = commands.replay(cfg, str(log))
    assert pipe.state == "ALIGNED" and pub.frames_sent > 300
    files = sorted(n2k_log.parent.iterdir())
    assert [f.name for f in files] == ["n2k.log", "n2k.log.1"]
    assert sum(f.stat().st_size for f in files) <= 2 * 0.01 * 1024 * 1024


def _replay_err(tmp_path, capsys, log) -> tuple[int, str]:
    good = tmp_path / "good.log"
    good.write_text("\n".join(_imu_lines(1.0)) + "\n")
    rc = cli.main(["replay", str(log), "--config", str(_can_config(tmp_path, good)), "--no-publish"])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, err


BAD_LOGS = [
    ("directory", lambda tmp: tmp, "is a directory"),
    ("fifo", _fifo, "is a FIFO"),
    ("device", lambda tmp: Path("/dev/zero"), "is a character device"),
    ("missing", lambda tmp: tmp / "nope.log", "no such file"),
    (
        "binary",
        lambda tmp: (tmp / "raw.bin").write_bytes(bytes(range(256)) * 8) and tmp / "raw.bin",
        "is binary data, not a candump -L text log",
    ),
]


@pytest.mark.parametrize("name,make,problem", BAD_LOGS, ids=[b[0] for b in BAD_LOGS])
def test_replay_names_the_real_problem(tmp_path, capsys, name, make, problem):
    path = make(tmp_path)
    rc, err = _replay_err(tmp_path, capsys, path)
    assert rc == 2
    assert f"{path}: {problem}" in err


# ---------------------------------------------------------------- bounded lines
def test_capped_lines_bounds_and_marks_long_lines(tmp_path):
    p = tmp_path / "x"
    p.write_bytes(b"short\n" + b"L" * 10_000 + b"\nafter\n" + b"tail-without-newline")
    with open(p, "rb") as f:
        got = list(capped_lines(f, 100))
    assert got == [b"short\n", None, b"after\n", b"tail-without-newline"]


def test_csv_reader_refuses_an_overlong_line(tmp_path):
    p = tmp_path / "imu.csv"
    p.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n" + "1," * 1_000_000 + "\n")
    with pytest.raises(CsvFormatError, match="line 3: longer than 4096 bytes"):
        list(read_csv_blocks(p))


def test_csv_reader_names_a_directory(tmp_path):
    with pytest.raises(CsvFormatError, match="is a directory"):
        list(read_csv_blocks(tmp_path))
