"""``gyroservice install-systemd`` and ``gyroservice --version``: the unit, the config template
and the can0/udev examples come out of the package (no checkout needed), land where systemd,
networkd and udev read them, name this installation's console script in ``ExecStart=``, and
never replace a file silently. The last tests do it from a wheel installed in a fresh venv and
hand the written unit to ``systemd-analyze verify`` and ``security``."""

from __future__ import annotations

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

import gyroservice
from gyroservice.cli import install_systemd as inst
from gyroservice.cli import main
from gyroservice.config import load_config
from gyroservice.resources import data_path

INSTALLED = os.environ.get("GYRO_TEST_INSTALLED") == "1"  # the wheel job (scripts/test-wheel.sh)
REPO = Path(gyroservice.__file__).resolve().parent.parent
WRITTEN = {  # shipped file -> where it goes under the prefix
    "gyroservice.service": "etc/systemd/system/gyroservice.service",
    "gyroservice.toml": "etc/gyroservice/gyroservice.toml",
    "80-can0.network": "etc/systemd/network/80-can0.network",
    "70-gyroservice-imu.rules": "etc/udev/rules.d/70-gyroservice-imu.rules",
}
SYSTEMD_ANALYZE = shutil.which("systemd-analyze")
EXPOSURE_MAX = 1.2


def exec_start(unit_text: str) -> list[str]:
    """The ExecStart= values of a unit file's text."""
    return [
        line.removeprefix("ExecStart=") for line in unit_text.splitlines() if line.startswith("ExecStart=")
    ]


def this_script() -> Path:
    return (Path(sysconfig.get_path("scripts")) / "gyroservice").resolve()


def run_install(prefix: Path, *extra: str, capsys) -> tuple[int, str, str]:
    rc = main(["install-systemd", "--prefix", str(prefix), *extra])
    out, err = capsys.readouterr()
    return rc, out, err


# ---------------------------------------------------------------- what is written, and where
def test_writes_every_shipped_file_where_systemd_reads_it(tmp_path, capsys):
    rc, out, err = run_install(tmp_path, capsys=capsys)
    assert rc == 0, err
    for source, dest in WRITTEN.items():
        path = tmp_path / dest
        assert path.is_file(), path
        assert oct(path.stat().st_mode & 0o777) == "0o644"
        assert f"wrote     {path}" in out
        shipped = data_path("install", source).read_text()
        if source != "gyroservice.service":
            assert path.read_text() == shipped, source
    assert {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()} == set(
        WRITTEN.values()
    )
    for step in ("systemctl daemon-reload", "systemctl enable --now gyroservice", "gyroservice check-config"):
        assert step in out
    assert "copy the tree under" in out  # a prefix other than /: the paths inside are for the target root


def test_unit_execstart_names_this_installations_console_script(tmp_path, capsys):
    assert run_install(tmp_path, capsys=capsys)[0] == 0
    unit = tmp_path / WRITTEN["gyroservice.service"]
    shipped = data_path("install", "gyroservice.service").read_text()
    (cmd,) = exec_start(unit.read_text())
    script, *args = cmd.split()
    assert Path(script) == this_script() and os.access(script, os.X_OK)
    assert args == ["run", "--config", "/etc/gyroservice/gyroservice.toml"]
    # every other line as shipped
    assert unit.read_text().replace(script, inst.SHIPPED_EXEC, 1) == shipped


def test_written_config_template_loads(tmp_path, capsys):
    assert run_install(tmp_path, capsys=capsys)[0] == 0
    cfg = load_config(tmp_path / WRITTEN["gyroservice.toml"])
    assert cfg.input.url == "/dev/ttyUSB0" and cfg.status.socket == "/run/gyroservice/status.sock"


