"""Config loading/validation and sensor profiles (gyroservice.config)."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gyroservice
from gyroservice import config as C  # noqa: N812 - short alias, used throughout
from gyroservice.config import (
    Config,
    ConfigError,
    SensorProfile,
    check_config,
    load_config,
    load_sensor_profile,
    save_sensor_profile,
    sensor_profile_dir,
)
from gyroservice_drivers.can_imu import DEFAULT_DBC

REPO = Path(gyroservice.__file__).resolve().parent.parent
# config/gyroservice.toml and config/sim.toml are examples in the source tree, not package data
EXAMPLE_CONFIGS = pytest.mark.checkout(reason="reads the example configs config/*.toml of the source tree")


# --------------------------------------------------------------------------
# a tiny dict -> TOML writer, so each test states its config as data
# --------------------------------------------------------------------------
def _val(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_val(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    raise TypeError(v)


def _key(k):
    return k if all(c.isalnum() or c in "-_" for c in k) else f'"{k}"'


def to_toml(d, prefix=()):
    lines = []
    tables = []
    for k, v in d.items():
        if isinstance(v, dict) and not k.startswith("inline:"):
            tables.append((k, v))
        else:
            lines.append(f"{_key(k.removeprefix('inline:'))} = {_val(v)}")
    out = "\n".join(lines)
    for k, v in tables:
        name = ".".join(_key(p) for p in prefix + (k,))
        out += f"\n\n[{name}]\n" + to_toml(v, prefix + (k,))
    return out.strip() + "\n"


BASE = {
    "site": {"latitude_deg": 45.0, "longitude_deg": 7.0, "height_m": 10.0},
    "input": {"driver": "kvh1750", "transport": "serial", "url": "/dev/ttyUSB0", "sensor": "kvh1750"},
}


def write(tmp_path: Path, d: dict, name="gs.toml") -> Path:
    p = tmp_path / name
    p.write_text(to_toml(d))
    return p


def with_(d: dict, dotted: str, value) -> dict:
    """Copy of d with d[a][b][c] = value (``value is DELETE`` removes the key)."""
    d = copy.deepcopy(d)
    parts = dotted.split(".")
    cur = d
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    if value is DELETE:
        cur.pop(parts[-1], None)
    else:
        cur[parts[-1]] = value
    return d


DELETE = object()


def errors_of(tmp_path, d) -> str:
    p = write(tmp_path, d)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    return str(ei.value)


# --------------------------------------------------------------------------
# good configs
# --------------------------------------------------------------------------
def test_minimal_config_defaults(tmp_path):
    cfg = load_config(write(tmp_path, BASE))
    assert isinstance(cfg, Config)
    assert cfg.input.baudrate == 921600
    assert cfg.input.rate_hz == 1000.0  # from the kvh1750 profile
    assert cfg.input.reconnect_initial_s == 0.5 and cfg.input.reconnect_max_s == 10.0
    assert cfg.alignment.duration_s == 120.0 and cfg.alignment.tf_s == 0.05
    assert cfg.alignment.coarse == "triad" and cfg.alignment.realign_interval_s is None
    assert cfg.stationarity.max_rate_dps == 0.1 and cfg.stationarity.max_vibration_mg == 1.0
    assert cfg.stationarity.window_s == 1.0
    n2k = cfg.output.nmea2000
    assert (n2k.enabled, n2k.interface, n2k.channel, n2k.bitrate, n2k.source_address) == (
        True,
        "socketcan",
        "can0",
        250000,
        128,
    )
    assert (n2k.priorities.heading, n2k.priorities.rate, n2k.priorities.attitude) == (2, 2, 3)
    assert cfg.output.nmea0183.enabled is False and cfg.output.nmea0183.baudrate == 4800
    assert cfg.output.nmea0183.rate_hz == 5.0  # fits 4800 Bd (test_nmea0183_rate_fits...)
    assert cfg.status.socket == "/run/gyroservice/status.sock"
    assert cfg.logging.level == "INFO" and cfg.logging.format == "json"
    assert cfg.sensor_profile.name == "KVH 1750"
    assert cfg.source_path == (tmp_path / "gs.toml").resolve()


def test_explicit_rate_overrides_profile(tmp_path):
    cfg = load_config(write(tmp_path, with_(BASE, "input.rate_hz", 200)))
    assert cfg.input.rate_hz == 200.0
    assert cfg.sensor_profile.rate_hz == 1000.0


@pytest.mark.parametrize("lat", [89.5, -89.5, 0.0, -77.4])
def test_latitudes_up_to_polar_limit_accepted(tmp_path, lat):
    assert load_config(write(tmp_path, with_(BASE, "site.latitude_deg", lat))).site.latitude_deg == lat


@EXAMPLE_CONFIGS
def test_shipped_field_config():
    cfg = load_config(REPO / "config" / "gyroservice.toml")
    i = cfg.input
    assert (i.driver, i.transport, i.url, i.baudrate) == ("kvh1750", "serial", "/dev/ttyUSB0", 921600)
    assert Path(i.sensor).name == "kvh1750.toml"
    n2k = cfg.output.nmea2000
    assert (n2k.interface, n2k.channel, n2k.bitrate) == ("socketcan", "can0", 250000)
    assert cfg.status.socket.startswith("/run/gyroservice/")
    assert cfg.recorder.directory.startswith("/var/lib/gyroservice")  # the unit's StateDirectory


@EXAMPLE_CONFIGS
def test_shipped_sim_config():
    cfg = load_config(REPO / "config" / "sim.toml")
    assert cfg.input.driver == "fog100"
    assert cfg.input.transport in ("serial", "file")
    assert cfg.output.nmea2000.interface == "virtual"
    assert cfg.status.socket.startswith("/tmp/")
    assert cfg.site.latitude_deg == 45.0
    assert cfg.sensor_profile.name == "GEM FOG100"


@EXAMPLE_CONFIGS
@pytest.mark.parametrize("name", ["gyroservice.toml", "sim.toml"])
def test_check_config_summary(name):
    text = check_config(REPO / "config" / name)
    cfg = load_config(REPO / "config" / name)
    assert text.splitlines()[0].endswith(": OK")
    assert cfg.input.driver in text
    assert cfg.output.nmea2000.interface in text
    assert cfg.status.socket in text


@EXAMPLE_CONFIGS
def test_check_config_warns_when_the_single_position_floor_is_degrees(tmp_path):
    """KVH 1750 (2 deg/h turn-on bias) at 45 deg: ~10.8 deg floor; FOG100 (0.02 deg/h): 0.1 deg."""
    field = check_config(REPO / "config" / "gyroservice.toml")
    warn = [x for x in field.splitlines() if x.startswith("warning:")]
    assert len(warn) == 1 and "10.8 deg" in warn[0] and "two-position" in warn[0]
    assert not [
        x for x in check_config(REPO / "config" / "sim.toml").splitlines() if x.startswith("warning:")
    ]
    d = with_(with_(BASE, "input.sensor", "kvh1750"), "alignment.method", "two-position")
    assert "warning:" not in check_config(write(tmp_path, d))


def test_check_config_raises_on_bad(tmp_path):
    p = write(tmp_path, with_(BASE, "site.latitude_deg", 123))
    with pytest.raises(ConfigError, match=r"site\.latitude_deg"):
        check_config(p)


def test_relative_paths_resolved_against_config_dir(tmp_path, monkeypatch):
    sub = tmp_path / "etc"
    sub.mkdir()
    (sub / "imu.dbc").write_bytes(DEFAULT_DBC.read_bytes())  # check-config parses it
    d = with_(BASE, "input.transport", "file")
    d = with_(d, "input.driver", "fog100")
    d = with_(d, "input.url", "captures/run1.bin")
    d = with_(d, "input.can-imu", {"dbc": "imu.dbc"})
    d = with_(d, "recorder", {"directory": "rec"})
    d = with_(d, "output.nmea2000.log", "logs/n2k.log")
    d = with_(d, "status", {"socket": "run/status.sock"})
    monkeypatch.chdir(tmp_path)  # must not matter
    cfg = load_config(write(sub, d))
    assert cfg.input.url == str(sub / "captures" / "run1.bin")
    assert cfg.input.options_for("can-imu")["dbc"] == str(sub / "imu.dbc")
    assert cfg.recorder.directory == str(sub / "rec")
    assert cfg.output.nmea2000.log == str(sub / "logs" / "n2k.log")
    assert cfg.status.socket == str(sub / "run" / "status.sock")


def test_urls_and_absolute_devices_not_rewritten(tmp_path):
    for url in ("socket://localhost:7000", "loop://", "/dev/pts/7"):
        cfg = load_config(write(tmp_path, with_(BASE, "input.url", url)))
        assert cfg.input.url == url


def test_sensor_profile_by_relative_path_and_local_dir(tmp_path):
    prof = load_sensor_profile("fog100").model_copy(update={"name": "my unit", "rate_hz": 50.0})
    save_sensor_profile(prof, tmp_path / "profiles" / "mine.toml")
    cfg = load_config(write(tmp_path, with_(BASE, "input.sensor", "profiles/mine.toml")))
    assert cfg.sensor_profile.name == "my unit" and cfg.input.rate_hz == 50.0
    # a bare name is looked up in <config dir>/sensors/ before the repo's profiles
    save_sensor_profile(prof.model_copy(update={"name": "local kvh"}), tmp_path / "sensors" / "kvh1750.toml")
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.sensor_profile.name == "local kvh"


def test_driver_options_only_user_set_keys(tmp_path):
    cfg = load_config(write(tmp_path, with_(BASE, "input.kvh1750", {"format": "B"})))
    assert cfg.input.driver_options == {"format": "B"}
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.input.driver_options == {}


def test_fog100_options(tmp_path):
    d = with_(BASE, "input.driver", "fog100")
    d = with_(d, "input.fog100", {"sync": "0xA55A", "endianness": "little", "gyro_lsb_rad_s": 1e-7})
    cfg = load_config(write(tmp_path, d))
    # contract names and the names the fog100 driver reads are both passed on
    assert cfg.input.driver_options == {
        "sync": "0xA55A",
        "endianness": "little",
        "byteorder": "little",
        "gyro_lsb_rad_s": 1e-7,
        "gyro_lsb": 1e-7,
    }
    d = with_(
        d,
        "input.fog100",
        {
            "byteorder": "big",
            "value_type": "float32",
            "crc": "crc32",
            "accel_lsb": 2.0,
            "status_ok_mask": 0x07,
            "sync": [0xAA, 0x55],
        },
    )
    opts = load_config(write(tmp_path, d)).input.driver_options
    assert opts["endianness"] == "big" and opts["accel_lsb_mps2"] == 2.0 and opts["crc"] == "crc32"


def _driver_or_skip(module: str):
    return pytest.importorskip(module, reason=f"{module} not written yet")


def test_options_reach_the_real_drivers(tmp_path):
    """Integration: the dicts built here configure the drivers as intended."""
    from gyroservice.drivers import make_driver

    _driver_or_skip("gyroservice_drivers.fog100")
    d = with_(BASE, "input.driver", "fog100")
    d = with_(
        d,
        "input.fog100",
        {"endianness": "little", "gyro_lsb_rad_s": 1e-7, "accel_lsb_mps2": 1e-5, "sync": "A5 5A"},
    )
    cfg = load_config(write(tmp_path, d))
    drv = make_driver("fog100", cfg.input.rate_hz, cfg.input.driver_options)
    assert drv.byteorder == "little" and drv.gyro_lsb == 1e-7 and drv.accel_lsb == 1e-5
    assert drv.sync == b"\xa5\x5a"
    _driver_or_skip("gyroservice_drivers.kvh1750")
    cfg = load_config(
        write(
            tmp_path,
            with_(BASE, "input.kvh1750", {"format": "B", "gyro_output": "delta", "gyro_unit": "deg"}),
        )
    )
    drv = make_driver("kvh1750", cfg.input.rate_hz, cfg.input.driver_options)
    assert (drv.format, drv.gyro_output, drv.gyro_unit) == ("B", "delta", "deg")


def test_can_transport(tmp_path):
    d = with_(
        BASE,
        "input",
        {
            "driver": "can-imu",
            "transport": "can",
            "sensor": "tactical-mems",
            "can": {"interface": "virtual", "channel": "imu", "bitrate": 1000000},
        },
    )
    cfg = load_config(write(tmp_path, d))
    assert (cfg.input.can.interface, cfg.input.can.channel, cfg.input.can.bitrate) == (
        "virtual",
        "imu",
        1000000,
    )
    assert cfg.input.url is None


def test_third_party_driver_table(tmp_path, monkeypatch):
    """An installed third-party driver's table is validated by its own Options model."""

    from gyroservice.drivers import DriverOptions, StreamDriver, integer

    class AcmeOptions(DriverOptions):
        anything: integer(0, 10) | None = None
        goes: str | None = None

    class Acme(StreamDriver):
        name, Options = "acme", AcmeOptions

        def feed(self, data):  # pragma: no cover - never fed here
            raise NotImplementedError

        def reset(self):  # pragma: no cover
            pass

    real_class = C.inputs._driver_class
    monkeypatch.setattr(C.inputs, "_installed_driver_names", lambda: ["acme", "fog100", "kvh1750"])
    monkeypatch.setattr(C.inputs, "_driver_class", lambda n: Acme if n == "acme" else real_class(n))
    d = with_(BASE, "input.driver", "acme")
    d = with_(d, "input.acme", {"anything": 1, "goes": "here"})
    cfg = load_config(write(tmp_path, d))
    assert cfg.input.driver_options == {"anything": 1, "goes": "here"}
    # its options are checked by name, like a built-in's
    assert "input.acme.anything: 11 is outside 0..10" in errors_of(
        tmp_path, with_(d, "input.acme", {"anything": 11})
    )
    msg = errors_of(tmp_path, with_(d, "input.acme", {"anythin": 1}))
    assert "input.acme.anythin: unknown key; did you mean 'anything'?" in msg
    # a table that is neither a setting nor an installed driver is still an error
    msg = errors_of(tmp_path, with_(d, "input.acmee", {"x": 1}))
    assert "input.acmee: unknown key" in msg


