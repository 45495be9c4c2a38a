"""Quay restarts for the hot-start tests and benchmark: a first run at a pose aligned by the
differential method (what the state file keeps: a :class:`SavedSolution`) and the restart's
data, both PyPI ``python-ins`` truth with FOG100 noise (white or low-passed) and a fresh
turn-on bias drawn from the fog100 profile for each start."""

from __future__ import annotations

import math

from gyroservice.aligners.base import make_aligner
from gyroservice.config.profiles import load_sensor_profile
from gyroservice.earth import Site
from gyroservice.engine.hot_start import SavedSolution

from .imu_errors import DPH, UG, make_case

PROF = load_sensor_profile("fog100")
LAT = 45.0
SITE = Site.from_deg(LAT, 7.0, 0.0)
RATE = 100.0
IDENT = "config-sha256:test"


def _biases(rng):
    return (
        rng.normal(0.0, PROF.gyro_bias_sigma_dph, 3) * DPH,
        rng.normal(0.0, PROF.accel_bias_sigma_ug, 3) * UG,
    )


def saved_from_first_run(rng, rph, noise="white", duration_s=60.0):
    g, a = _biases(rng)
    case = make_case(
        rng,
        lat_deg=LAT,
        rph_deg=rph,
        duration_s=duration_s,
        noise=noise,
        gyro_bias_rad_s=g,
        accel_bias_mps2=a,
    )
    al = make_aligner("differential", SITE, PROF)
    al.update(case.block)
    sol = al.solution()
    saved = SavedSolution.from_attitude(
        sol.C_bn.T,
        math.radians(sol.heading_sigma_deg),
        math.radians(sol.tilt_sigma_deg),
        sol.gyro_bias_ned_dph,
        sol.accel_bias_ned_ug,
        SITE,
        duration_s,
        None,
        IDENT,
        sol.method_used,
    )
    return saved, sol


def restart_block(rng, rph, noise="white", duration_s=10.0):
    g, a = _biases(rng)
    return make_case(
        rng,
        lat_deg=LAT,
        rph_deg=rph,
        duration_s=duration_s,
        noise=noise,
        gyro_bias_rad_s=g,
        accel_bias_mps2=a,
    ).block


def verdicts(hot, block, window_s=1.0):
    n = int(round(window_s * RATE))
    return [hot.window(block.select(slice(k, k + n))) for k in range(0, len(block) - n + 1, n)]


def pose(seed):
    return (2.0 - 0.3 * seed, -3.0 + 0.2 * seed, (30.0 + 37.0 * seed) % 360.0)
