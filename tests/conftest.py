"""Fixtures and markers shared by the whole test suite."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

# The wheel job (scripts/test-wheel.sh) runs a copy of tests/ against the installed package
# (GYRO_TEST_INSTALLED=1) and deselects `checkout` tests. The markers are registered here, not in
# pyproject.toml, so that run (which does not read the checkout's pyproject) knows them too.
MARKERS = {
    "vcan": "needs a real SocketCAN vcan0 interface (runs in the QEMU VM on machines without CAN)",
    "slow": "Monte Carlo tests taking more than a few seconds",
    "checkout": "reads files only a source checkout has (config/*.toml, systemd/, docs/): "
                "deselected by the wheel job; pass the reason as checkout(reason=...)",
}


def pytest_configure(config) -> None:
    for name, doc in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {doc}")

# AF_UNIX socket paths are limited to 107 bytes (sun_path is 108 with the NUL). pytest's
# tmp_path lives under $TMPDIR and the test's name, which in CI can be long enough to cross it.
SHORT_ROOT = "/tmp"


@pytest.fixture
def short_dir() -> Path:
    """A fresh directory with a short absolute path (under /tmp), for unix sockets.

    Removed after the test."""
    d = Path(tempfile.mkdtemp(prefix="gs-", dir=SHORT_ROOT))
    yield d
    shutil.rmtree(d, ignore_errors=True)


# A sensor profile quiet enough that short simulated runs align to well under a degree:
# shared by the daemon tests that simulate a capture (motion, pty end-to-end, replay).
LOW_NOISE_PROFILE = """
name = "low-noise test IMU"
rate_hz = 200.0
gyro_bias_sigma_dph = 0.005
gyro_arw_dpsh = 0.002
gyro_bias_instability_dph = 0.0
accel_bias_sigma_ug = 20.0
accel_vrw_mpsph = 0.002
accel_bias_instability_ug = 0.0
"""


@pytest.fixture
def low_noise_dir(short_dir) -> Path:
    """``short_dir`` holding ``lownoise.toml`` (:data:`LOW_NOISE_PROFILE`); configs written
    there name it as ``sensor = "lownoise.toml"``."""
    (short_dir / "lownoise.toml").write_text(LOW_NOISE_PROFILE)
    return short_dir