def test_driver_not_validated_when_registry_empty(tmp_path, monkeypatch):
    monkeypatch.setattr(C.inputs, "_installed_driver_names", lambda: [])
    cfg = load_config(write(tmp_path, with_(BASE, "input.driver", "whatever")))
    assert cfg.input.driver == "whatever"


def test_log_level_case_insensitive(tmp_path):
    assert load_config(write(tmp_path, with_(BASE, "logging", {"level": "debug"}))).logging.level == "DEBUG"


# --------------------------------------------------------------------------
# bad configs: every case checks the dotted key is named with the problem
# --------------------------------------------------------------------------
BAD = [
    ("site.latitude_deg", 123, "site.latitude_deg: 123 deg is outside -90..90 deg"),
    ("site.latitude_deg", -91, "site.latitude_deg: -91 deg is outside -90..90 deg"),
    ("site.latitude_deg", 89.9, "site.latitude_deg: gyrocompassing is impossible at the poles"),
    ("site.latitude_deg", -89.6, "site.latitude_deg: gyrocompassing is impossible at the poles"),
    ("site.latitude_deg", "north", "site.latitude_deg: must be a valid number"),
    ("site.latitude_deg", DELETE, "site.latitude_deg: required key is missing"),
    ("site.longitude_deg", 400, "site.longitude_deg: 400 deg is outside -180..360 deg"),
    ("site.longitud_deg", 3, "site.longitud_deg: unknown key; did you mean 'longitude_deg'?"),
    ("input.driver", "kvh175", "input.driver: unknown driver 'kvh175'; did you mean 'kvh1750'?"),
    ("input.driver", DELETE, "input.driver: required key is missing"),
    ("input.transport", "usb", "input.transport: must be 'serial', 'can' or 'file' (got 'usb')"),
    ("input.url", DELETE, "input.url: required when transport = 'serial'"),
    ("input.baudrate", 0, "input.baudrate: 0 bit/s is outside 50..4000000 bit/s"),
    ("input.rate_hz", 0, "input.rate_hz: 0 Hz is outside 1..10000 Hz"),
    ("input.rate_hz", -100, "input.rate_hz: -100 Hz is outside 1..10000 Hz"),
    ("input.sensor", "nope", "input.sensor: no sensor profile named 'nope'"),
    ("input.reconnect_initial_s", 0, "input.reconnect_initial_s: 0 s is outside 0.01..60 s"),
    ("input.reconnect_max_s", 0.1, "input.reconnect_max_s: must be at least reconnect_initial_s"),
    ("input.transport", "can", "input.transport: driver 'kvh1750' decodes a byte stream"),
    ("input.kvh1750", {"format": "C"}, "input.kvh1750.format: must be 'A' or 'B' (got 'C')"),
    ("input.kvh1750", {"gyro_output": "angle"}, "input.kvh1750.gyro_output: must be 'rate' or 'delta'"),
    ("input.kvh1750", {"gyro_unit": "grad"}, "input.kvh1750.gyro_unit: must be 'rad' or 'deg'"),
    ("input.kvh1750", {"formt": "A"}, "input.kvh1750.formt: unknown key; did you mean 'format'?"),
    ("input.kvh1750", "A", "input.kvh1750: must be a table"),
    ("input.fog100", {"sync": "XYZ"}, "input.fog100.sync: must be a hex string"),
    ("input.fog100", {"sync": "A5A"}, "input.fog100.sync: must be a hex string"),
    ("input.fog100", {"endianness": "middle"}, "input.fog100.endianness: must be 'big' or 'little'"),
    ("input.fog100", {"byteorder": "middle"}, "input.fog100.byteorder: must be 'big' or 'little'"),
    (
        "input.fog100",
        {"byteorder": "big", "endianness": "little"},
        "input.fog100.byteorder: conflicts with endianness",
    ),
    ("input.fog100", {"crc": "crc8"}, "input.fog100.crc: must be 'crc16' or 'crc32'"),
    ("input.fog100", {"value_type": "int16"}, "input.fog100.value_type: must be 'int32' or 'float32'"),
    ("input.fog100", {"status_ok_mask": 256}, "input.fog100.status_ok_mask: 256 is outside 0..255"),
    ("input.fog100", {"sync": [1, 300]}, "input.fog100.sync"),
    (
        "input.fog100",
        {"max_gyro_rad_s": 0},
        "input.fog100.max_gyro_rad_s: 0 rad/s is outside 0.001..1000 rad/s",
    ),
    (
        "input.fog100",
        {"gyro_lsb_rad_s": -1.0},
        "input.fog100.gyro_lsb_rad_s: -1 rad/s is outside 1e-12..1 rad/s",
    ),
    (
        "input.fog100",
        {"accel_lsb_mps2": 0},
        "input.fog100.accel_lsb_mps2: 0 m/s^2 is outside 1e-12..10 m/s^2",
    ),
    ("input.can-imu", {"dbc": "nope.dbc"}, "input.can-imu.dbc: /"),
    ("input.can-imu", {"dbx": "a.dbc"}, "input.can-imu.dbx: unknown key; did you mean 'dbc'?"),
    ("input.can-imu", {"gyro_signals": ["GX", "GY"]}, "input.can-imu.gyro_signals: must name 3 signals"),
    ("input.csv", {"max_accel_g": -1}, "input.csv.max_accel_g: -1 g is outside 0.001..1000 g"),
    ("input.csv", {"delimiter": ";"}, "input.csv.delimiter: unknown key"),
    ("input.can_imu", {"dbc": "a.dbc"}, "input.can_imu: unknown key; did you mean 'can-imu'?"),
    (
        "input.can",
        {"interface": "sockecan"},
        "input.can.interface: unknown python-can interface 'sockecan'; did you mean 'socketcan'?",
    ),
    ("input.can", {"bitrate": -1}, "input.can.bitrate: -1 bit/s is outside 10000..1000000 bit/s"),
    ("input.baudrat", 9600, "input.baudrat: unknown key; did you mean 'baudrate'?"),
    (
        "alignment.method",
        "best",
        "alignment.method: must be 'auto', 'coarse', 'coarse-direct', 'differential', "
        "'fine', 'sway' or 'two-position' (got 'best')",
    ),
    ("alignment.duration_s", 0, "alignment.duration_s: 0 s is outside 1..86400 s"),
    ("alignment.tf_s", -0.05, "alignment.tf_s: -0.05 s is outside 0.0001..3600 s"),
    ("alignment.tf_s", 200, "alignment.tf_s: must be shorter than duration_s (120) (got 200)"),
    ("alignment.coarse", "svd", "alignment.coarse: must be 'triad' or 'direct' (got 'svd')"),
    ("alignment.realign_interval_s", -5, "alignment.realign_interval_s: -5 s is outside 10..2592000 s"),
    ("stationarity.max_rate_dps", 0, "stationarity.max_rate_dps: 0 deg/s is outside 0.0001..100 deg/s"),
    ("stationarity.max_vibration_mg", -1, "stationarity.max_vibration_mg: -1 mg is outside 0.001..1000 mg"),
    ("stationarity.window_s", 0, "stationarity.window_s: 0 s is outside 0.01..60 s"),
    ("stationarity.window", 1, "stationarity.window: unknown key; did you mean 'window_s'?"),
    ("output.nmea2000.source_address", 254, "output.nmea2000.source_address: 254 is outside 0..253"),
    ("output.nmea2000.source_address", -1, "output.nmea2000.source_address: -1 is outside 0..253"),
    ("output.nmea2000.bitrate", 500000, "output.nmea2000.bitrate: must be 250000"),
    ("output.nmea2000.interface", "sockcan", "output.nmea2000.interface: unknown python-can interface"),
    ("output.nmea2000.priorities", {"heading": 8}, "output.nmea2000.priorities.heading: 8 is outside 0..7"),
    ("output.nmea2000.priorities", {"yaw": 2}, "output.nmea2000.priorities.yaw: unknown key"),
    ("output.nmea2000.enabled", "maybe", "output.nmea2000.enabled: must be a valid boolean"),
    ("output.nmea0183.rate_hz", 55, "output.nmea0183.rate_hz: 55 Hz is outside 1..50 Hz"),
    ("output.nmea0183.rate_hz", 0.5, "output.nmea0183.rate_hz: 0.5 Hz is outside 1..50 Hz"),
    (
        "output.nmea0183.rate_hz",
        10,
        "output.nmea0183.rate_hz: 10 Hz of THS+HDT+ROT (580 bit a cycle) needs "
        "5800 bit/s, more than baudrate = 4800; use rate_hz <= 8",
    ),
    ("output.nmea0183.enabled", True, "output.nmea0183.url: required when enabled = true"),
    ("output.nmea0183.talker", "he", "output.nmea0183.talker: must be two upper-case letters"),
    ("output.nmea0813", {"enabled": False}, "output.nmea0813: unknown key; did you mean 'nmea0183'?"),
    ("status.socket", "/tmp/" + "x" * 120, "status.socket: unix socket path is longer than 107 bytes"),
    ("status.path", "/tmp/s.sock", "status.path: unknown key"),
    ("recorder.max_files", 0, "recorder.max_files: 0 is outside 1..10000"),
    ("recorder.max_file_mb", 0, "recorder.max_file_mb: 0 MiB is outside 0.01..4096 MiB"),
    ("logging.level", "loud", "logging.level: must be 'DEBUG', 'INFO', 'WARNING', 'ERROR' or 'CRITICAL'"),
    ("logging.format", "xml", "logging.format: must be 'json' or 'text' (got 'xml')"),
    ("bogus", {"x": 1}, "bogus: unknown key"),
    ("site", DELETE, "site: required key is missing"),
]


