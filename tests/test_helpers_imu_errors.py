"""The independent generator (tests/helpers/imu_errors.py) is what it claims: pyins truth at a static
pose matches the Earth rate and normal gravity computed here from the WGS84 constants, the
low-passed noise keeps the nominal low-frequency density, quantisation with carry keeps the
sum of the increments."""

import numpy as np
import pytest

from gyroservice.attitude import dcm_bn_from_euler
from tests.helpers.imu_errors import (
    DEG,
    FOG_ARW_RAD_SQRT_S,
    KVH_ANGLE_LSB_RAD,
    low_passed,
    pyins_coning,
    pyins_static,
    quantise,
    white,
)

pytest.importorskip("pyins")

# WGS84, written out here (not taken from gyroservice.earth nor pyins.earth)
OMEGA = 7.292115e-5
GE, K, E2 = 9.7803253359, 0.00193185265241, 0.00669437999013


@pytest.mark.parametrize("lat_deg,rph", [(45.0, (2.0, -3.0, 30.0)), (-30.0, (10.0, -20.0, 200.0))])
def test_pyins_static_truth_is_earth_rate_and_gravity(lat_deg, rph):
    t, g, a = pyins_static(lat_deg, rph, 100.0, 10.0)
    L = np.radians(lat_deg)
    C_bn = dcm_bn_from_euler(*np.radians(rph))
    w_exp = C_bn @ np.array([OMEGA * np.cos(L), 0.0, -OMEGA * np.sin(L)])
    s2 = np.sin(L) ** 2
    g_exp = GE * (1 + K * s2) / np.sqrt(1 - E2 * s2)
    assert np.allclose(g.mean(axis=0), w_exp, atol=1e-15, rtol=0)
    assert np.allclose(a.mean(axis=0), C_bn @ np.array([0.0, 0.0, -g_exp]), atol=1e-7, rtol=0)
    assert np.allclose(np.diff(t), 0.01)


def test_coning_truth_has_the_rectified_rate_and_returns():
    amp, f = np.radians(0.5), 20.0
    _t, g, _ = pyins_coning(45.0, (0.0, 0.0, 0.0), 100.0, 2.0, amp, f)
    beta = amp / (2 * np.pi * f)
    # rate amplitude on x, y; the z rate averages to Omega beta^2 / 2 (the attitude is periodic)
    assert np.std(g[:, 0]) * np.sqrt(2) == pytest.approx(amp, rel=0.1)
    zbar = g[:, 2].mean() - np.array([np.cos(np.radians(45)), 0, -np.sin(np.radians(45))])[2] * OMEGA
    assert abs(zbar) == pytest.approx(2 * np.pi * f * beta**2 / 2, rel=0.1)


def _density(x, rate_hz, batch_s=1.0):
    n = int(batch_s * rate_hz)
    m = x[: len(x) // n * n].reshape(-1, n, x.shape[1]).mean(axis=1)
    return np.sqrt(m.var(axis=0, ddof=1) * batch_s)


@pytest.mark.parametrize("rate_hz,fc", [(100.0, 2.0), (1000.0, 5.0)])
def test_low_passed_noise_keeps_the_dc_density_with_a_smaller_spread(rate_hz, fc):
    rng = np.random.default_rng(1)
    x = low_passed(rng, int(400 * rate_hz), FOG_ARW_RAD_SQRT_S, rate_hz, fc)
    assert np.allclose(_density(x, rate_hz), FOG_ARW_RAD_SQRT_S, rtol=0.2)
    w = white(rng, len(x), FOG_ARW_RAD_SQRT_S, rate_hz)
    assert np.all(x.std(axis=0) < 0.4 * w.std(axis=0))


def test_quantisation_with_carry_keeps_the_sum_without_carry_rounds_each_sample():
    rng = np.random.default_rng(2)
    x = 7e-5 + white(rng, 5000, 0.012 * DEG / 60, 100.0)
    qc = quantise(x, KVH_ANGLE_LSB_RAD, 0.01, carry=True)
    qn = quantise(x, KVH_ANGLE_LSB_RAD, 0.01, carry=False)
    assert np.all(np.abs((qc - x).sum(axis=0) * 0.01) <= KVH_ANGLE_LSB_RAD / 2 + 1e-18)
    steps = qn * 0.01 / KVH_ANGLE_LSB_RAD
    assert np.allclose(steps, np.round(steps)) and np.allclose(
        qc * 0.01 / KVH_ANGLE_LSB_RAD, np.round(qc * 0.01 / KVH_ANGLE_LSB_RAD)
    )
    assert abs((qn - x).sum(axis=0)[0] * 0.01) > KVH_ANGLE_LSB_RAD  # no carry: the error accumulates
