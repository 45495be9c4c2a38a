"""The accumulator's memory is fixed (streaming rule): the block reservoir merges neighbours
when full, keeps every sample's sum, and the estimate stays right after merges."""

import numpy as np
import pytest

from gyroservice.aligners.base import MeanAccumulator
from gyroservice.stats import BlockReservoir
from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, heading_sigma_bound_rad, make_case


def test_reservoir_is_bounded_and_keeps_the_sums():
    rng = np.random.default_rng(0)
    r = BlockReservoir(2, block_n=3, max_blocks=8)
    x = rng.standard_normal((1001, 2))
    t = np.arange(1001.0)
    for i in range(0, 1001, 7):
        r.add(x[i : i + 7], t[i : i + 7])
    y, c, tm = r.blocks()
    assert len(c) <= 8 and r.sums.shape == (8, 2)
    assert c.sum() == 1001
    assert np.allclose((y * c[:, None]).sum(axis=0), x.sum(axis=0))
    assert np.allclose((tm * c).sum(), t.sum())
    assert r.block_n == 3 * 2**r.merges and np.all(c[:-1] == r.block_n)


def test_estimate_after_merges_is_the_same_physics():
    """300 s in a reservoir of 64 blocks (merged 5 times): same mean as the plain mean, and the
    sigma is still the noise bound."""
    case = make_case(np.random.default_rng(4), duration_s=300.0)
    small, big = MeanAccumulator(max_blocks=64), MeanAccumulator()
    for i in range(0, len(case.block), 250):
        small.add(case.block.select(slice(i, i + 250)))
    big.add(case.block)
    es, eb = small.estimate(), big.estimate()
    assert small._res.merges >= 5 and small._res.sums.shape[0] == 64
    assert np.allclose(es.gyro_rad_s, case.block.gyro_rad_s.mean(axis=0), rtol=0, atol=1e-11)
    assert np.allclose(es.gyro_rad_s, eb.gyro_rad_s, rtol=0, atol=1e-11)
    bound = heading_sigma_bound_rad(FOG_ARW_RAD_SQRT_S, 45.0, 300.0) * 7.292115e-5 * np.cos(np.radians(45.0))
    # horizontal gyro channels: sigma of the mean rate vs ARW / sqrt(T)
    assert np.sqrt(es.var_gyro[:2]) == pytest.approx([bound] * 2, rel=0.35)
