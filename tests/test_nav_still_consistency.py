"""Navigation mode on a base that has only stood still: the navigator must not find heading
information that is not there.

On a still base the heading and the east gyro bias are one observable combination: no
estimator gets below the gyrocompass floor sigma(b_E) / (W cos L). A unit with a large
turn-on bias (the kvh1750 profile: 2 deg/h, a floor of ~10 deg) exposes a linearised filter
that lets zero-velocity updates correct the heading: its bias mapping moves with each
heading correction and the heading walked 10 deg off while its sigma fell from 10 to 2 deg
(gyroservice/nav/navigator.py, _epoch). Checked against the trajectory, with biases drawn
from the profile (independent of the filter's own numbers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
from gyroservice.config import load_config
from gyroservice.earth import Site
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.sim import ImuErrors, Pose, simulate_static
from tests.helpers.harness import write_config

RATE_HZ = 100.0
HEADING_RAD = math.radians(77.0)


@pytest.mark.parametrize("seed", [2, 5])
def test_a_large_bias_unit_keeps_its_heading_and_its_sigma_on_a_still_base(tmp_path, seed):
    cfg = load_config(
        write_config(
            tmp_path,
            driver="kvh1750",
            url="unused",
            transport="file",
            rate_hz=RATE_HZ,
            channel="can0",
            duration_s=60.0,
            sensor="kvh1750",
            level="WARNING",
        )
    )
    pose = Pose(Site.from_deg(45.0, 7.0, 100.0), 0.0, 0.01, HEADING_RAD)
    C_true = dcm_bn_from_euler(0.0, 0.01, HEADING_RAD)
    errors = ImuErrors.from_profile(cfg.sensor_profile, np.random.default_rng(seed))
    pipe = Pipeline(EngineOptions.from_config(cfg))
    seen = []
    for k, b in enumerate(simulate_static(pose, errors, RATE_HZ, 600.0, block_s=10.0, seed=seed)):
        pipe.process(b)
        if pipe.nav is not None and k % 3 == 2:
            s = pipe.nav.snapshot
            seen.append((attitude_error_ned(s.C_bn, C_true)[2], s.heading_sigma_rad))
    assert len(seen) > 15
    floor_rad = math.radians(pipe.solution.heading_sigma_deg)  # the aligner's: the gyrocompass floor
    assert floor_rad > math.radians(5.0)  # the case this is about: a bias floor of degrees
    for err, sig in seen:
        assert abs(err) < 3.0 * sig
        assert sig > 0.9 * floor_rad  # no information the still base does not have
    # and the heading stays the aligner's (it moved 3 deg within a minute before the fix)
    aligner_err = attitude_error_ned(pipe.solution.C_bn, C_true)[2]
    assert abs(seen[-1][0] - aligner_err) < math.radians(0.5)
