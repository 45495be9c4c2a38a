"""Hostile configs: every one is refused by check-config (and a sample by run) with the
key named, quickly, and never with a traceback.

The cases are a table: ``(id, key, make)`` where ``make(tmp_path)`` writes the config
and returns its path, and ``key`` is what the error must name (a dotted key, followed by
": ", or for a file that cannot be read at all, the file's path and the problem).
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from gyroservice import cli
from gyroservice.config import sensor_profile_dir
from tests.test_config import BASE, to_toml, with_

REPO = Path(__file__).resolve().parent.parent
MIB = 1024 * 1024

NAN, INF = float("nan"), float("inf")
BIG_INT = 9223372036854775807  # the largest TOML integer
MEGA_STRING = "x" * 1_000_000  # still fits the 1 MiB config file cap

NO_IMU_DBC = 'VERSION ""\nBU_: IMU\nBO_ 256 Other: 8 IMU\n SG_ Foo : 0|16@1+ (1,0) [0|65535] "" Vector__XXX\n'


# ---------------------------------------------------------------- case builders
def value(dotted: str, v):
    """BASE with one key set to ``v``."""

    def make(tmp: Path) -> Path:
        return _write(tmp, with_(BASE, dotted, v))

    return make


def V(case_id: str, dotted: str, v) -> tuple:
    """A table row: BASE with ``dotted = v``; the key named is ``dotted`` (or, for a
    one-key table value, that key inside it)."""
    key = f"{dotted}.{next(iter(v))}" if isinstance(v, dict) and len(v) == 1 else dotted
    return case_id, key, value(dotted, v)


def path_value(dotted: str, make_path):
    """BASE with ``dotted`` set to a path made by ``make_path(tmp)`` (a device, FIFO, ...)."""

    def make(tmp: Path) -> Path:
        return _write(tmp, with_(BASE, dotted, str(make_path(tmp))))

    return make


def text(body: str | bytes, name: str = "gs.toml"):
    """A config file with exactly this content."""

    def make(tmp: Path) -> Path:
        p = tmp / name
        (p.write_bytes if isinstance(body, bytes) else p.write_text)(body)
        return p

    return make


def config_at(make_path):
    """The config file itself is a device / FIFO / directory / huge file."""
    return make_path


def _write(tmp: Path, d: dict) -> Path:
    p = tmp / "gs.toml"
    p.write_text(to_toml(d))
    return p


def fifo(tmp: Path, name: str = "fifo") -> Path:
    p = tmp / name
    os.mkfifo(p)
    return p


def a_dir(tmp: Path) -> Path:
    d = tmp / "a-directory"
    d.mkdir()
    return d


def symlink_to(target):
    def make(tmp: Path) -> Path:
        link = tmp / "link"
        link.symlink_to(target(tmp) if callable(target) else target)
        return link

    return make


def regular(name: str, content: bytes = b"x\n"):
    def make(tmp: Path) -> Path:
        p = tmp / name
        p.write_bytes(content)
        return p

    return make


def sparse(name: str, size: int):
    """A file of ``size`` bytes that costs nothing to make (and must not be read)."""

    def make(tmp: Path) -> Path:
        p = tmp / name
        with open(p, "wb") as f:
            f.truncate(size)
        return p

    return make


def under_a_file(tmp: Path) -> Path:
    return regular("plain.txt")(tmp) / "n2k.log"


def profile_with(key: str, v):
    """input.sensor = a copy of the shipped kvh1750 profile with one bad value."""

    def make(tmp: Path) -> Path:
        src = (sensor_profile_dir() / "kvh1750.toml").read_text()  # the built-in, as installed
        lines = [ln for ln in src.splitlines() if not ln.startswith(key + " ")]
        (tmp / "bad-profile.toml").write_text("\n".join(lines) + f"\n{key} = {v}\n")
        return _write(tmp, with_(BASE, "input.sensor", "bad-profile.toml"))

    return make


def dbc(make_file):
    """input.can-imu.dbc = a file made by ``make_file``."""

    def make(tmp: Path) -> Path:
        return _write(tmp, with_(BASE, "input.can-imu", {"dbc": str(make_file(tmp))}))

    return make


def nested_arrays(depth: int) -> str:
    return "x = " + "[" * depth + "]" * depth + "\n"


def nested_tables(depth: int) -> str:
    return "[" + ".".join(["t"] * depth) + "]\n"


# ---------------------------------------------------------------- the table
CFG = "<config>"  # key placeholder: the config file's own path

CASES = [
    # absurd, non-finite, zero, negative numbers
    V("lat-1e300", "site.latitude_deg", 1e300),
    V("lat-nan", "site.latitude_deg", NAN),
    V("lat-inf", "site.latitude_deg", INF),
    V("lat-pole", "site.latitude_deg", 90.0),
    V("lon-minus-inf", "site.longitude_deg", -INF),
    V("height-1e9", "site.height_m", 1e9),
    V("baud-int64", "input.baudrate", BIG_INT),
    V("baud-zero", "input.baudrate", 0),
    V("baud-float", "input.baudrate", 9600.5),
    V("rate-1e300", "input.rate_hz", 1e300),
    V("rate-zero", "input.rate_hz", 0),
    V("rate-negative", "input.rate_hz", -100.0),
    V("rate-nan", "input.rate_hz", NAN),
    V("reconnect-zero", "input.reconnect_initial_s", 0),
    V("reconnect-max-1e12", "input.reconnect_max_s", 1e12),
    V("can-bitrate-int64", "input.can", {"bitrate": BIG_INT}),
    V("kvh-temp-1e9", "input.kvh1750", {"temperature_c": 10**9}),
    V("fog-lsb-1e300", "input.fog100", {"gyro_lsb_rad_s": 1e300}),
    V("fog-mask-negative", "input.fog100", {"status_ok_mask": -1}),
    V("fog-maxgyro-inf", "input.fog100", {"max_gyro_rad_s": INF}),
    V("duration-1e300", "alignment.duration_s", 1e300),
    V("duration-negative", "alignment.duration_s", -1.0),
    V("tf-zero", "alignment.tf_s", 0.0),
    V("realign-1e300", "alignment.realign_interval_s", 1e300),
    V("window-1e12", "stationarity.window_s", 1e12),
    V("maxrate-inf", "stationarity.max_rate_dps", INF),
    V("vibration-zero", "stationarity.max_vibration_mg", 0),
    V("sa-int64", "output.nmea2000.source_address", BIG_INT),
    V("prio-negative", "output.nmea2000.priorities", {"heading": -1}),
    V("n2k-bitrate-zero", "output.nmea2000.bitrate", 0),
    V("n2k-log-mb-1e300", "output.nmea2000.log_max_file_mb", 1e300),
    V("n2k-log-files-zero", "output.nmea2000.log_max_files", 0),
    V("0183-baud-int64", "output.nmea0183.baudrate", BIG_INT),
    V("0183-rate-1e300", "output.nmea0183.rate_hz", 1e300),
    V("rec-mb-nan", "recorder.max_file_mb", NAN),
    V("rec-files-1e18", "recorder.max_files", 10**18),
    # wrong types, huge strings, unknown keys
    V("lat-string", "site.latitude_deg", "45"),
    V("lat-bool", "site.latitude_deg", True),
    V("driver-int", "input.driver", 123),
    V("level-list", "logging.level", ["INFO"]),
    V("site-scalar", "site", 5),
    V("url-1MB", "input.url", MEGA_STRING),
    V("channel-1MB", "output.nmea2000.channel", MEGA_STRING),
    V("sensor-1MB", "input.sensor", MEGA_STRING),
    V("unknown-key", "site.latitude", 45.0),
    ("unknown-table", "evil", value("evil", {"x": 1})),
    # paths that are not what they must be
    V("log-chardev", "output.nmea2000.log", "/dev/null"),
    ("log-fifo", "output.nmea2000.log", path_value("output.nmea2000.log", fifo)),
    ("log-directory", "output.nmea2000.log", path_value("output.nmea2000.log", a_dir)),
    ("log-symlink-dev", "output.nmea2000.log", path_value("output.nmea2000.log", symlink_to("/dev/zero"))),
    (
        "log-symlink-file",
        "output.nmea2000.log",
        path_value("output.nmea2000.log", symlink_to(regular("real.log"))),
    ),
    ("log-under-a-file", "output.nmea2000.log", path_value("output.nmea2000.log", under_a_file)),
    ("recorder-dir-is-file", "recorder.directory", path_value("recorder.directory", regular("plain"))),
    ("dbc-dev-zero", "input.can-imu.dbc", dbc(lambda tmp: "/dev/zero")),
    ("dbc-fifo", "input.can-imu.dbc", dbc(fifo)),
    ("dbc-directory", "input.can-imu.dbc", dbc(a_dir)),
    ("dbc-missing", "input.can-imu.dbc", dbc(lambda tmp: tmp / "nope.dbc")),
    ("dbc-text", "input.can-imu.dbc", dbc(regular("imu.dbc", b"hello, this is not a DBC\n"))),
    ("dbc-binary", "input.can-imu.dbc", dbc(regular("imu.dbc", bytes(range(256)) * 64))),
    ("dbc-empty", "input.can-imu.dbc", dbc(regular("imu.dbc", b""))),
    ("dbc-no-imu-signals", "input.can-imu.dbc", dbc(regular("imu.dbc", NO_IMU_DBC.encode()))),
    ("dbc-20MB", "input.can-imu.dbc", dbc(sparse("imu.dbc", 20 * MIB))),
    V("sensor-dev-zero", "input.sensor", "/dev/zero"),
    ("sensor-directory", "input.sensor", path_value("input.sensor", lambda tmp: str(a_dir(tmp)) + "/")),
    ("profile-rate-1e300", "input.sensor", profile_with("rate_hz", "1e300")),
    ("profile-arw-nan", "input.sensor", profile_with("gyro_arw_dpsh", "nan")),
    ("profile-bias-negative", "input.sensor", profile_with("gyro_bias_sigma_dph", "-1.0")),
    # the config file itself
    ("config-dev-zero", CFG, config_at(lambda tmp: Path("/dev/zero"))),
    ("config-fifo", CFG, config_at(fifo)),
    ("config-directory", CFG, config_at(a_dir)),
    ("config-100MB", CFG, config_at(sparse("gs.toml", 100 * MIB))),
    ("config-symlink-dev", CFG, config_at(symlink_to("/dev/zero"))),
    ("config-missing", CFG, config_at(lambda tmp: tmp / "missing.toml")),
    ("config-binary", CFG, text(bytes(range(256)) * 16)),
    ("config-nul", CFG, text(b'[site]\nlatitude_deg = 45\nname = "a\x00b"\n')),
    ("config-empty", "site", text("")),
    ("config-deep-arrays", CFG, text(nested_arrays(200_000))),
    ("config-deep-tables", "t", text(nested_tables(20_000))),
]

IDS = [c[0] for c in CASES]
assert len(CASES) >= 50 and len(set(IDS)) == len(IDS)


def _named(key: str, cfg_path: Path, err: str) -> bool:
    if key == CFG:
        return err.startswith(f"{cfg_path}: ") or f"\n{cfg_path}: " in err
    return any(line.startswith(f"{key}: ") for line in err.splitlines())


@pytest.mark.parametrize("case_id,key,make", CASES, ids=IDS)
def test_check_config_refuses_with_the_key_named(tmp_path, capsys, case_id, key, make):
    cfg_path = make(tmp_path)
    rc = cli.main(["check-config", str(cfg_path)])
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in out + err
    assert _named(key, cfg_path, err), f"{key!r} not named in:\n{err[:2000]}"
    assert len(err) < 20_000, "the error must not echo a megabyte of input"


# ---------------------------------------------------------------- as users run them
RUN_SAMPLE = [
    "baud-int64",
    "window-1e12",
    "duration-1e300",
    "dbc-text",
    "log-chardev",
    "config-dev-zero",
    "config-fifo",
    "url-1MB",
]
CHECK_SAMPLE = ["rate-1e300", "dbc-binary", "config-100MB", "config-deep-arrays"]


def _address_space_limit() -> None:
    # a regression that reads /dev/zero must fail with MemoryError, not eat the machine
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


def _cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gyroservice", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
        preexec_fn=_address_space_limit,
        check=False,
    )


SAMPLES = [("run", c) for c in RUN_SAMPLE] + [("check-config", c) for c in CHECK_SAMPLE]


@pytest.mark.parametrize("command,case_id", SAMPLES, ids=[f"{a}-{b}" for a, b in SAMPLES])
def test_cli_refuses_with_the_key_named(tmp_path, command, case_id):
    """As users run them: a fresh process, no traceback, the key named. check-config
    exits with its refusal code; run exits non-zero (its code is the supervision's)."""
    _, key, make = CASES[IDS.index(case_id)]
    cfg_path = make(tmp_path)
    r = _cli(*(["run", "--config"] if command == "run" else ["check-config"]), str(cfg_path))
    assert r.returncode != 0 if command == "run" else r.returncode == 2
    assert "Traceback" not in r.stdout + r.stderr
    assert _named(key, cfg_path, r.stderr), r.stderr[:2000]
