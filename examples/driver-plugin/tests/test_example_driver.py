"""The EXIMU driver: known-answer frames, resync, options; and gyroservice using it as an
installed plugin (listed, options validated, frames parsed end to end by the daemon's replay).

Run from this folder after `pip install .`:  python -m pytest -q tests
"""

from __future__ import annotations

import binascii
import json
import math
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gyroservice_driver_example import ExampleImuDriver

from gyroservice.drivers import load_driver, make_driver
from gyroservice.samples import ImuBlock

RATE_HZ = 200.0


def frame(seq, t_us, gyro_counts, accel_counts, status=1):
    """One EXIMU frame built with struct and binascii (not the driver's own code)."""
    body = b"\xe5\x1a" + struct.pack("<BI3i3iB", seq, t_us, *gyro_counts, *accel_counts, status)
    return body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))  # CRC-16/CCITT-FALSE


#: the README's known-answer frame
KNOWN = bytes.fromhex(
    "e5 1a 07 40 42 0f 00 e8 03 00 00 30 f8 ff ff d9 1c 01 00 00 00 00 00 00 00 00 00 c6 5c 6a ff 01 ab 11"
)


def test_known_frame_decodes_to_si():
    assert frame(7, 1_000_000, (1000, -2000, 72921), (0, 0, -9_806_650)) == KNOWN
    d = ExampleImuDriver(RATE_HZ)
    b = d.feed(KNOWN)
    assert len(b) == 1 and b.valid[0]
    np.testing.assert_allclose(b.gyro_rad_s[0], [1e-6, -2e-6, 72.921e-6])
    np.testing.assert_allclose(b.accel_mps2[0], [0.0, 0.0, -9.80665])
    assert b.t_s[0] == pytest.approx(1.0)


def test_flu_axes_become_frd():
    d = ExampleImuDriver(RATE_HZ, {"axes": "FLU"})
    b = d.feed(frame(0, 0, (1, 2, 3), (0, 0, 9_806_650)))
    np.testing.assert_allclose(b.gyro_rad_s[0], [1e-9, -2e-9, -3e-9])
    np.testing.assert_allclose(b.accel_mps2[0], [0.0, 0.0, -9.80665])  # z up -> z down


def test_bad_crc_garbage_and_split_reads():
    good = [frame(i, i * 5000, (i, 0, 0), (0, 0, -9_806_650)) for i in range(6)]
    bad = bytearray(good[2])
    bad[10] ^= 0x40
    stream = b"\x00\xe5junk" + good[0] + good[1] + bytes(bad) + good[3] + good[4] + good[5]
    d = ExampleImuDriver(RATE_HZ)
    out = ImuBlock.concat([d.feed(stream[i : i + 5]) for i in range(0, len(stream), 5)])
    assert out.gyro_rad_s[:, 0].tolist() == pytest.approx([0, 1e-9, 3e-9, 4e-9, 5e-9])
    assert d.stats.rejects["crc"] == 1 and d.stats.gaps == 1 and d.stats.frames_ok == 5


def test_invalid_status_is_flagged_not_dropped():
    d = ExampleImuDriver(RATE_HZ)
    b = d.feed(frame(0, 0, (0, 0, 0), (0, 0, 0), status=0) + frame(1, 5000, (0, 0, 0), (0, 0, 0)))
    assert b.valid.tolist() == [False, True] and d.stats.flags["status_invalid"] == 1


def test_encode_round_trip():
    rng = np.random.default_rng(1)
    t = np.arange(50) / RATE_HZ
    g, a = rng.normal(0, 0.1, (50, 3)), rng.normal(0, 5, (50, 3))
    d = ExampleImuDriver(RATE_HZ, {"axes": "FLU", "gyro_lsb_rad_s": 1e-8})
    b = ExampleImuDriver(RATE_HZ, {"axes": "FLU", "gyro_lsb_rad_s": 1e-8}).feed(
        d.encode(ImuBlock.from_arrays(t, g, a))
    )
    np.testing.assert_allclose(b.gyro_rad_s, g, atol=0.5e-8)
    np.testing.assert_allclose(b.accel_mps2, a, atol=0.5e-6)


def test_unknown_option_refused_when_built_in_code():
    with pytest.raises(ValueError, match="gyro_lsb"):
        ExampleImuDriver(RATE_HZ, {"gyro_lsb": 1e-9})


