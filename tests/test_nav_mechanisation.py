"""The strapdown mechanisation against an independent truth (pyins), error-free IMU data.

Bounds (15 min under way at 5 m/s, sway, turns of +90/-120/+45 deg, 100 Hz): attitude
0.01 urad (0.002 arcsec), horizontal velocity 0.2 mm/s, horizontal position 0.05 m,
vertical velocity 2 mm/s and height 1 m. Measured: 0.0006 urad, 0.012 mm/s, 0.004 m,
0.35 mm/s, 0.13 m. What is left is the two models' difference, not the algorithm: pyins' spline
trajectory and its own gravity (first-order height term), and the free vertical channel
(unstable: e-folding time ~ sqrt(R / 2 g) = 570 s) amplifying the gravity difference.
Holding the transport rate constant over a 1 s pass instead of per interval costs
0.4 urad, dropping the coning or sculling terms far more: each bound fails then.
A FOG's own error over the run is ~1e3 x these (ARW 0.0005 deg/sqrt(h): 40 urad of
heading after 15 min)."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
from gyroservice.nav.mechanisation import Mechanisation
from gyroservice.quat import quat_from_dcm, quat_to_dcm
from tests.helpers.voyage import DEG, position_error_ned_m, ship_truth


def _run(truth, rate_hz, block_s=1.0, major_rate_hz=100.0, sizes=None):
    m = Mechanisation(
        truth.C_bn(0),
        *truth.lla[0],
        rate_hz=rate_hz,
        major_rate_hz=major_rate_hz,
        v_ned_mps=truth.v_ned_mps[0],
        t_s=0.0,
    )
    n = len(truth.gyro_rad_s)
    errs = []
    k = 0
    rng = np.random.default_rng(3)
    while k < n:
        step = int(rng.integers(1, 37)) if sizes == "random" else int(round(block_s * rate_hz))
        sl = slice(k, min(n, k + step))
        m.integrate(truth.t_s[1:][sl], truth.gyro_rad_s[sl], truth.accel_mps2[sl])
        k = sl.stop
        if m.pending == 0 and k % int(rate_hz) == 0:
            errs.append(
                np.r_[
                    attitude_error_ned(m.C_bn, truth.C_bn(k)),
                    m.v_ned_mps - truth.v_ned_mps[k],
                    position_error_ned_m(
                        np.array([m.latitude_rad, m.longitude_rad, m.height_m]), truth.lla[k]
                    ),
                ]
            )
    return m, np.array(errs)


@pytest.fixture(scope="module")
def underway():
    return ship_truth(100.0, 900.0)


def test_underway_error_free_matches_pyins(underway):
    _, e = _run(underway, 100.0)
    assert len(e) == 900
    worst = np.abs(e).max(axis=0)
    assert worst[:3].max() < 0.01e-6, worst[:3]
    assert worst[3:5].max() < 0.2e-3, worst[3:5]
    assert worst[6:8].max() < 0.05, worst[6:8]
    assert worst[5] < 2e-3 and worst[8] < 1.0, worst[[5, 8]]
    # the run did move: 15 min at 5 m/s, heading through 255 deg of turns
    assert np.hypot(*position_error_ned_m(underway.lla[-1], underway.lla[0])[:2]) > 3000


def test_block_size_does_not_change_the_result(underway):
    """Streaming: blocks of 1..36 samples give the state of 1 s blocks, to the second-order
    terms a pass leaves out (1e-10 rad after 2 min)."""
    short = ship_truth(100.0, 120.0)
    m1, _ = _run(short, 100.0)
    m2, _ = _run(short, 100.0, sizes="random")
    assert m2.pending == m1.pending == 0
    assert np.abs(attitude_error_ned(m1.C_bn, m2.C_bn)).max() < 1e-10
    assert np.abs(m1.v_ned_mps - m2.v_ned_mps)[:2].max() < 1e-7
    assert abs(m1.v_ned_mps[2] - m2.v_ned_mps[2]) < 3e-6  # the free vertical channel amplifies
    assert abs(m1.latitude_rad - m2.latitude_rad) < 1e-12


def test_two_rate_coning_and_sculling_at_1khz():
    """1 kHz samples, 100 Hz attitude/velocity updates (10-sample coning/sculling sums):
    the error stays at the single-rate level, and below 1 % of what an uncorrected sum of
    increments would make of the same data."""
    truth = ship_truth(
        1000.0, 120.0, turn_rate_dps=6.0, turns=((90.0, 40.0),), roll_deg=8.0, roll_period_s=4.0
    )
    _, e = _run(truth, 1000.0, major_rate_hz=100.0)
    _, e1 = _run(truth, 1000.0, major_rate_hz=1000.0)
    assert np.abs(e[:, :3]).max() < 0.05e-6
    assert np.abs(e[:, 3:5]).max() < 0.5e-3
    assert np.abs(e[:, :3]).max() < 3 * np.abs(e1[:, :3]).max() + 1e-9


def test_coning_motion_pyins():
    """Classical coning (attitude returns every period, the body rate does not average
    out): without the coning sum the heading would drift by the coning rate."""
    from tests.helpers.imu_errors import pyins_coning

    rate = 200.0
    amp, f = 0.05, 2.0  # rad/s on x and y, Hz
    t, g, a = pyins_coning(45.0, (0.0, 0.0, 30.0), rate, 30.0, amp, f)
    C0 = dcm_bn_from_euler(0.0, amp / (2 * np.pi * f), 30.0 * DEG)  # roll = b sin 0, pitch = b cos 0
    m = Mechanisation(C0, 45.0 * DEG, 0.0, 0.0, rate_hz=rate, major_rate_hz=20.0, t_s=0.0)
    m.integrate(t, g, a)
    b = amp / (2 * np.pi * f)
    C_true = dcm_bn_from_euler(
        b * np.sin(2 * np.pi * f * t[-1]), b * np.cos(2 * np.pi * f * t[-1]), 30.0 * DEG
    )
    err = np.abs(attitude_error_ned(m.C_bn, C_true)).max()
    coning_drift = 2 * np.pi * f * (1 - np.cos(b)) * t[-1]  # rad over the run, uncorrected
    assert err < 0.01 * coning_drift, (err, coning_drift)


def test_quat_from_dcm_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        C = dcm_bn_from_euler(*rng.uniform(-3, 3, 3)).T
        q = np.array(quat_from_dcm(C))
        assert np.allclose(quat_to_dcm(q[None, :])[0], C, atol=1e-14)


def test_sculling_motion_pyins():
    """Sculling: roll and a lateral oscillation in phase (2 deg and 5 cm at 2 Hz; 200 Hz
    samples, 20 Hz updates) rectify into a steady specific force of about
    b A w^2 / 2 = 0.14 m/s^2 that the velocity must follow: after 30 s the error stays
    below 1 % of what that force integrates to (without the sculling sum: 6 %)."""
    from pyins import sim

    rate, over, dur, f, b, amp = 200.0, 10, 30.0, 2.0, 2.0 * DEG, 0.05
    n = int(dur * rate * over)
    t = np.arange(n + 1) / (rate * over)
    w = 2 * np.pi * f
    rph = np.zeros((n + 1, 3))
    rph[:, 0] = b * np.sin(w * t) / DEG
    rph[:, 2] = 30.0
    v_side = amp * w * np.cos(w * t)
    v = np.column_stack([-v_side * np.sin(30 * DEG), v_side * np.cos(30 * DEG), np.zeros_like(t)])
    traj, imu = sim.generate_imu(t, np.array([45.0, 0.0, 0.0]), rph, v, sensor_type="increment")
    dth = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:].reshape(-1, over, 3).sum(1)
    dv = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:].reshape(-1, over, 3).sum(1)
    dt = 1.0 / rate
    m = Mechanisation(
        dcm_bn_from_euler(0.0, 0.0, 30 * DEG),
        45 * DEG,
        0.0,
        0.0,
        rate,
        major_rate_hz=20.0,
        v_ned_mps=v[0],
        t_s=0.0,
    )
    m.integrate(np.arange(1, len(dth) + 1) * dt, dth / dt, dv / dt)
    err = np.abs(m.v_ned_mps - traj[["VN", "VE", "VD"]].to_numpy()[-1]).max()
    assert err < 0.01 * 0.5 * b * amp * w**2 * dur, err