def test_nmea0183_rate_fits_a_fast_line(tmp_path):
    d = with_(with_(BASE, "output.nmea0183.baudrate", 38400), "output.nmea0183.rate_hz", 20)
    assert load_config(write(tmp_path, d)).output.nmea0183.rate_hz == 20


@pytest.mark.parametrize("dotted,value,expected", BAD, ids=[f"{b[0]}={b[1]!r}"[:60] for b in BAD])
def test_bad_key_named_in_message(tmp_path, dotted, value, expected):
    msg = errors_of(tmp_path, with_(BASE, dotted, value))
    lines = msg.splitlines()
    assert lines[0].startswith(str(tmp_path / "gs.toml")), msg
    assert any(line.startswith(expected) for line in lines[1:]), (
        f"expected line starting {expected!r} in:\n{msg}"
    )


def test_scalar_where_table_expected(tmp_path):
    p = tmp_path / "gs.toml"
    p.write_text('site = 5\n[input]\ndriver = "kvh1750"\nurl = "/dev/ttyUSB0"\n')
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert "site: must be a table" in str(ei.value)


def test_every_problem_reported_one_per_line(tmp_path):
    d = with_(BASE, "site.latitude_deg", 123)
    d = with_(d, "input.kvh1750", {"format": "B2"})
    d = with_(d, "output.nmea2000.source_address", 300)
    d = with_(d, "logging", {"fromat": "json"})
    with pytest.raises(ConfigError) as ei:
        load_config(write(tmp_path, d))
    err = ei.value
    lines = str(err).splitlines()
    assert lines[0].endswith("4 problems")
    assert sorted(p for p, _ in err.problems) == sorted(
        ["site.latitude_deg", "input.kvh1750.format", "output.nmea2000.source_address", "logging.fromat"]
    )
    assert len(lines) == 5
    assert err.path == tmp_path / "gs.toml"


