"""R-ROBUST-CONING (first half): classical coning (0.5 deg/s at 20 Hz, sampled at 100 Hz as
delta-angle/dt) rectifies into a false constant rate when the rates are averaged; the
aligners form each group's net rotation with the coning correction, so the heading bias is
< 0.2 sigma (it is > 1 sigma for the plain mean, at this tilted pose)."""

import numpy as np
import pytest

from gyroservice.aligners.coarse import triad_bn
from gyroservice.attitude import attitude_error_ned
from tests.helpers.imu_errors import DEG, make_case
from tests.helpers.robust_common import STATIC_METHODS, run

POSE = (10.0, -20.0, 30.0)
CONING = (0.5 * DEG, 20.0)
RUNS = 6


def _pair(k):
    clean = make_case(np.random.default_rng(k), rph_deg=POSE)
    coned = make_case(np.random.default_rng(k), rph_deg=POSE, coning=CONING)
    return clean, coned


@pytest.mark.parametrize("method", STATIC_METHODS)
def test_coning_biases_the_heading_by_less_than_a_fifth_sigma(method):
    d = []
    for k in range(RUNS):
        clean, coned = _pair(k)
        e0, s0, _ = run(method, clean)
        e1, _, sol = run(method, coned)
        d.append((e1 - e0) / s0)
        assert sol.details["means"]["rejected_blocks"] == 0  # coning is not an outlier
    assert abs(np.mean(d)) < 0.2 and np.max(np.abs(d)) < 0.3


def test_the_coning_case_is_real_for_averaged_rates():
    clean, coned = _pair(0)
    _, s0, _ = run("coarse", clean)
    C0 = triad_bn(clean.block.gyro_rad_s.mean(axis=0), clean.block.accel_mps2.mean(axis=0))
    C1 = triad_bn(coned.block.gyro_rad_s.mean(axis=0), coned.block.accel_mps2.mean(axis=0))
    assert abs(attitude_error_ned(C1, C0)[2]) > 1.0 * s0
