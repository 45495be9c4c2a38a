"""Start-up cost: the parser is built from light modules (``gyroservice --help`` imports no
numpy, python-can or entry points), ``replay --out`` never imports python-can, and the
entry points of a group are scanned once per process."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import can.interfaces
import pytest

from gyroservice import drivers, plugins
from gyroservice.config.inputs import BUILTIN_CAN_INTERFACES
from gyroservice.earth import Site
from gyroservice.sim.imu import ImuErrors, Pose, simulate_static

#: what the start-up of a command that does not need them must not import
HEAVY = ("numpy", "can", "pydantic", "importlib.metadata", "matplotlib", "scipy", "cantools")


def _modules_after(code: str) -> dict[str, bool]:
    """Run ``code`` in a fresh interpreter; which of :data:`HEAVY` it imported."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    got: dict[str, bool] = json.loads(r.stdout.splitlines()[-1])
    return got


def test_building_the_parser_imports_nothing_heavy():
    got = _modules_after("from gyroservice.cli.main import build_parser\nbuild_parser()")
    assert not any(got.values()), got


@pytest.mark.parametrize("command", ["simulate", "align", "replay", "run", "drivers", "characterize"])
def test_a_commands_help_imports_nothing_heavy(command):
    code = (
        "import contextlib, io\nfrom gyroservice.cli.main import main\n"
        f"with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        f"    main([{command!r}, '--help'])"
    )
    got = _modules_after(code)
    assert not any(got.values()), got


def test_simulate_format_is_still_checked_against_the_installed_drivers(capsys):
    from gyroservice.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--format", "no-such-driver"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'no-such-driver'" in err
    assert all(repr(n) in err for n in ("kvh1750", "csv"))


def _still_bin(path: Path, seconds: float = 1.0) -> None:
    site = Site.from_deg(45.0, 7.0, 100.0)
    (block,) = list(simulate_static(Pose(site, 0.0, 0.0, 0.5), ImuErrors(), 1000.0, seconds))
    path.write_bytes(drivers.make_driver("kvh1750", 1000.0, {"format": "A"}).encode(block))


@pytest.mark.parametrize("interface", ["socketcan", "virtual"])
def test_replay_to_a_file_imports_no_python_can(tmp_path, interface):
    log, cfg, out = tmp_path / "still.bin", tmp_path / "cfg.toml", tmp_path / "out.log"
    _still_bin(log)
    cfg.write_text(
        '[site]\nlatitude_deg = 45.0\nlongitude_deg = 7.0\n[input]\ndriver = "kvh1750"\ntransport = "file"\n'
        f'url = "{log}"\nrate_hz = 1000.0\nsensor = "kvh1750"\n[input.kvh1750]\nformat = "A"\n'
        f'[output.nmea2000]\nenabled = true\ninterface = "{interface}"\nchannel = "can9"\n'
    )
    code = (
        "import contextlib, io\nfrom gyroservice.cli.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    assert main(['replay', {str(log)!r}, '-c', {str(cfg)!r}, '--out', {str(out)!r}]) in (0, 1)"
    )
    got = _modules_after(code)
    assert got["can"] is False
    assert out.read_text().count(" can9 ") >= 20  # it did publish: 1 s of 127250 + 127251


def test_the_interfaces_taken_without_python_can_are_python_cans():
    assert BUILTIN_CAN_INTERFACES <= can.interfaces.VALID_INTERFACES


def test_a_groups_entry_points_are_scanned_once(monkeypatch):
    real = importlib.metadata.entry_points
    calls = []

    def counting(**kw):
        calls.append(kw)
        return real(**kw)

    monkeypatch.setattr(importlib.metadata, "entry_points", counting)
    for _ in range(5):
        drivers.load_driver("kvh1750")
        drivers.available_drivers()
        drivers.driver_origin("kvh1750")
    assert calls == [{"group": drivers.ENTRY_POINT_GROUP}]


def test_a_new_site_directory_is_a_new_scan(tmp_path, monkeypatch):
    before = {ep.name for ep in plugins.group_entry_points(drivers.ENTRY_POINT_GROUP)}
    info = tmp_path / "extra_imu-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: extra-imu\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[gyroservice.drivers]\nextra = extra_imu:Extra\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    after = {ep.name for ep in plugins.group_entry_points(drivers.ENTRY_POINT_GROUP)}
    assert after - before == {"extra"}
    assert "extra" in drivers.available_drivers()
