"""gyroservice simulate / align: the CSV contract and the one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from gyroservice.cli import main


def _sim(tmp_path, *extra, name="run.csv"):
    out = tmp_path / name
    assert (
        main(
            [
                "simulate",
                "--lat",
                "45",
                "--heading",
                "123.4",
                "--roll",
                "2",
                "--pitch",
                "-3",
                "--duration",
                "60",
                "--sensor",
                "fog100",
                "-o",
                str(out),
                *extra,
            ]
        )
        == 0
    )
    return out


@pytest.mark.parametrize("method", ["coarse", "coarse-direct", "differential", "fine"])
def test_align_json_contract(tmp_path, capsys, method):
    f = _sim(tmp_path)
    capsys.readouterr()
    assert (
        main(
            [
                "align",
                str(f),
                "--format",
                "csv",
                "--lat",
                "45",
                "--lon",
                "0",
                "--height",
                "0",
                "--method",
                method,
                "--json",
                "--sensor",
                "fog100",
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    for k in ("roll_deg", "pitch_deg", "heading_deg", "heading_sigma_deg", "method", "samples", "duration_s"):
        assert k in d
    assert d["method"] == method and d["samples"] == 6000 and d["duration_s"] == pytest.approx(60.0)
    err = (d["heading_deg"] - 123.4 + 180) % 360 - 180
    assert abs(err) < 4 * d["heading_sigma_deg"]
    if method in ("differential", "fine"):
        assert d["gyro_bias_ned_dph"][1] is None and d["gyro_bias_ned_dph"][0] is not None
        assert d["accel_bias_ned_ug"][:2] == [None, None] and d["accel_bias_ned_ug"][2] is not None


def test_align_duration_uses_the_first_seconds(tmp_path, capsys):
    f = _sim(tmp_path)
    capsys.readouterr()
    assert main(["align", str(f), "--lat", "45", "--method", "coarse", "--duration", "20", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["samples"] == 2000


def _write(tmp_path, text):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


def _rows(n, t0=0.0):
    return "".join(f"{t0 + i * 0.01:.2f},1e-5,2e-5,-3e-5,0.01,0.02,-9.806\n" for i in range(n))


@pytest.mark.parametrize(
    "content,needle",
    [
        ("t,gx,gy,gz,ax,ay\n" + "0,0,0,0,0,0\n", "missing column(s) az"),
        ("t,gx,gy,gz,ax,ay,az\n" + _rows(50) + "0.50,nan,0,0,0,0,-9.8\n", "NaN"),
        ("t,gx,gy,gz,ax,ay,az\n" + _rows(50) + _rows(5, t0=0.2), "time"),
        ("t,gx,gy,gz,ax,ay,az\n" + _rows(3), "too few samples"),
        ("t,gx,gy,gz,ax,ay,az\n" + _rows(20) + "0.20,abc,0,0,0,0,-9.8\n", "line 22"),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, content, needle):
    p = _write(tmp_path, content)
    r = subprocess.run(
        [sys.executable, "-m", "gyroservice", "align", str(p), "--lat", "45", "--method", "coarse"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert needle in r.stderr


def test_moving_data_is_refused(tmp_path):
    f = _sim(tmp_path)
    lines = f.read_text().splitlines()
    out = [lines[0]]
    for i, line in enumerate(lines[1:]):
        v = [float(x) for x in line.split(",")]
        if 3000 <= i < 3200:  # a 2 s turn at 5 deg/s about z
            v[3] += np.radians(5.0)
        out.append(",".join(repr(float(x)) for x in v))
    f.write_text("\n".join(out) + "\n")
    r = subprocess.run(
        [sys.executable, "-m", "gyroservice", "align", str(f), "--lat", "45", "--method", "differential"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2 and "moving" in r.stderr and "rotation" in r.stderr


def test_bad_latitude_and_method(tmp_path):
    f = _sim(tmp_path)
    for args, needle in (
        (["--lat", "95"], "--lat"),
        (["--lat", "45", "--method", "magic"], "unknown method"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "gyroservice", "align", str(f), *args],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 2 and needle in r.stderr


def test_wrong_latitude_is_warned_not_silent(tmp_path):
    f = _sim(tmp_path)
    ok = subprocess.run(
        [sys.executable, "-m", "gyroservice", "align", str(f), "--lat", "45", "--method", "coarse"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert ok.returncode == 0 and "warning" not in ok.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "gyroservice", "align", str(f), "--lat", "20", "--method", "coarse"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 0 and "imply latitude 4" in bad.stderr and "not 20.0" in bad.stderr


def test_a_closed_stdout_pipe_ends_quietly(tmp_path):
    """``gyroservice align F | head -1``: when the reader has gone, no BrokenPipe
    traceback (nor "Exception ignored" at exit); exit 141, what a shell reports for a
    process SIGPIPE ended. Deterministic: the pipe's read end is closed before the child
    writes; then the real pipeline through ``head -1`` (which may or may not close in time)
    gives the first line and nothing on stderr either way."""
    import os
    import shlex

    f = _sim(tmp_path)
    cmd = [sys.executable, "-m", "gyroservice", "align", str(f), "--lat", "45", "--method", "coarse"]
    for extra in ([], ["--json"]):
        r_fd, w_fd = os.pipe()
        os.close(r_fd)
        try:
            r = subprocess.run(
                cmd + extra, stdout=w_fd, stderr=subprocess.PIPE, text=True, timeout=60, check=False
            )
        finally:
            os.close(w_fd)
        assert r.stderr == "" and r.returncode == 141, r.stderr
    r = subprocess.run(
        ["sh", "-c", f"{shlex.join(cmd)} | head -1"], capture_output=True, text=True, timeout=60, check=False
    )
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.startswith("method   coarse") and r.stdout.count("\n") == 1
