"""The trajectory simulator against an independent generator (PyPI python-ins)."""

import numpy as np
import pytest

from gyroservice.earth import Site
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory

pyins_sim = pytest.importorskip("pyins.sim", reason="python-ins is a test dependency ([test] extra)")

RATE_HZ = 100.0


def _pyins_increments(traj: Trajectory, duration_s: float):
    """pyins' increments on the same time grid (its first row duplicates the second)."""
    t = np.arange(int(duration_s * RATE_HZ) + 1) / RATE_HZ
    st = traj.state(t)
    (r, p, y), _ = traj.euler_rad(t)
    lla = np.column_stack([np.degrees(st["lat"]), np.degrees(st["lon"]), st["h"]])
    rph = np.degrees(np.column_stack([r, p, y]))  # pyins: roll, pitch, heading in deg, same 3-2-1 convention
    _, imu = pyins_sim.generate_imu(t, lla, rph, st["v_n"], sensor_type="increment")
    return t[1:], imu.values[1:, :3], imu.values[1:, 3:]


@pytest.mark.parametrize("motion", ["still", "quay-surge", "settle", "quay-surge-random"])
def test_increments_match_pyins(motion):
    site = Site.from_deg(52.0, 10.0, 5.0)
    traj = Trajectory(site, np.radians(1.0), np.radians(-2.0), np.radians(30.0), named_motion(motion))
    t_end, g_ref, a_ref = _pyins_increments(traj, 20.0)
    dth, dv = traj.increments(t_end, 1.0 / RATE_HZ)
    rel_g = np.linalg.norm(dth - g_ref, axis=1) / np.linalg.norm(g_ref, axis=1)
    rel_a = np.linalg.norm(dv - a_ref, axis=1) / np.linalg.norm(a_ref, axis=1)
    assert rel_g.max() < 1e-6
    assert rel_a.max() < 1e-6


def test_still_trajectory_is_earth_rate_and_gravity():
    site = Site.from_deg(45.0)
    traj = Trajectory(site, 0.0, 0.0, 0.0)
    w, f = traj.truth_rates(np.array([0.0, 10.0]))
    np.testing.assert_allclose(w, np.tile(site.earth_rate_ned_rad_s, (2, 1)), atol=1e-18)
    np.testing.assert_allclose(f, np.tile([0.0, 0.0, -site.gravity_mps2], (2, 1)), atol=1e-12)


def test_simulated_blocks_carry_mean_rates_and_the_error_model():
    site = Site.from_deg(60.0)
    traj = Trajectory(site, 0.0, 0.0, 1.0, named_motion("quay"))
    bias = np.array([1e-6, -2e-6, 3e-6])
    blocks = list(simulate_trajectory(traj, ImuErrors(gyro_bias_rad_s=bias), RATE_HZ, 5.0, block_s=2.0))
    assert [len(b) for b in blocks] == [200, 200, 100]
    t = np.concatenate([b.t_s for b in blocks])
    np.testing.assert_allclose(t[:2], [0.01, 0.02])
    g = np.concatenate([b.gyro_rad_s for b in blocks])
    dth, _ = traj.increments(t, 1.0 / RATE_HZ)
    np.testing.assert_allclose(g - dth * RATE_HZ, np.tile(bias, (len(t), 1)), atol=1e-15)


def test_narrow_band_motion_keeps_the_variance_and_spreads_the_spectrum():
    """quay-surge-random: the surge's variance is the sinusoid's (0.2^2 / 2 m^2), its
    power spread over +-15 % of 1/25 Hz (no line at the nominal period), and it
    does not repeat within 300 s."""
    rng = np.random.default_rng(3)
    motion = named_motion("quay-surge-random").with_phases(rng)
    traj = Trajectory(Site.from_deg(45.0), 0.0, 0.0, 0.0, motion)
    t = np.arange(0, 4000.0, 0.5)
    surge = traj.displacement_ned(t)[0][:, 0]
    assert len(motion.surge) == 24
    assert abs(np.var(surge) - 0.02) < 0.004
    f = np.fft.rfftfreq(len(t), 0.5)
    p = np.abs(np.fft.rfft(surge)) ** 2
    in_band = (f > 0.85 / 25.0) & (f < 1.15 / 25.0)
    assert p[in_band].sum() > 0.99 * p.sum()
    assert p.max() < 0.1 * p[in_band].sum()  # no single line carries the process
    short = traj.displacement_ned(np.arange(0, 300.0, 0.5))[0][:, 0]
    assert np.corrcoef(short[:300], short[300:])[0, 1] < 0.9


def test_unknown_motion_is_named():
    with pytest.raises(ValueError, match="quay"):
        named_motion("storm")
