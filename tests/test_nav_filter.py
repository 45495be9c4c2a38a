"""The navigator unaided through R-NAV's 15-min run, CI-sized Monte Carlo (the full
size is benchmarks/nav_bench.py): FOG class (ARW 0.0005 deg/sqrt(h), bias 0.003 deg/h,
30 ppm scale factor), under way at 5 m/s with sway and turns of +90, -120, +45 deg,
truth from pyins. Each run starts from the errors a still-base gyrocompass leaves
(tests/helpers/voyage.aligned_solution) with that alignment's sigmas."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.aligners.base import Solution
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site
from gyroservice.nav import Navigator, NavigatorOptions
from gyroservice.nav.filter import BA, BG, N_STATES, PHI, initial_state
from gyroservice.state import BaseMotion
from tests.helpers.voyage import aligned_solution, draw_errors, fog_class_profile, noisy_blocks, ship_truth

RATE_HZ = 50.0
RUNS = 6


def run_unaided(truth, seed, noise="white", options=None):
    """(times s, heading error rad, heading sigma rad, rate-of-turn error rad/s) at 10 s steps."""
    prof = fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(1000 + seed)
    err = draw_errors(prof, rng)
    sol = aligned_solution(truth, err, prof, rng)
    nav = Navigator(Site(*truth.lla[0]), sol, prof, RATE_HZ, options)
    nav.set_motion(BaseMotion.MOVING)
    out = []
    for b in noisy_blocks(truth, err, seed, block_s=10.0, noise=noise):
        nav.update(b)
        k = int(round(b.t_s[-1] * RATE_HZ))
        s = nav.state()
        out.append(
            (
                b.t_s[-1],
                attitude_error_ned(s.C_bn, truth.C_bn(k))[2],
                s.heading_sigma_rad,
                s.rate_of_turn_rad_s - truth.heading_rate_rad_s[k],
            )
        )
    return np.array(out), nav


@pytest.fixture(scope="module")
def underway():
    return ship_truth(RATE_HZ, 900.0)


@pytest.fixture(scope="module")
def monte_carlo(underway):
    return [run_unaided(underway, seed)[0] for seed in range(RUNS)]


def test_heading_error_added_through_the_motion(monte_carlo):
    """R-NAV: <= 0.03 deg (1 sigma) added over 15 min under way."""
    added = np.array([np.degrees(r[-1, 1] - r[0, 1]) for r in monte_carlo])
    assert np.sqrt(np.mean(added**2)) <= 0.03, added
    assert np.abs(added).max() <= 0.03, added


def test_heading_sigma_is_honest(monte_carlo):
    """|err| < 2 sigma at (nearly) every epoch of every run; normalised errors neither
    far above 1 (overconfident) nor far below (a sigma that says nothing)."""
    z = np.concatenate([r[:, 1] / r[:, 2] for r in monte_carlo])
    assert np.mean(np.abs(z) < 2.0) >= 0.8
    assert 0.3 < np.sqrt(np.mean(z**2)) < 1.6


def test_rate_of_turn(monte_carlo):
    """R-NAV: median rate-of-turn error <= 0.02 deg/s (the rate of change of heading)."""
    e = np.degrees(np.abs(np.concatenate([r[:, 3] for r in monte_carlo])))
    assert np.median(e) <= 0.02


def test_non_white_noise(underway):
    """Low-passed (30 Hz internal filter) and quantised gyro/accel noise: the same bounds."""
    r, nav = run_unaided(underway, 7, noise="lowpassed")
    assert abs(np.degrees(r[-1, 1] - r[0, 1])) <= 0.03
    assert np.all(np.abs(r[:, 1]) < 3.0 * r[:, 2])
    assert nav.counters["height_hold"].used == nav.counters["height_hold"].received == 900


def test_starts_from_the_solution(underway):
    prof = fog_class_profile(RATE_HZ)
    sol = Solution("t", underway.C_bn(0), heading_sigma_deg=0.02, tilt_sigma_deg=0.003, duration_s=300.0)
    nav = Navigator(Site(*underway.lla[0]), sol, prof, RATE_HZ)
    s = nav.state()
    assert np.allclose(s.C_bn, sol.C_bn, atol=1e-14)
    assert s.heading_sigma_rad == pytest.approx(np.radians(0.02))
    assert s.tilt_sigma_rad == pytest.approx(np.radians(0.003))
    assert np.all(s.velocity_ned_mps == 0.0)


def test_initial_covariance_correlations(underway):
    """A still gyrocompass balances the east gyro bias against the heading (and the
    horizontal accelerometer biases against the tilts): P0 carries the correlations,
    and stays positive definite."""
    prof = fog_class_profile(RATE_HZ)
    sol = Solution("t", underway.C_bn(0), heading_sigma_deg=0.02, tilt_sigma_deg=0.003, duration_s=300.0)
    lat = underway.lla[0, 0]
    init = initial_state(sol, prof, lat, 0.05, 10.0)
    P = init.P0
    assert P.shape == (N_STATES, N_STATES)
    d = np.sqrt(np.diag(P)[:18])
    np.linalg.cholesky(P[:18, :18] / np.outer(d, d))  # raises unless positive definite
    C_nb = sol.C_bn.T
    cov_head_bias_ned = (P[PHI, BG] @ C_nb.T)[2]  # heading vs NED gyro bias
    assert cov_head_bias_ned[1] < 0 and abs(cov_head_bias_ned[0]) < 1e-3 * abs(cov_head_bias_ned[1])
    cov_tilt_accel = P[PHI, BA] @ C_nb.T
    assert cov_tilt_accel[0, 1] < 0 < cov_tilt_accel[1, 0]
    off = initial_state(sol, prof, lat, 0.05, 10.0, correlate=False).P0
    assert np.all(off[PHI, BG] == 0.0)


def test_options_are_bounded():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="propagation_rate_hz"):
        NavigatorOptions(propagation_rate_hz=500.0)
    with pytest.raises(ValidationError, match="zupt_sigma"):
        NavigatorOptions(zupt_sigma=0.1)  # unknown key (the name carries the unit)
    assert NavigatorOptions().major_rate_hz == 100.0


def test_chi2_quantile_matches_scipy():
    """The gate's quantile (closed form + bisection, no scipy import at run time) against
    scipy.special.chdtri, for the measurements' sizes and the re-acquisition fit's larger ones."""
    from scipy.special import chdtri

    from gyroservice.nav.filter import chi2_quantile
    from gyroservice.nav.measurements import chi2_threshold

    for dof in (*range(1, 9), 16, 17, 40, 41, 1996, 2997):  # the fit's dof: up to 3 x (1000 records - 2)
        for p in (0.9, 0.99, 0.9999, 0.999999):
            want = float(chdtri(dof, 1.0 - p))
            assert chi2_quantile(p, dof) == pytest.approx(want, rel=1e-11), (dof, p)
            assert chi2_threshold(p, dof) == pytest.approx(want, rel=1e-11), (dof, p)
    assert np.isnan(chi2_quantile(0.9999, 0))