def test_toml_syntax_error_names_file_and_line(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[site]\nlatitude_deg = 45.0\nlongitude_deg = 7 7\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    assert str(p) in msg and "line 3" in msg and "TOML syntax error" in msg


def test_missing_file(tmp_path):
    p = tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str(p) in str(ei.value) and "no such file" in str(ei.value)


def test_config_error_is_exception():
    assert issubclass(ConfigError, Exception)


# --------------------------------------------------------------------------
# sensor profiles
# --------------------------------------------------------------------------
def test_shipped_profiles():
    fog = load_sensor_profile("fog100")
    assert (fog.rate_hz, fog.gyro_bias_sigma_dph, fog.accel_bias_sigma_ug) == (100.0, 0.02, 50.0)
    assert (fog.gyro_arw_dpsh, fog.gyro_bias_instability_dph) == (0.001, 0.005)
    # 10 ug/sqrt(Hz) expressed in m/s/sqrt(h)
    assert fog.accel_vrw_mpsph == pytest.approx(10e-6 * 9.80665 * 60, rel=1e-3)
    tac = load_sensor_profile("tactical-mems")
    assert (tac.rate_hz, tac.gyro_bias_sigma_dph, tac.gyro_arw_dpsh) == (200.0, 1.0, 0.15)
    assert (tac.accel_bias_sigma_ug, tac.accel_vrw_mpsph) == (1000.0, 0.05)
    kvh = load_sensor_profile("kvh1750")
    assert (kvh.rate_hz, kvh.gyro_bias_instability_dph, kvh.gyro_arw_dpsh) == (1000.0, 0.05, 0.012)
    assert kvh.accel_bias_instability_ug == 50.0
    # datasheet 0.12 mg/sqrt(Hz) is a density: m/s^2/sqrt(Hz) == m/s/sqrt(s)
    assert kvh.accel_vrw_mps_sqrt_s == pytest.approx(0.12e-3 * 9.80665, rel=1e-3)


def test_fog100_file_says_noise_is_assumed():
    text = (sensor_profile_dir() / "fog100.toml").read_text()  # the built-in, as installed
    assert "ASSUMED" in text


def test_si_properties():
    p = SensorProfile(
        name="x",
        rate_hz=100,
        gyro_bias_sigma_dph=math.degrees(1e-3) * 3600,
        gyro_arw_dpsh=60.0,
        gyro_bias_instability_dph=0.0,
        accel_bias_sigma_ug=1e6,
        accel_vrw_mpsph=60.0,
        accel_bias_instability_ug=0.0,
    )
    assert p.gyro_bias_sigma_rad_s == pytest.approx(1e-3)
    assert p.gyro_arw_rad_sqrt_s == pytest.approx(math.radians(1.0))
    assert p.accel_vrw_mps_sqrt_s == pytest.approx(1.0)
    assert p.accel_bias_sigma_mps2 == pytest.approx(9.80665)


def test_profile_lookup_by_path_and_errors(tmp_path):
    p = save_sensor_profile(load_sensor_profile("fog100"), tmp_path / "a.toml")
    assert load_sensor_profile(p).name == "GEM FOG100"
    assert load_sensor_profile(str(p)).name == "GEM FOG100"
    with pytest.raises(ConfigError, match=r"no sensor profile named 'nosuch'.*known: .*fog100"):
        load_sensor_profile("nosuch")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\nrate_hz = -1\ngyro_arw_dpsh = 0.1\n')
    with pytest.raises(ConfigError) as ei:
        load_sensor_profile(bad)
    msg = str(ei.value)
    assert "rate_hz: -1 Hz is outside 1..10000 Hz" in msg
    assert "gyro_bias_sigma_dph: required key is missing" in msg
    bad.write_text(p.read_text() + "gyro_arw = 1.0\n")
    with pytest.raises(ConfigError, match="gyro_arw: unknown key; did you mean 'gyro_arw_dpsh'"):
        load_sensor_profile(bad)


def test_missing_profile_path(tmp_path):
    msg = errors_of(tmp_path, with_(BASE, "input.sensor", "missing/profile.toml"))
    assert f"input.sensor: {tmp_path / 'missing' / 'profile.toml'}: no such sensor profile file" in msg


def test_bad_profile_reported_under_input_sensor(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n')
    msg = errors_of(tmp_path, with_(BASE, "input.sensor", str(bad)))
    assert any(line.startswith("input.sensor:") and "rate_hz" in line for line in msg.splitlines())


# 0.01..100 lies inside every profile field's range (test_config_ranges.py checks the ranges;
# the turn-on bias sigmas and noise densities must be > 0)
_pos = st.floats(min_value=0.01, max_value=100.0, allow_nan=False, allow_infinity=False)
_opt = st.one_of(st.none(), _pos)


@settings(max_examples=60, deadline=None)
@given(
    name=st.text(st.characters(blacklist_categories=("Cs",)), min_size=1, max_size=40),
    rate=st.floats(min_value=1.0, max_value=1e4, allow_nan=False),
    nums=st.lists(_pos, min_size=6, max_size=6),
    opts=st.lists(_opt, min_size=4, max_size=4),
    notes=st.one_of(st.none(), st.text(st.characters(blacklist_categories=("Cs",)), max_size=80)),
)
def test_profile_round_trip(tmp_path_factory, name, rate, nums, opts, notes):
    keys = [
        "gyro_bias_sigma_dph",
        "gyro_arw_dpsh",
        "gyro_bias_instability_dph",
        "accel_bias_sigma_ug",
        "accel_vrw_mpsph",
        "accel_bias_instability_ug",
    ]
    okeys = [
        "gyro_scale_factor_sigma_ppm",
        "gyro_misalignment_sigma_arcsec",
        "accel_scale_factor_sigma_ppm",
        "accel_misalignment_sigma_arcsec",
    ]
    prof = SensorProfile(
        name=name,
        rate_hz=rate,
        notes=notes,
        **dict(zip(keys, nums, strict=False)),
        **dict(zip(okeys, opts, strict=False)),
    )
    path = tmp_path_factory.mktemp("rt") / "p.toml"
    save_sensor_profile(prof, path)
    assert load_sensor_profile(path) == prof


def test_save_refuses_nothing_silently(tmp_path):
    # shipped profiles survive the round trip too (comments aside)
    for n in ("fog100", "tactical-mems", "kvh1750"):
        prof = load_sensor_profile(n)
        assert load_sensor_profile(save_sensor_profile(prof, tmp_path / f"{n}.toml")) == prof
