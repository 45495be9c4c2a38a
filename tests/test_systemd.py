"""systemd/ files: `systemd-analyze verify` on the service unit, its exposure score, the
hardening options checked against the running daemon (docs/design/hardening.md), and the can0
.network file."""

from __future__ import annotations

import configparser
import functools
import math
import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

import gyroservice
from tests.helpers.daemon_cycle import missing_tool as _missing

REPO = Path(gyroservice.__file__).resolve().parent.parent
# the files of systemd/ as the checkout has them; the wheel ships them too (gyroservice/data/install/):
# tests/test_install_systemd.py checks what `gyroservice install-systemd` writes from an installed wheel
pytestmark = pytest.mark.checkout(reason="reads systemd/ and config/ of the source tree")
UNIT = REPO / "systemd" / "gyroservice.service"
NETWORK = REPO / "systemd" / "80-can0.network"
INSTALLED_EXEC = "/usr/local/bin/gyroservice"

SYSTEMD_ANALYZE = shutil.which("systemd-analyze") or (
    "/usr/bin/systemd-analyze" if Path("/usr/bin/systemd-analyze").exists() else None
)
needs_analyze = pytest.mark.skipif(
    SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed on this machine"
)


def parse_systemd(path: Path) -> configparser.ConfigParser:
    """systemd INI files allow repeated keys (values accumulate): keep the last for checks."""
    cp = configparser.ConfigParser(
        strict=False,
        interpolation=None,
        delimiters=("=",),
        comment_prefixes=("#", ";"),
        inline_comment_prefixes=None,
    )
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
    return subprocess.run(
        [SYSTEMD_ANALYZE, "verify", "--man=no", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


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
    assert set(s["RestrictAddressFamilies"].split()) == {"AF_UNIX", "AF_CAN"}
    assert s["CapabilityBoundingSet"] == ""
    assert s["KillSignal"] == "SIGTERM" and s["TimeoutStopSec"] == "5"
    assert int(s["Nice"]) < 0  # CPU priority for the 100 ms send grid (docs/guide/nmea2000.md)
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
    mult = {"K": 1000, "M": 1000**2, "G": 1000**3}.get(v[-1:].upper(), 1)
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


# --------------------------------------------------------------------------------------
# Hardening (R-HARDENING): the score, and each option against the running daemon
# --------------------------------------------------------------------------------------
EXPOSURE_MAX = 1.2
HARDENING = {  # option -> value the unit must carry (docs/design/hardening.md says why each is safe)
    "MemoryDenyWriteExecute": "yes",
    "ProtectProc": "invisible",
    "ProcSubset": "pid",
    "IPAddressDeny": "any",
    "PrivateMounts": "yes",
    "RemoveIPC": "yes",
    "UMask": "0027",
}
DENIED_GROUPS = ("@privileged", "@resources")
#: syscalls of the denied groups the daemon makes and must survive being refused (EPERM):
#: mbind(MPOL_PREFERRED, no node mask) = "prefer the local node", the kernel default, from
#: OpenBLAS (numpy's bundled BLAS) on every 32 MiB buffer it maps; OpenBLAS ignores the
#: result. test_daemon_cycle_under_the_units_seccomp_filters runs the cycle with it refused.
TOLERATED_DENIED = {"mbind"}
#: non-pid /proc files the daemon may read, which ProcSubset=pid hides: glibc's malloc reads
#: overcommit_memory when it shrinks a thread arena's heap; hidden, it uses
#: madvise(MADV_DONTNEED) instead of a PROT_NONE remap (memory is returned either way)
TOLERATED_PROC = {"/proc/sys/vm/overcommit_memory"}
#: ProtectProc=invisible + ProcSubset=pid the way systemd does it: a private mount
#: namespace (PrivateMounts=) with procfs mounted hidepid=invisible,subset=pid
PROCFS_SANDBOX = [
    "unshare",
    "--mount",
    "--propagation",
    "private",
    "sh",
    "-c",
    'mount -t proc -o hidepid=invisible,subset=pid proc /proc && exec "$@"',
    "sh",
]
SECCOMP_EXEC = Path(__file__).resolve().parent / "helpers" / "seccomp_exec.py"
SYSTEM_PYTHON = "/usr/bin/python3"


def exposure(unit: Path) -> float:
    if SYSTEMD_ANALYZE is None:
        _missing("systemd-analyze is not installed")
    res = subprocess.run(
        [SYSTEMD_ANALYZE, "security", "--offline=yes", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", res.stdout + res.stderr)
    assert m, res.stdout + res.stderr
    return float(m.group(1))


def test_unit_exposure_at_most_1_2():
    assert exposure(UNIT) <= EXPOSURE_MAX


def test_exposure_check_can_fail(tmp_path):
    """Without the hardening block the same unit scores above the target (2.1 before)."""
    drop = tuple(f"{key}=" for key in HARDENING) + ("SystemCallFilter=~",)
    text = "\n".join(ln for ln in UNIT.read_text().splitlines() if not ln.startswith(drop))
    text = text.replace(
        "RestrictAddressFamilies=AF_UNIX AF_CAN", "RestrictAddressFamilies=AF_UNIX AF_CAN AF_NETLINK"
    )
    weaker = tmp_path / "gyroservice.service"
    weaker.write_text(text)
    assert exposure(weaker) > EXPOSURE_MAX


def test_unit_carries_the_hardening_options():
    text = UNIT.read_text()
    s = parse_systemd(UNIT)["Service"]
    for key, value in HARDENING.items():
        assert s.get(key) == value, key
    assert re.search(r"^SystemCallFilter=~@privileged @resources$", text, re.M)
    assert re.search(r"^SystemCallFilter=@system-service$", text, re.M)  # the allow list stays


@functools.cache
def syscall_group(group: str) -> frozenset[str]:
    """The syscalls of a systemd group, nested groups expanded (systemd-analyze syscall-filter)."""
    if SYSTEMD_ANALYZE is None:
        _missing("systemd-analyze is not installed")
    out = subprocess.run(
        [SYSTEMD_ANALYZE, "syscall-filter", "--no-pager", group],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    names: set[str] = set()
    for line in out.splitlines()[1:]:
        item = line.strip()
        if not item or item.startswith("#"):
            continue
        names |= syscall_group(item) if item.startswith("@") else {item}
    return frozenset(names)


def denied_syscalls() -> frozenset[str]:
    return frozenset().union(*(syscall_group(g) for g in DENIED_GROUPS))


def test_syscall_groups_expand():
    denied = denied_syscalls()
    assert {"setuid", "chown", "settimeofday", "init_module", "setrlimit", "mbind"} <= denied
    assert not {"read", "openat", "mmap", "ioctl"} & denied


def wx_mappings(pid: int) -> list[str]:
    """Lines of /proc/<pid>/maps that are writable and executable at once."""
    with open(f"/proc/{pid}/maps") as f:
        return [ln for ln in f if "w" in ln.split()[1] and "x" in ln.split()[1]]


_CALL = re.compile(r"^\d+\s+([a-z0-9_]+)\((.*)")


def parse_strace(path: Path) -> tuple[set[str], list[str]]:
    """(syscall names, argument texts) of an ``strace -f -o`` file (resumed halves skipped)."""
    names, calls = set(), []
    for line in path.read_text(errors="replace").splitlines():
        m = _CALL.match(line)
        if m:
            names.add(m.group(1))
            calls.append(line)
    return names, calls


def _daemon_cycle():
    pytest.importorskip("nmea2000.decoder")
    from tests.helpers import daemon_cycle

    return daemon_cycle


def test_daemon_cycle_under_strace(short_dir):
    """One full cycle (serial pty in, alignment, NMEA 2000 candump log, status socket,
    NMEA 0183 pty) under ``strace -f`` with the unit's UMask: the syscalls against
    SystemCallFilter=~@privileged @resources, the mappings against MemoryDenyWriteExecute,
    /proc use against ProtectProc/ProcSubset, socket families against
    RestrictAddressFamilies/IPAddressDeny, created files against UMask=0027."""
    if shutil.which("strace") is None:
        _missing("strace is not installed")
    dc = _daemon_cycle()
    trace = short_dir / "trace.txt"
    cycle = dc.DaemonCycle(short_dir, prefix=["strace", "-f", "-qq", "-o", str(trace)], umask=0o027)
    try:
        st = cycle.run_to_outputs()
        assert wx_mappings(cycle.daemon_pid) == []
        assert math.isclose(st["heading_deg"], dc.TRUE_DEG[2], abs_tol=4 * st["heading_sigma_deg"] + 0.1)
        # UMask=0027: the log is not world-readable; the socket keeps the daemon's 0660
        assert stat.S_IMODE(os.stat(cycle.n2k_log).st_mode) == 0o640
        assert stat.S_IMODE(os.stat(cycle.socket).st_mode) == 0o660
        cli = subprocess.run(
            [sys.executable, "-m", "gyroservice", "status", "--socket", cycle.socket, "--json"],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        assert cli.returncode == 0 and ('"ALIGNED"' in cli.stdout or '"DEGRADED"' in cli.stdout), cli.stderr
    finally:
        rc = cycle.stop()
    assert rc == 0
    names, calls = parse_strace(trace)
    assert {"execve", "openat", "read", "write", "bind", "accept4"} <= names  # the trace is real
    assert names & denied_syscalls() <= TOLERATED_DENIED, sorted(names & denied_syscalls())
    assert not names & {"shmget", "shmat", "semget", "msgget", "mount", "umount2"}  # RemoveIPC, PrivateMounts
    for line in calls:
        call = _CALL.match(line)
        name, args = call.group(1), call.group(2)
        if name in ("mmap", "mmap2"):
            assert not ("PROT_WRITE" in args and "PROT_EXEC" in args), line
        if name in ("mprotect", "pkey_mprotect"):
            assert "PROT_EXEC" not in args, line
        if name == "socket":
            assert args.startswith(("AF_UNIX", "AF_CAN")), line  # no AF_INET*/AF_NETLINK
        assert '"/dev/shm' not in args, line  # no POSIX shared memory / semaphores (RemoveIPC)
        for path in re.findall(r'"(/proc/[^"]*)"', args):  # ProcSubset=pid, ProtectProc=invisible
            assert re.match(r"/proc/(self|thread-self|\d+)(/|$)", path) or path in TOLERATED_PROC, line


def _need_seccomp() -> None:
    try:
        ok = (
            subprocess.run(
                [SYSTEM_PYTHON, "-c", "import seccomp"], capture_output=True, timeout=30, check=False
            ).returncode
            == 0
        )
    except FileNotFoundError:
        ok = False
    if not ok:
        _missing("libseccomp's Python bindings (Debian python3-seccomp) are not installed")


def _need_procfs_sandbox() -> None:
    try:
        res = subprocess.run(
            [*PROCFS_SANDBOX, "sh", "-c", "test ! -e /proc/sys && test -e /proc/self/maps"],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        ok = res.returncode == 0
    except FileNotFoundError:
        ok, res = False, None
    if not ok:
        _missing(
            f"cannot mount a private procfs with subset=pid (needs root and util-linux unshare): "
            f"{res.stderr.strip() if res else 'unshare not found'}"
        )


def test_daemon_cycle_in_the_units_sandbox(short_dir):
    """The cycle again with the kernel enforcing what the unit asks for: procfs mounted
    hidepid=invisible,subset=pid in a private mount namespace (ProtectProc, ProcSubset,
    PrivateMounts), every syscall of @privileged and @resources refused with EPERM
    (SystemCallFilter=~, SystemCallErrorNumber=EPERM) and W+X mappings refused
    (MemoryDenyWriteExecute, systemd 252's seccomp rules): the daemon aligns, publishes
    the right heading on both outputs and exits 0."""
    _need_seccomp()
    _need_procfs_sandbox()
    dc = _daemon_cycle()
    prefix = [
        *PROCFS_SANDBOX,
        SYSTEM_PYTHON,
        str(SECCOMP_EXEC),
        "--deny",
        ",".join(sorted(denied_syscalls())),
        "--",
    ]
    cycle = dc.DaemonCycle(short_dir, prefix=prefix, umask=0o027)
    try:
        st = cycle.run_to_outputs()
        tol_deg = 4 * st["heading_sigma_deg"] + 0.1  # the solution refines while aligned
        for heading_deg in (
            st["heading_deg"],
            math.degrees(cycle.valid_headings_rad()[-1]),
            cycle.hdt_deg()[-1],
        ):
            assert math.isclose(heading_deg, dc.TRUE_DEG[2], abs_tol=tol_deg)
        assert wx_mappings(cycle.daemon_pid) == []
        with open(f"/proc/{cycle.daemon_pid}/status") as f:
            status = f.read()
        assert re.search(r"^Seccomp:\s+2$", status, re.M)  # the filter is on the daemon itself
        assert os.readlink(f"/proc/{cycle.daemon_pid}/ns/mnt") != os.readlink("/proc/self/ns/mnt")
    finally:
        rc = cycle.stop()
    assert rc == 0


def test_seccomp_wrapper_refuses(tmp_path):
    """The wrapper's filters bite: W+X mmap and setpriority (in @resources) get EPERM."""
    _need_seccomp()
    probe = (
        "import mmap, os\n"
        "try:\n    mmap.mmap(-1, 4096, prot=7); print('wx ok')\nexcept OSError as e: print('wx', e.errno)\n"
        "try:\n    os.setpriority(os.PRIO_PROCESS, 0, 1); print('prio ok')\nexcept OSError as e: "
        "print('prio', e.errno)\n"
    )
    out = subprocess.run(
        [SYSTEM_PYTHON, str(SECCOMP_EXEC), "--deny", "setpriority", "--", sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert out.stdout.split() == ["wx", "1", "prio", "1"], out.stderr
