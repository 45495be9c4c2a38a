"""Fixtures for tests that need the real Linux SocketCAN stack on a ``vcan0`` interface.

Tests in this directory are marked ``vcan`` (``pytestmark = pytest.mark.vcan``; any test here
that uses one of the fixtures below is marked automatically). Where vcan0 cannot be had (e.g.
a kernel without CAN) they are *skipped* with the reason, never passed silently. On such a
machine run them with ``scripts/vm/run-vcan-tests.sh``, which boots a small QEMU VM with a
stock Debian kernel (see docs/guide/vcan.md). ``pytest -m "not vcan"`` deselects them.

Fixtures, for reuse by other vcan tests (e.g. daemon end-to-end tests):

``vcan0``
    The channel name (``"vcan0"``), guaranteed to exist and be UP when the test starts;
    brought back UP after the test if the test took it down.
``vcan_link``
    A :class:`VcanLink` to take the interface down/up (``ip link set``; needs root or
    passwordless sudo, else the test is skipped) and query its state.
``can_bus``
    Factory: ``can_bus(**kwargs)`` opens a python-can ``socketcan`` Bus on vcan0; every bus
    opened through it is shut down at teardown.
``vcan1``
    A second vcan interface (``"vcan1"``), created on first use (root or passwordless sudo,
    else the test is skipped; the VM harness creates only vcan0) and deleted at the end of
    the session if this fixture created it; UP when the test starts.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import os
import shutil
import socket
import subprocess
from pathlib import Path

import pytest

CHANNEL = "vcan0"
HARNESS = "scripts/vm/run-vcan-tests.sh"
_VCAN_FIXTURES = frozenset({"vcan0", "vcan_link", "can_bus", "vcan1"})


def _modprobe_vcan() -> None:
    modprobe = shutil.which("modprobe") or "/sbin/modprobe"
    if not os.path.exists(modprobe):
        return
    cmd = [modprobe, "vcan"]
    if os.geteuid() != 0:
        if not shutil.which("sudo"):
            return
        cmd = ["sudo", "-n", *cmd]
    subprocess.run(cmd, capture_output=True, timeout=10, check=False)


def _ip(*args: str, privileged: bool = False) -> subprocess.CompletedProcess[str]:
    cmd = [shutil.which("ip") or "/sbin/ip", *args]
    if privileged and os.geteuid() != 0 and shutil.which("sudo"):
        cmd = ["sudo", "-n", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=10, check=False)


class VcanLink:
    """Control of one vcan interface through iproute2."""

    def __init__(self, name: str = CHANNEL) -> None:
        self.name = name

    @property
    def sysfs(self) -> Path:
        return Path("/sys/class/net") / self.name

    def exists(self) -> bool:
        return self.sysfs.exists()

    def is_up(self) -> bool:
        # IFF_UP in the interface flags (operstate of vcan is "unknown" while up).
        try:
            return bool(int((self.sysfs / "flags").read_text(), 16) & 0x1)
        except OSError:
            return False

    def _set(self, *args: str) -> None:
        res = _ip("link", *args, privileged=True)
        if res.returncode != 0:
            msg = res.stderr.strip() or res.stdout.strip()
            if "Operation not permitted" in msg or "password" in msg or os.geteuid() != 0:
                pytest.skip(f"cannot change {self.name} ({msg}); needs root or passwordless sudo")
            raise RuntimeError(f"ip link {' '.join(args)} failed: {msg}")

    def create(self) -> None:
        _modprobe_vcan()
        self._set("add", "dev", self.name, "type", "vcan")

    def down(self) -> None:
        self._set("set", self.name, "down")

    def up(self) -> None:
        self._set("set", self.name, "up")

    def delete(self) -> None:
        self._set("del", "dev", self.name)

    def ensure_up(self) -> None:
        if not self.exists():
            self.create()
        if not self.is_up():
            self.up()


@functools.cache
def vcan_unavailable_reason(name: str = CHANNEL) -> str | None:
    """None if a CAN_RAW socket can be bound to an UP ``name``, else why not (a skip reason)."""
    hint = f"run {HARNESS}"
    if not hasattr(socket, "AF_CAN"):
        return f"{name} not available: this Python/OS has no socket.AF_CAN; {hint}"
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return f"{name} not available: kernel has no CAN (errno {exc.errno}); {hint}"
        return f"{name} not available: CAN_RAW socket failed ({exc}); {hint}"
    with sock:
        link = VcanLink(name)
        if not link.exists():
            _modprobe_vcan()
            res = _ip("link", "add", "dev", name, "type", "vcan", privileged=True)
            if not link.exists():
                why = res.stderr.strip() or f"ip exited with {res.returncode}"
                return (
                    f"{name} not available: no such interface and cannot create it ({why}); "
                    f"run: sudo modprobe vcan && sudo ip link add dev {name} type vcan && "
                    f"sudo ip link set up {name}  (or {hint})"
                )
        if not link.is_up():
            res = _ip("link", "set", name, "up", privileged=True)
            if not link.is_up():
                return f"{name} not available: interface is down and cannot be set up ({res.stderr.strip()})"
        try:
            sock.bind((name,))
        except OSError as exc:
            return f"{name} not available: bind failed ({exc}); {hint}"
    return None


def pytest_itemcollected(item: pytest.Item) -> None:
    # A test that asks for a vcan fixture is a vcan test, marked or not (so -m "not vcan" drops it).
    if _VCAN_FIXTURES & set(getattr(item, "fixturenames", ())) and item.get_closest_marker("vcan") is None:
        item.add_marker(pytest.mark.vcan)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # trylast: runs after -m/-k deselection, so `pytest -m "not vcan"` never probes or touches CAN.
    vcan_items = [it for it in items if it.get_closest_marker("vcan") is not None]
    if not vcan_items:
        return
    reason = vcan_unavailable_reason()
    if reason is None:
        return
    skip = pytest.mark.skip(reason=reason)
    for item in vcan_items:
        item.add_marker(skip)


@pytest.fixture(scope="session")
def vcan_link() -> VcanLink:
    reason = vcan_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    return VcanLink(CHANNEL)


@pytest.fixture
def vcan0(vcan_link: VcanLink):
    """Name of the vcan channel; UP at test start, and put back UP afterwards."""
    vcan_link.ensure_up()
    yield vcan_link.name
    if not vcan_link.is_up():
        vcan_link.up()


@pytest.fixture
def can_bus(vcan0: str):
    """Factory opening python-can socketcan buses on vcan0; all are shut down at teardown."""
    import can

    buses: list[can.BusABC] = []

    def open_bus(**kwargs) -> can.BusABC:
        kwargs.setdefault("channel", vcan0)
        bus = can.Bus(interface="socketcan", **kwargs)
        buses.append(bus)
        return bus

    yield open_bus
    for bus in reversed(buses):
        bus.shutdown()


@pytest.fixture(scope="session")
def _vcan1_session(vcan_link: VcanLink):
    link = VcanLink("vcan1")
    created = not link.exists()
    if created:
        link.create()  # skips the test without root / passwordless sudo
    yield link
    if created and link.exists():
        with contextlib.suppress(Exception):
            link.delete()


@pytest.fixture
def vcan1(_vcan1_session: VcanLink):
    """Name of a second vcan interface (``"vcan1"``), UP at test start and put back UP after."""
    _vcan1_session.ensure_up()
    yield _vcan1_session.name
    if _vcan1_session.exists() and not _vcan1_session.is_up():
        _vcan1_session.up()
