"""R-ROBUST-GLITCH: a CRC-valid glitch or a knock is rejected, not averaged in. One sample of
1 deg/s at 100 Hz in 120 s moved the heading by ~1.5 deg before (the plain mean); now by
less than 0.1 sigma, for every static method, and the rejected block is counted."""

import numpy as np
import pytest

from tests.helpers.imu_errors import DEG, make_case
from tests.helpers.robust_common import STATIC_METHODS, run

RUNS = 12


@pytest.mark.parametrize("method", STATIC_METHODS)
def test_one_sample_glitch_moves_the_heading_by_less_than_a_tenth_sigma(method):
    worst = 0.0
    for k in range(RUNS):
        clean = make_case(np.random.default_rng(k), duration_s=120.0)
        glitch = make_case(
            np.random.default_rng(k), duration_s=120.0, glitch=(17.0 + 7.3 * k, k % 3, 1.0 * DEG)
        )
        e0, s0, _ = run(method, clean)
        e1, s1, sol = run(method, glitch)
        worst = max(worst, abs(e1 - e0) / s0)
        assert sol.details["means"]["rejected_blocks"] >= 1
        assert s1 == pytest.approx(s0, rel=0.05)  # the glitch does not inflate the sigma either
    assert worst < 0.1


def test_the_glitch_case_is_real_for_a_plain_mean():
    """The same glitch through the plain mean of the samples: far more than a sigma."""
    from gyroservice.aligners.coarse import triad_bn
    from gyroservice.attitude import attitude_error_ned

    clean = make_case(np.random.default_rng(0), duration_s=120.0)
    glitch = make_case(np.random.default_rng(0), duration_s=120.0, glitch=(40.0, 0, 1.0 * DEG))
    _, s0, _ = run("coarse", clean)
    b = glitch.block
    C = triad_bn(b.gyro_rad_s.mean(axis=0), b.accel_mps2.mean(axis=0))
    C0 = triad_bn(clean.block.gyro_rad_s.mean(axis=0), clean.block.accel_mps2.mean(axis=0))
    assert abs(attitude_error_ned(C, C0)[2]) > 10 * s0


@pytest.mark.parametrize("method", STATIC_METHODS)
def test_a_knock_is_rejected_not_averaged_in(method):
    clean = make_case(np.random.default_rng(5), duration_s=60.0)
    knocked = make_case(np.random.default_rng(5), duration_s=60.0, knock_at_s=31.05)
    e0, s0, _ = run(method, clean)
    e1, s1, sol = run(method, knocked)
    m = sol.details["means"]
    assert m["rejected_blocks"] >= 3 and m["rejected_s"] < 2.0
    # dropping rejected_s of the data moves the mean by noise of ~sqrt(rejected_s / T) sigma
    assert abs(e1 - e0) < 4.0 * np.sqrt(m["rejected_s"] / 60.0) * s0
    assert s1 < 1.1 * s0  # the knock's spread does not enter the sigma (it did, per sample)


def test_streaming_in_segments_gives_the_same_answer():
    """The daemon feeds the aligner in segments: blocks, coning groups and rejection do not
    depend on where the segments are cut."""
    case = make_case(np.random.default_rng(3), duration_s=60.0, glitch=(12.34, 1, 1.0 * DEG))
    e_all, s_all, sol_all = run("coarse", case)
    e_seg, s_seg, sol_seg = run("coarse", case, segment_s=0.37)
    assert e_seg == pytest.approx(e_all, abs=1e-9 * s_all)
    assert s_seg == pytest.approx(s_all, rel=1e-9)
    assert sol_seg.details["means"]["rejected_blocks"] == sol_all.details["means"]["rejected_blocks"] == 1
