"""What a user who runs ``pip install gyroservice`` gets: package data found through the
package (sensor profiles, DBC), the profile lookup order, a daemon that needs none of the
``[analysis]`` packages, and ``gyroservice run`` aligning and publishing from a config that
names no profile directory.

The wheel job (``make test-wheel``, scripts/test-wheel.sh) runs this file against the
installed wheel with ``GYRO_TEST_INSTALLED=1``; :func:`test_suite_tests_the_package_it_claims`
proves that run did not pick up the checkout.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import sysconfig
import textwrap
import threading
import time
import uuid
from importlib.resources import files
from pathlib import Path

import cantools
import numpy as np
import pytest

import gyroservice
import gyroservice_drivers
from gyroservice.config import load_config, load_sensor_profile, profiles, sensor_profile_dir
from gyroservice.errors import ConfigError
from gyroservice_drivers.can_imu import DEFAULT_DBC, CanImuDriver
from tests.helpers.harness import PtyLink, angle_diff_deg, decode_heading, emit_quietly, write_config

BUILTIN_PROFILES = {"fog100", "kvh1750", "tactical-mems"}
PACKAGE_DIR = Path(gyroservice.__file__).resolve().parent
INSTALLED = os.environ.get("GYRO_TEST_INSTALLED") == "1"  # set by scripts/test-wheel.sh


def _inside(path: str | os.PathLike, root: str | os.PathLike) -> bool:
    return Path(path).resolve().is_relative_to(Path(root).resolve())


# ---------------------------------------------------------------- which package is tested
def test_suite_tests_the_package_it_claims():
    """GYRO_TEST_INSTALLED=1: gyroservice and its drivers come from this interpreter's
    site-packages and no checkout is importable; otherwise: from an editable checkout."""
    site = sysconfig.get_paths()["purelib"]
    for mod in (gyroservice, gyroservice_drivers):
        if INSTALLED:
            assert _inside(mod.__file__, site), f"{mod.__name__} imported from {mod.__file__}, not {site}"
        else:
            assert (Path(mod.__file__).resolve().parents[1] / "pyproject.toml").is_file(), mod.__file__
    if INSTALLED:
        # no sys.path entry outside the venv holds a gyroservice package (the checkout's)
        stray = [
            p
            for p in sys.path
            if p and (Path(p) / "gyroservice" / "__init__.py").is_file() and not _inside(p, site)
        ]
        assert stray == []


# ---------------------------------------------------------------- typed (PEP 561)
def test_the_packages_ship_py_typed():
    """``py.typed`` is in gyroservice and gyroservice_drivers as imported (the wheel job runs
    this against the installed wheel): a plugin's type checker reads their annotations
    instead of treating them as untyped."""
    for mod in (gyroservice, gyroservice_drivers):
        assert (Path(mod.__file__).parent / "py.typed").is_file(), f"{mod.__name__}: no py.typed"


@pytest.mark.checkout(reason="type-checks examples/driver-plugin of the source tree")
def test_example_plugin_is_strict_clean_against_the_typed_package(tmp_path):
    """``mypy --strict`` on the example driver plugin, reading gyroservice as a plugin's
    checker does: an installed package with ``py.typed`` (the package folders linked into a
    site directory: an editable install is invisible to mypy). A missing marker fails here
    too (every gyroservice import becomes "missing library stubs or py.typed marker")."""
    site = tmp_path / "site"
    site.mkdir()
    for mod in (gyroservice, gyroservice_drivers):
        (site / mod.__name__).symlink_to(Path(mod.__file__).parent, target_is_directory=True)
    example = Path(__file__).resolve().parents[1] / "examples" / "driver-plugin"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--config-file=",
            "--strict",
            "--cache-dir",
            str(tmp_path / "cache"),
            "--python-executable",
            sys.executable,
            "gyroservice_driver_example.py",
        ],
        cwd=example,
        env=dict(os.environ, PYTHONPATH=str(site)),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )  # the return code is asserted with mypy's report
    assert r.returncode == 0, r.stdout + r.stderr


# ---------------------------------------------------------------- package data
def test_builtin_profiles_and_dbc_are_package_data():
    pkg_data = files("gyroservice").joinpath("data")
    assert sensor_profile_dir() == Path(str(pkg_data / "sensors"))
    assert _inside(sensor_profile_dir(), PACKAGE_DIR) and _inside(DEFAULT_DBC, PACKAGE_DIR)
    assert {p.stem for p in sensor_profile_dir().glob("*.toml")} == BUILTIN_PROFILES
    for name in BUILTIN_PROFILES:
        assert load_sensor_profile(name).rate_hz > 0
    db = cantools.database.load_file(str(DEFAULT_DBC))
    assert {m.name for m in db.messages} == {"IMU_X", "IMU_Y", "IMU_Z"}
    assert CanImuDriver(200.0).dbc_path == DEFAULT_DBC  # no options: the shipped DBC


@pytest.mark.checkout(reason="the config/ symlinks exist only in the source tree")
def test_checkout_config_links_to_the_one_copy():
    """config/sensors and config/can-imu.dbc are symlinks to the package data: one copy."""
    repo = PACKAGE_DIR.parent
    for link, target in (
        (repo / "config" / "sensors", sensor_profile_dir()),
        (repo / "config" / "can-imu.dbc", DEFAULT_DBC),
    ):
        assert link.is_symlink() and link.resolve() == target.resolve(), link


# ---------------------------------------------------------------- lookup order
def _profile(directory: Path, name: str, label: str) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    text = (sensor_profile_dir() / f"{name}.toml").read_text()
    p = directory / f"{name}.toml"
    p.write_text(text.replace('name = "', f'name = "{label} ', 1))
    return p


def _config(directory: Path, sensor: str = "fog100") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    p = directory / "gyroservice.toml"
    p.write_text(
        textwrap.dedent(f"""
        [site]
        latitude_deg = 45.0
        [input]
        driver = "fog100"
        url = "loop://"
        sensor = "{sensor}"
        [output.nmea2000]
        interface = "virtual"
        [status]
        socket = "{directory}/status.sock"
    """)
    )
    return p


@pytest.fixture
def system_dir(tmp_path, monkeypatch) -> Path:
    """Stands in for /etc/gyroservice/sensors (empty, not created)."""
    d = tmp_path / "etc" / "gyroservice" / "sensors"
    monkeypatch.setattr(profiles, "SYSTEM_PROFILE_DIR", d)
    return d


def test_lookup_order_beside_config_then_system_then_builtin(tmp_path, system_dir):
    cfg_dir = tmp_path / "site"
    cfg_path = _config(cfg_dir)
    builtin = load_sensor_profile("fog100").name
    assert load_config(cfg_path).sensor_profile.name == builtin  # nothing installed: the built-in

    sys_file = _profile(system_dir, "fog100", "system")
    cfg = load_config(cfg_path)
    assert Path(cfg.input.sensor) == sys_file.resolve() and cfg.sensor_profile.name.startswith("system ")
    assert load_sensor_profile("fog100").name.startswith("system ")  # no config: /etc, then built-ins

    beside = _profile(cfg_dir / "sensors", "fog100", "beside")
    cfg = load_config(cfg_path)
    assert Path(cfg.input.sensor) == beside.resolve() and cfg.sensor_profile.name.startswith("beside ")

    assert profiles.sensor_profile_dirs(cfg_dir) == [cfg_dir / "sensors", system_dir, sensor_profile_dir()]


def test_a_profile_only_in_the_system_dir_is_found(tmp_path, system_dir):
    _profile(system_dir, "kvh1750", "mine")
    (system_dir / "kvh1750.toml").rename(system_dir / "my-unit.toml")
    assert load_config(_config(tmp_path / "c", "my-unit")).sensor_profile.name.startswith("mine ")


def test_config_in_the_system_dir_lists_it_once(system_dir):
    dirs = profiles.sensor_profile_dirs(system_dir.parent)  # a config file in /etc/gyroservice
    assert dirs == [system_dir, sensor_profile_dir()]


def test_unknown_profile_names_every_place_looked(tmp_path, system_dir):
    with pytest.raises(ConfigError) as ei:
        load_config(_config(tmp_path / "c", "nosuch"))
    msg = str(ei.value)
    for d in (tmp_path / "c" / "sensors", system_dir, sensor_profile_dir()):
        assert str(d) in msg
    assert "known: fog100, kvh1750, tactical-mems" in msg


# ---------------------------------------------------------------- no analysis packages
ANALYSIS_MODULES = ("matplotlib", "tqdm", "allantools")


def _run_without_analysis(code: str, *args: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter where importing any analysis package fails."""
    block = "".join(f"sys.modules[{m!r}] = None; " for m in ANALYSIS_MODULES)  # import raises ImportError
    return subprocess.run(
        [sys.executable, "-c", f"import sys; {block}\n{code}", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd="/",
        check=False,
    )


def test_daemon_commands_need_no_analysis_package(tmp_path):
    cfg = _config(tmp_path)
    code = textwrap.dedent("""
        import gyroservice.daemon.service, gyroservice.daemon.commands, gyroservice_drivers.can_imu
        from gyroservice.cli import main
        rc = main(["check-config", sys.argv[1]])
        assert rc == 0, rc
        for name in ("matplotlib", "tqdm", "allantools"):
            assert sys.modules[name] is None, name
        print("ok")
    """)
    r = _run_without_analysis(code, str(cfg))
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stdout + r.stderr


@pytest.mark.parametrize(
    "argv, needs",
    [
        (["bench", "--quick", "--out", "{tmp}/bench"], "tqdm, matplotlib"),
        (["characterize", "{tmp}/log.csv"], "allantools, matplotlib"),
    ],
)
def test_analysis_commands_name_the_extra(tmp_path, argv, needs):
    argv = [a.format(tmp=tmp_path) for a in argv]
    r = _run_without_analysis("from gyroservice.cli import main; sys.exit(main(sys.argv[1:]))", *argv)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"needs {needs}, from the analysis extra: pip install 'gyroservice[analysis]'" in r.stderr
    assert not (tmp_path / "bench").exists()


# ---------------------------------------------------------------- gyroservice run, as installed
RATE_HZ = 100.0  # the fog100 profile's rate
DURATION_S = 20.0  # alignment window, s of data
SPEED = 20.0
TRUE_DEG = (1.0, -0.5, 212.4)  # roll, pitch, heading
QUANT_DEG = math.degrees(1e-4)  # 127250 heading resolution


def _console_script() -> Path:
    """The ``gyroservice`` entry point installed next to this interpreter (venv bin/)."""
    p = Path(sys.executable).parent / "gyroservice"
    assert p.is_file() and os.access(p, os.X_OK), f"no console script at {p}"
    return p


def _headings(log: Path, decoder) -> list[float | None]:
    from gyroservice.wire import candump

    out = []
    for line in log.read_text().splitlines() if log.exists() else []:
        is_heading, h = decode_heading(candump.parse_line(line), decoder)
        if is_heading:
            out.append(h)
    return out


def test_gyroservice_run_aligns_and_publishes_with_builtin_profile(short_dir):
    """The console script, a config in a fresh directory naming ``sensor = "fog100"`` and no
    profile directory, a simulated FOG100 on a pty: the daemon aligns and the candump log of
    what it sent holds a valid 127250 heading (decoded by the independent nmea2000 package)."""
    decoder = pytest.importorskip("nmea2000.decoder").NMEA2000Decoder()
    from gyroservice.daemon.status import query_status
    from gyroservice.earth import Site
    from gyroservice.sim import ImuErrors, Pose, simulate_static
    from gyroservice.sim.stream import emit

    link = PtyLink(str(short_dir / "ttyFOG"))
    log = short_dir / "n2k.log"
    cfg_path = write_config(
        short_dir,
        driver="fog100",
        url=link.path,
        rate_hz=RATE_HZ,
        channel=f"pkg-{uuid.uuid4().hex[:8]}",
        duration_s=DURATION_S,
        sensor="fog100",
        level="WARNING",
        n2k_log=str(log),
    )
    assert not (short_dir / "sensors").exists()
    cfg = load_config(cfg_path)  # as the daemon will: the built-in unless this machine has an /etc one
    system = profiles.SYSTEM_PROFILE_DIR / "fog100.toml"
    assert (
        Path(cfg.input.sensor)
        == (system if system.is_file() else sensor_profile_dir() / "fog100.toml").resolve()
    )

    proc = subprocess.Popen(
        [str(_console_script()), "run", "--config", str(cfg_path)],
        cwd=short_dir,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    stop = threading.Event()
    pose = Pose(Site.from_deg(45.0, 7.0, 100.0), *np.radians(TRUE_DEG))
    blocks = simulate_static(
        pose, ImuErrors.from_profile(cfg.sensor_profile, None), RATE_HZ, 600.0, seed=3, block_s=0.1
    )
    sender = threading.Thread(
        daemon=True, target=lambda: emit_quietly(emit, blocks, RATE_HZ, link, SPEED, stop)
    )
    sender.start()
    try:
        deadline = time.monotonic() + 40.0
        valid: list[float] = []
        while time.monotonic() < deadline and proc.poll() is None and not valid:
            time.sleep(0.2)
            valid = [h for h in _headings(log, decoder) if h is not None]
        assert valid, f"no valid 127250 in {log}; daemon exit {proc.poll()}"
        st = query_status(cfg.status.socket)
        assert st["state"] == "ALIGNED" and 0 < st["heading_sigma_deg"] < 1.0, st
        err_deg = angle_diff_deg(math.degrees(valid[-1]), TRUE_DEG[2])
        assert abs(err_deg) <= 3 * st["heading_sigma_deg"] + QUANT_DEG, (err_deg, st["heading_sigma_deg"])
    finally:
        stop.set()
        sender.join(5.0)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        link.close()
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out