# ---------------------------------------------------------------- gyroservice sees the plugin
def gyroservice(*args, cwd=None):
    exe = shutil.which("gyroservice") or str(Path(sys.executable).with_name("gyroservice"))
    return subprocess.run([exe, *args], capture_output=True, text=True, cwd=cwd, timeout=300, check=False)


def test_registry_loads_it_from_its_entry_point():
    assert load_driver("example-imu") is ExampleImuDriver
    assert isinstance(make_driver("example-imu", RATE_HZ, {}), ExampleImuDriver)


def test_listed_by_gyroservice_drivers():
    r = gyroservice("drivers", "--json")
    assert r.returncode == 0, r.stderr
    d = {x["name"]: x for x in json.loads(r.stdout)}["example-imu"]
    assert d["kind"] == "stream"
    assert d["distribution"].startswith("gyroservice-driver-example ")
    assert set(d["options_schema"]["properties"]) >= {"gyro_lsb_rad_s", "accel_lsb_mps2", "axes"}
    assert d["options_schema"]["additionalProperties"] is False


CONFIG = """\
[site]
latitude_deg = 45.0
longitude_deg = 7.0

[input]
driver = "example-imu"
transport = "file"
url = "cap.bin"
rate_hz = 200.0
sensor = "kvh1750"

[input.example-imu]
{options}

[alignment]
method = "differential"
duration_s = 60.0

[output.nmea2000]
enabled = false

[status]
socket = "{socket}"

[logging]
level = "WARNING"
"""


def write_config(tmp_path, options):
    p = tmp_path / "gs.toml"
    p.write_text(CONFIG.format(options=options, socket=tmp_path / "status.sock"))
    return p


def test_check_config_validates_its_options(tmp_path):
    ok = gyroservice("check-config", str(write_config(tmp_path, 'axes = "FLU"\ngyro_lsb_rad_s = 1e-8')))
    assert ok.returncode == 0, ok.stderr
    bad = gyroservice("check-config", str(write_config(tmp_path, "gyro_lsb = 1e-8")))
    assert bad.returncode != 0
    assert (
        "input.example-imu.gyro_lsb: unknown key; did you mean 'gyro_lsb_rad_s'?" in bad.stderr + bad.stdout
    )
    rng = gyroservice("check-config", str(write_config(tmp_path, "gyro_lsb_rad_s = 0.5")))
    assert "input.example-imu.gyro_lsb_rad_s: 0.5 rad/s is outside" in rng.stderr + rng.stdout


def test_replay_of_a_capture_aligns(tmp_path):
    """gyroservice simulate writes EXIMU frames (the driver's encoder), gyroservice replay runs
    the daemon pipeline over them: the attitude comes back."""
    sim = gyroservice(
        "simulate",
        "--format",
        "example-imu",
        "--sensor",
        "kvh1750",
        "--no-bias",
        "--lat",
        "45",
        "--roll",
        "1",
        "--pitch",
        "-2",
        "--heading",
        "30",
        "--rate",
        "200",
        "--duration",
        "70",
        "--speed",
        "0",
        "-o",
        str(tmp_path / "cap.bin"),
    )
    assert sim.returncode == 0, sim.stderr
    cap = (tmp_path / "cap.bin").read_bytes()
    cap = cap[: 34 * 100] + b"\xe5\x1a garbage" + cap[34 * 100 :]  # a glitch on the line
    (tmp_path / "cap.bin").write_bytes(cap)
    cfg = write_config(tmp_path, 'axes = "FRD"')
    r = gyroservice("replay", str(tmp_path / "cap.bin"), "-c", str(cfg), "--no-publish")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    # the kvh1750 profile's turn-on bias floor (10.8 deg heading sigma) is above
    # [navigation] degraded_sigma_deg: aligned and published, flagged DEGRADED (THS mode E)
    assert out["state"] in ("ALIGNED", "DEGRADED"), out["state"]
    assert out["state"] == "ALIGNED" or "heading sigma" in out["state_reason"], out["state_reason"]
    assert out["driver"]["frames_ok"] == 14000 and out["driver"]["bytes_skipped"] == 10
    s = out["solution"]
    assert abs(s["roll_deg"] - 1.0) < 0.05 and abs(s["pitch_deg"] + 2.0) < 0.05
    err = (s["heading_deg"] - 30.0 + 180.0) % 360.0 - 180.0
    assert abs(err) < 1.0 and math.isfinite(s["heading_sigma_deg"])
