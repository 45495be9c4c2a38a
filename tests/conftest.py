"""Fixtures and markers shared by the whole test suite."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# The wheel job (scripts/test-wheel.sh) runs a copy of tests/ against the installed package
# (GYRO_TEST_INSTALLED=1) and deselects `checkout` tests. The markers are registered here, not in
# pyproject.toml, so that run (which does not read the checkout's pyproject) knows them too.
MARKERS = {
    "vcan": "needs a real SocketCAN vcan0 interface (runs in the QEMU VM on machines without CAN)",
    "slow": "Monte Carlo tests taking more than a few seconds",
    "checkout": "reads files only a source checkout has (config/*.toml, systemd/, docs/): "
    "deselected by the wheel job; pass the reason as checkout(reason=...)",
    "physics": "pure numerics in-process (no CLI, daemon, pty, subprocess, driver or entry-point listing): "
    "run by the host suite only; the wheel job deselects them (PHYSICS_MODULES below)",
}

# The `physics` marker: test modules whose subject is a numerical result of library code called
# in-process (aligners, navigator, simulator, strapdown, statistics, the pipeline fed blocks).
# Installed or checked out, the same .py files compute the same numbers, so the wheel job
# (scripts/test-wheel.sh) deselects them and keeps everything that touches installation: the
# console script and CLI, entry points and the driver registry, package data, the daemon,
# systemd, packaging. Every test here is marked but the ones in PHYSICS_EXCEPT;
# tests/test_physics_marker.py checks that no marked test (nor its fixtures) reaches for the
# installed surface. Monte Carlo modules first: they are most of the host suite's time.
PHYSICS_MODULES = frozenset(
    {
        "test_sway.py",
        "test_heave.py",
        "test_heave_pipeline.py",
        "test_hot_start.py",
        "test_speed_correction.py",
        "test_nav_under_way.py",
        "test_faults.py",
        "test_nav_filter.py",
        "test_nav_measurements.py",
        "test_nav_mechanisation.py",
        "test_nav_reacquire.py",
        "test_nav_still_pass.py",
        "test_nav_still_consistency.py",
        "test_robust_coning.py",
        "test_robust_coverage.py",
        "test_robust_glitch.py",
        "test_robust_streaming.py",
        "test_sigma_realnoise.py",
        "test_fine_bound.py",
        "test_sway_filter.py",
        "test_sway_flicker.py",
        "test_strapdown.py",
        "test_trajectory.py",
        "test_independent_truth.py",
        "test_helpers_bases.py",
        "test_helpers_imu_errors.py",
        "test_engine_follow.py",
        "test_base_motion.py",
        "test_two_position.py",
        "test_engine_navigation.py",
        "test_auto_lazy.py",
        "test_base_motion_disturbed.py",
        "test_stationarity_gate.py",
        "test_sim_bases.py",
        "test_nav_history_lookup.py",
        "test_in_motion.py",
        "test_under_way_start.py",
        "test_sway_follow_random.py",
    }
)
#: "module::test" left in the wheel job although their module is physics (they run the CLI or a
#: subprocess, or list the entry points)
PHYSICS_EXCEPT = frozenset(
    {
        "test_sway.py::test_cli_simulate_motion_then_align",
        "test_sway.py::test_registered",
        "test_two_position.py::test_registered",
        "test_base_motion_disturbed.py::test_align_on_the_real_recording_answers_from_all_of_it",
        "test_engine_navigation.py::test_status_sd_notify_and_ths_while_under_way",
        "test_sim_bases.py::test_simulate_command_takes_the_real_bases",
        "test_sim_bases.py::test_simulate_names_the_motions_on_an_unknown_one",
        "test_stationarity_gate.py::test_cli_aligns_a_kvh_recording_at_1khz_without_a_profile",
        "test_helpers_bases.py::test_helpers_do_not_use_the_product",
        "test_two_position.py::test_cli_simulate_and_align_two_position",
        "test_two_position.py::test_cli_align_refuses_a_small_turn",
        "test_two_position.py::test_cli_align_single_position_file_explains",
    }
)


def pytest_configure(config: pytest.Config) -> None:
    for name, doc in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {doc}")


def is_physics(item: Any) -> bool:
    """Whether ``item`` (a collected test) is marked ``physics`` by :data:`PHYSICS_MODULES`."""
    name = getattr(item, "originalname", item.name)
    return item.path.name in PHYSICS_MODULES and f"{item.path.name}::{name}" not in PHYSICS_EXCEPT


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if is_physics(item):
            item.add_marker(pytest.mark.physics)


# AF_UNIX socket paths are limited to 107 bytes (sun_path is 108 with the NUL). pytest's
# tmp_path lives under $TMPDIR and the test's name, which in CI can be long enough to cross it.
SHORT_ROOT = "/tmp"


@pytest.fixture
def short_dir() -> Iterator[Path]:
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
def low_noise_dir(short_dir: Path) -> Path:
    """``short_dir`` holding ``lownoise.toml`` (:data:`LOW_NOISE_PROFILE`); configs written
    there name it as ``sensor = "lownoise.toml"``."""
    (short_dir / "lownoise.toml").write_text(LOW_NOISE_PROFILE)
    return short_dir
