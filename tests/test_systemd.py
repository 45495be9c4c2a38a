"""systemd/ files: `systemd-analyze verify` on the service unit, and the can0 .network file."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import gyroservice

REPO = Path(gyroservice.__file__).resolve().parent.parent
# systemd/ is installed from the source tree (docs/configuration.md), not shipped in the wheel
pytestmark = pytest.mark.checkout(reason="reads systemd/ and config/ of the source tree")
UNIT = REPO / "systemd" / "gyroservice.service"
NETWORK = REPO / "systemd" / "80-can0.network"
INSTALLED_EXEC = "/usr/local/bin/gyroservice"

SYSTEMD_ANALYZE = shutil.which("systemd-analyze") or (
    "/usr/bin/systemd-analyze" if Path("/usr/bin/systemd-analyze").exists() else None
)
needs_analyze = pytest.mark.skipif(SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed on this machine")


def parse_systemd(path: Path) -> configparser.ConfigParser:
    """systemd INI files allow repeated keys (values accumulate): keep the last for checks."""
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",),
                                   comment_prefixes=("#", ";"), inline_comment_prefixes=None)
    cp.optionxform = str  # keys are case-sensitive
    cp.read_string(path.read_text())
    return cp


def venv_script() -> Path:
    """The console script of this checkout (same bin directory as the running python)."""
    p = Path(sys.executable).parent / "gyroservice"
    if not p.exists():
        found = shutil.which("gyroservice")
        if found is None:
            pytest.fail("gyroservice console script not found: is the package installed (pip install -e .)?")
        p = Path(found)
    return p


def verify(unit_text: str, tmp_path: Path) -> subprocess.CompletedProcess:
    # the file name must end in .service for systemd-analyze to load it as a unit
    unit = tmp_path / "gyroservice.service"
    unit.write_text(unit_text)
    return subprocess.run([SYSTEMD_ANALYZE, "verify", "--man=no", str(unit)],
                          capture_output=True, text=True, timeout=60)


def unit_text_for_verify() -> str:
    """The shipped unit with ExecStart's binary pointed at this venv's console script.

    `systemd-analyze verify` checks that the ExecStart binary exists and is
    executable; the shipped path (/usr/local/bin/gyroservice, where the install
    instructions put it) does not exist on a development machine. Only that path
    is rewritten; every other line is verified as shipped.
    """
    text = UNIT.read_text()
    assert text.count(INSTALLED_EXEC + " ") >= 1, "ExecStart path changed: update INSTALLED_EXEC and the docs"
    return text.replace(INSTALLED_EXEC + " ", f"{venv_script()} ")


@needs_analyze
def test_unit_verifies_clean(tmp_path):
    res = verify(unit_text_for_verify(), tmp_path)
    assert res.stderr.strip() == "", res.stderr
    assert res.returncode == 0


@needs_analyze
def test_verify_harness_catches_problems(tmp_path):
    """The check above can fail: a misspelt key and a missing binary both produce stderr."""
    text = unit_text_for_verify().replace("WatchdogSec=", "WatchdgSec=", 1)
    assert "WatchdgSec" in verify(text, tmp_path).stderr
    if not Path(INSTALLED_EXEC).exists():
        # which is why unit_text_for_verify() rewrites ExecStart
        assert "is not executable" in verify(UNIT.read_text(), tmp_path).stderr


def test_unit_contract():
    cp = parse_systemd(UNIT)
    s = cp["Service"]
    assert s["Type"] == "notify" and s["NotifyAccess"] == "main"
    assert s["ExecStart"].split()[:2] == [INSTALLED_EXEC, "run"]
    assert "--config /etc/gyroservice/gyroservice.toml" in s["ExecStart"]
    assert s["WatchdogSec"] == "10"
    assert s["Restart"] == "on-failure" and "RestartSec" in s
    assert s["DynamicUser"] == "yes" and s["RuntimeDirectory"] == "gyroservice"
    assert s["StateDirectory"] == "gyroservice"
    assert "dialout" in s["SupplementaryGroups"].split()
    assert s["DevicePolicy"] == "closed" and s["DeviceAllow"] == "/dev/ttyUSB0 rw"
    assert s["ProtectSystem"] == "strict" and s["ProtectHome"] == "yes"
    assert s["NoNewPrivileges"] == "yes" and s["PrivateTmp"] == "yes"
    assert set(s["RestrictAddressFamilies"].split()) == {"AF_UNIX", "AF_CAN", "AF_NETLINK"}
    assert s["CapabilityBoundingSet"] == ""
    assert s["KillSignal"] == "SIGTERM" and s["TimeoutStopSec"] == "5"
    assert "PrivateDevices" not in s  # would hide the serial port
    u = cp["Unit"]
    assert "sys-subsystem-net-devices-can0.device" in u["After"].split()
    assert "sys-subsystem-net-devices-can0.device" in u["Wants"].split()


def test_status_socket_matches_runtime_directory():
    from gyroservice.config import load_config

    cfg = load_config(REPO / "config" / "gyroservice.toml")
    runtime_dir = parse_systemd(UNIT)["Service"]["RuntimeDirectory"]
    assert Path(cfg.status.socket).parent == Path("/run") / runtime_dir
    state_dir = parse_systemd(UNIT)["Service"]["StateDirectory"]
    assert Path(cfg.recorder.directory).is_relative_to(Path("/var/lib") / state_dir)


def _bitrate_bps(value: str) -> int:
    v = value.strip()
    mult = {"K": 1000, "M": 1000 ** 2, "G": 1000 ** 3}.get(v[-1:].upper(), 1)
    return int(float(v[:-1] if mult != 1 else v) * mult)


def test_can_network_file():
    cp = parse_systemd(NETWORK)
    assert cp["Match"]["Name"] == "can0"
    assert cp["CAN"]["BitRate"] == "250K"
    assert _bitrate_bps(cp["CAN"]["BitRate"]) == 250000
    assert cp["CAN"]["RestartSec"] == "100ms"
    assert NETWORK.name.endswith(".network")


def test_network_bitrate_matches_nmea2000_config():
    from gyroservice.config import load_config

    cfg = load_config(REPO / "config" / "gyroservice.toml")
    assert _bitrate_bps(parse_systemd(NETWORK)["CAN"]["BitRate"]) == cfg.output.nmea2000.bitrate
    assert parse_systemd(NETWORK)["Match"]["Name"] == cfg.output.nmea2000.channel
