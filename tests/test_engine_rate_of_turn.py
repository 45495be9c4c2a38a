"""127251's rate of turn is the rate of change of the heading (NMEA 2000's definition), not
the body rate about NED down; the two differ by roll_dot * sin(pitch), which on a pitched,
rolling hull is tenths of a degree per second. Checked against an independent truth: the
attitude history is built with scipy's ``Rotation`` (ZYX Euler, NED), the body rate is
read off consecutive rotations (``log(R(t)^T R(t+dt)) / dt``), Earth rate is added in body
axes as a gyro would sense it, and the engine's rate is compared with the heading's
numerical derivative."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gyroservice.config import load_config
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from tests.helpers.harness import write_config

DT_S = 0.001


def _attitudes(t_s: np.ndarray, pitch0_deg: float) -> Rotation:
    """A hull pitched by ``pitch0_deg``, rolling 5 deg at 10 s, pitching 2 deg at 7 s and
    yawing 1.5 deg at 12 s about heading 40 deg (body FRD to NED, ZYX Euler)."""
    yaw = 40.0 + 1.5 * np.sin(2 * np.pi * t_s / 12.0 + 0.3)
    pitch = pitch0_deg + 2.0 * np.sin(2 * np.pi * t_s / 7.0 + 1.1)
    roll = 5.0 * np.sin(2 * np.pi * t_s / 10.0)
    return Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]), degrees=True)


@pytest.fixture(scope="module")
def pipe(tmp_path_factory):
    d = tmp_path_factory.mktemp("rot")
    cfg = load_config(
        write_config(
            d,
            driver="kvh1750",
            url=str(d / "cap.bin"),
            transport="file",
            rate_hz=1000.0,
            channel="can0",
            duration_s=60.0,
            sensor="kvh1750",
        )
    )
    return Pipeline(EngineOptions.from_config(cfg))


@pytest.mark.parametrize("pitch0_deg", [0.0, 8.0, -15.0])
def test_rate_of_turn_is_the_heading_rate_on_a_rolling_pitched_hull(pipe, pitch0_deg):
    t = np.arange(0.0, 12.0, DT_S)
    rot = _attitudes(t, pitch0_deg)
    heading_rad = np.unwrap(rot.as_euler("ZYX")[:, 0])
    w_ie_n = np.asarray(pipe.site.earth_rate_ned_rad_s)
    n_per_read = 50  # the daemon's 50 ms steps at 1 kHz
    errors, vertical_errors = [], []
    for start in range(0, len(t) - n_per_read - 1, 97):
        C_nb = rot[start].as_matrix()
        rel = (
            rot[start : start + n_per_read].inv() * rot[start + 1 : start + n_per_read + 1]
        ).as_rotvec() / DT_S
        gyro = rel + rot[start : start + n_per_read].inv().apply(w_ie_n)  # what a gyro senses, body axes
        got = pipe._rate_of_turn(C_nb, gyro.sum(axis=0).tolist(), n_per_read)
        truth = (heading_rad[start + n_per_read] - heading_rad[start]) / (n_per_read * DT_S)
        vertical = float(C_nb[2] @ rel.mean(axis=0))
        errors.append(got - truth)
        vertical_errors.append(vertical - truth)
    err_dps = np.degrees(np.abs(errors))
    # the read's mean rate against the heading's change over it, both over the same 50 ms,
    # with the attitude at the read's start: a few mdeg/s of second-order terms
    assert np.percentile(err_dps, 95) < 0.01
    if pitch0_deg != 0.0:  # the rate about NED down would be off by roll_dot * sin(pitch)
        assert np.percentile(np.degrees(np.abs(vertical_errors)), 95) > 5 * np.percentile(err_dps, 95)


def test_rate_of_turn_of_a_level_turn_is_the_yaw_rate(pipe):
    C_nb = Rotation.from_euler("ZYX", [123.0, 0.0, 0.0], degrees=True).as_matrix()
    w_ie_n = np.asarray(pipe.site.earth_rate_ned_rad_s)
    turn = np.array([0.0, 0.0, math.radians(3.0)])
    gyro = turn + C_nb.T @ w_ie_n
    assert math.degrees(pipe._rate_of_turn(C_nb, (gyro * 10).tolist(), 10)) == pytest.approx(3.0, abs=1e-9)
    assert pipe._rate_of_turn(C_nb, [0.0, 0.0, 0.0], 0) is None