def test_udev_example_matches_no_adapter_until_edited():
    rules = [
        line
        for line in data_path("install", "70-gyroservice-imu.rules").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert rules == [
        line for line in rules if 'ATTRS{serial}=="CHANGE-ME"' in line and 'SYMLINK+="gyro0"' in line
    ]
    assert len(rules) == 1


# ---------------------------------------------------------------- never silently
def test_rerun_leaves_identical_files_alone(tmp_path, capsys):
    assert run_install(tmp_path, capsys=capsys)[0] == 0
    stamps = {d: (tmp_path / d).stat().st_mtime_ns for d in WRITTEN.values()}
    inodes = {d: (tmp_path / d).stat().st_ino for d in WRITTEN.values()}
    rc, out, _ = run_install(tmp_path, capsys=capsys)
    assert rc == 0 and out.count("unchanged ") == len(WRITTEN)
    assert {d: (tmp_path / d).stat().st_mtime_ns for d in WRITTEN.values()} == stamps
    assert {d: (tmp_path / d).stat().st_ino for d in WRITTEN.values()} == inodes


@pytest.mark.parametrize("edited", ["gyroservice.toml", "gyroservice.service"])
def test_an_edited_file_is_refused_and_nothing_written(tmp_path, capsys, edited):
    assert run_install(tmp_path, capsys=capsys)[0] == 0
    mine = tmp_path / WRITTEN[edited]
    mine.write_text(mine.read_text() + "\n# the integrator's edit\n")
    network = tmp_path / WRITTEN["80-can0.network"]
    network.unlink()
    rc, out, err = run_install(tmp_path, capsys=capsys)
    assert rc == 78, (out, err)
    assert "Traceback" not in err
    assert str(mine) in err and "--force" in err and "nothing written" in err
    assert mine.read_text().endswith("# the integrator's edit\n")
    assert not network.exists()  # refused before anything was written
    assert not list(tmp_path.rglob("*.old"))


def test_force_replaces_and_keeps_the_old_file(tmp_path, capsys):
    assert run_install(tmp_path, capsys=capsys)[0] == 0
    conf = tmp_path / WRITTEN["gyroservice.toml"]
    edited = conf.read_text().replace("latitude_deg = 45.0", "latitude_deg = 59.9")
    conf.write_text(edited)
    rc, out, _ = run_install(tmp_path, "--force", capsys=capsys)
    assert rc == 0
    assert conf.read_text() == data_path("install", "gyroservice.toml").read_text()
    assert conf.with_name("gyroservice.toml.old").read_text() == edited
    assert f"replaced  {conf}" in out and out.count("unchanged ") == len(WRITTEN) - 1


def test_unwritable_prefix_is_one_line_not_a_traceback(tmp_path, capsys):
    (tmp_path / "etc").write_text("a file where a directory must go")
    rc, out, err = run_install(tmp_path, capsys=capsys)
    assert rc == 1, (out, err)
    assert err.startswith("gyroservice install-systemd: cannot write:") and err.count("\n") == 1


def test_execstart_path_that_systemd_would_interpret_is_refused():
    shipped = data_path("install", "gyroservice.service").read_text()
    for bad in ("/opt/my venv/bin/gyroservice", "/opt/100%/bin/gyroservice", "/opt/$X/bin/gyroservice"):
        with pytest.raises(inst.InstallRefused, match="ExecStart= would"):
            inst.unit_text(shipped, Path(bad))
    assert exec_start(inst.unit_text(shipped, Path("/opt/gs/bin/gyroservice")))[0].startswith(
        "/opt/gs/bin/gyroservice run "
    )


def test_console_script_prefers_the_script_being_run(tmp_path, monkeypatch):
    script = tmp_path / "bin" / "gyroservice"
    script.parent.mkdir()
    script.write_text("#!/bin/sh\n")
    script.chmod(0o755)
    monkeypatch.setattr(sys, "argv", [str(script), "install-systemd"])
    assert inst.console_script() == script.resolve()
    monkeypatch.setattr(sys, "argv", ["/somewhere/else/pytest"])
    assert inst.console_script() == this_script()


# ---------------------------------------------------------------- --version
def test_version_prints_the_distributions_version(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["--version"])
    assert ei.value.code == 0
    assert capsys.readouterr().out.strip() == f"gyroservice {importlib.metadata.version('gyroservice')}"


# ---------------------------------------------------------------- one copy of each file
@pytest.mark.checkout(reason="the package data links to systemd/ and config/ of the source tree")
def test_package_data_is_the_checkouts_files():
    """gyroservice/data/install/ holds links to systemd/ and config/gyroservice.toml, not copies."""
    for source in WRITTEN:
        link = REPO / "gyroservice" / "data" / "install" / source
        target = REPO / ("config" if source.endswith(".toml") else "systemd") / source
        assert link.is_symlink() and link.resolve() == target.resolve(), link


# ---------------------------------------------------------------- from an installed wheel
@pytest.fixture(scope="module")
def installed_script(tmp_path_factory) -> Path:
    """The console script of a wheel installed in a fresh venv: in the wheel job, the one this
    interpreter runs from; otherwise a wheel built here (sdist -> wheel, as the wheel job does)
    and installed without its dependencies into a new venv that borrows this venv's
    site-packages for them (a path, so the checkout's editable finder is not loaded)."""
    if INSTALLED:
        return Path(sysconfig.get_path("scripts")) / "gyroservice"
    work = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "build", "--outdir", str(work / "dist"), str(REPO)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (wheel,) = (work / "dist").glob("gyroservice-*.whl")
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "borrowed-deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "-q",
            "--no-deps",
            "--no-index",
            str(wheel),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    where = subprocess.run(
        [py, "-c", "import gyroservice; print(gyroservice.__file__)"],
        check=True,
        capture_output=True,
        text=True,
        cwd=work,
    ).stdout.strip()
    assert Path(where).is_relative_to(Path(site)), where  # the wheel, not the checkout
    return venv / "bin" / "gyroservice"


@pytest.fixture(scope="module")
def installed_unit(installed_script, tmp_path_factory) -> tuple[Path, Path]:
    """``install-systemd --prefix`` run by the installed wheel's script; (prefix, unit)."""
    prefix = tmp_path_factory.mktemp("root")
    r = subprocess.run(
        [installed_script, "install-systemd", "--prefix", str(prefix)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=prefix,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return prefix, prefix / WRITTEN["gyroservice.service"]


def test_installed_wheel_writes_the_files(installed_script, installed_unit):
    prefix, unit = installed_unit
    for dest in WRITTEN.values():
        assert (prefix / dest).is_file(), dest
    (cmd,) = exec_start(unit.read_text())
    assert cmd.split()[0] == str(installed_script.resolve())
    r = subprocess.run(
        [installed_script, "check-config", str(prefix / WRITTEN["gyroservice.toml"])],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(
        [installed_script, "--version"], capture_output=True, text=True, timeout=60, check=False
    )
    assert r.returncode == 0 and r.stdout.strip() == f"gyroservice {gyroservice.__version__}"


def _need_analyze() -> str:
    if SYSTEMD_ANALYZE is None:
        pytest.skip("systemd-analyze is not installed on this machine: the unit was NOT verified")
    return SYSTEMD_ANALYZE


def test_installed_unit_passes_systemd_analyze_verify(installed_unit):
    _, unit = installed_unit
    r = subprocess.run(
        [_need_analyze(), "verify", "--man=no", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr
    broken = unit.with_name("broken.service")
    broken.write_text(unit.read_text().replace("ExecStart=/", "ExecStart=/nonexistent/", 1))
    r = subprocess.run(
        [_need_analyze(), "verify", "--man=no", str(broken)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode != 0 or r.stderr.strip() != ""  # the check can fail


def test_installed_unit_exposure_at_most_1_2(installed_unit):
    _, unit = installed_unit
    analyze = _need_analyze()
    r = subprocess.run(
        [analyze, "security", "--offline=yes", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", r.stdout + r.stderr)
    if m is None:
        pytest.skip(
            f"this systemd-analyze has no offline security score: NOT checked ({r.stderr.strip()[:200]})"
        )
    assert float(m.group(1)) <= EXPOSURE_MAX, r.stdout


def test_no_config_leaves_an_edited_config_out(tmp_path, capsys):
    assert run_install(tmp_path, capsys=capsys)[0] == 0
    conf = tmp_path / WRITTEN["gyroservice.toml"]
    conf.write_text("# mine\n")
    unit = tmp_path / WRITTEN["gyroservice.service"]
    unit.unlink()
    rc, out, err = run_install(tmp_path, "--no-config", capsys=capsys)
    assert rc == 0, err
    assert conf.read_text() == "# mine\n" and str(conf) not in out
    assert unit.is_file() and f"wrote     {unit}" in out
