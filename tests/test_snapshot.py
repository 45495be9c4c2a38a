"""gyroservice.snapshot: the one frozen view of the solution, what may go out of it, and
what the engine, the outputs and the replay read (one type from the engine to the bus)."""

from __future__ import annotations

import dataclasses
import logging
import math
import subprocess
import sys

import pytest

from gyroservice import snapshot as snapshot_module
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState


def test_it_is_frozen():
    s = Snapshot(DaemonState.ALIGNED, heading_rad=1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.heading_rad = 2.0  # type: ignore[misc]


@pytest.mark.parametrize("state", list(DaemonState))
def test_heading_yaw_and_rate_go_out_only_in_a_publishing_state(state):
    s = Snapshot(state, 1.0, 0.01, 0.02, -0.03, 1.0, 42.0, 0.001)
    out = s.published()
    if state.publishes_heading:
        assert out == s
    else:
        assert (out.heading_rad, out.rate_rad_s, out.yaw_rad) == (None, None, None)
        assert (out.roll_rad, out.pitch_rad, out.progress_pct, out.sigma_rad, out.state) == (
            0.02,
            -0.03,
            42.0,
            0.001,
            state,
        )


def test_no_state_publishes_nothing():
    out = Snapshot(None, 1.0, 0.01, 0.0, 0.0, 1.0).published()
    assert out.heading_rad is None and out.rate_rad_s is None and not out.publishes_heading


def test_a_non_finite_value_is_withheld_and_said_once_per_field(monkeypatch, caplog):
    monkeypatch.setattr(snapshot_module, "_warned", set())  # this test's own "first time"
    with caplog.at_level(logging.DEBUG, logger="gyroservice.snapshot"):
        s = Snapshot(DaemonState.ALIGNED, math.nan, math.inf, 0.1, -0.2, math.nan, -math.inf, math.nan)
        Snapshot(DaemonState.ALIGNED, math.nan)
    assert (s.heading_rad, s.rate_rad_s, s.yaw_rad, s.progress_pct, s.sigma_rad) == (None,) * 5
    assert (s.roll_rad, s.pitch_rad) == (0.1, -0.2)
    said = [
        (r.levelno, r.getMessage()) for r in caplog.records if "heading_rad was not finite" in r.getMessage()
    ]
    assert [level for level, _ in said] == [logging.WARNING, logging.DEBUG]


def test_the_engine_imports_neither_the_daemon_the_outputs_the_config_nor_asyncio():
    """The layering the engine keeps (import-linter checks it in CI; this is the quick check
    from a fresh interpreter, transitive imports included)."""
    code = (
        "import sys, gyroservice.engine.pipeline, gyroservice.snapshot\n"
        "bad = sorted(m for m in sys.modules if m == 'asyncio' or m.startswith(('gyroservice.daemon', "
        "'gyroservice.output', 'gyroservice.config', 'gyroservice.cli')))\n"
        "print(','.join(bad))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == ""
