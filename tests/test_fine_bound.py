"""The fine alignment at the heading noise bound ARW / (W cos L sqrt T), and honest with
bias drift. Full-size numbers: benchmarks/fine_bound.py -> docs/reports/fine-bound.md."""

import numpy as np
import pytest

from gyroservice.aligners.base import make_aligner
from gyroservice.aligners.coarse import triad_bn
from gyroservice.attitude import attitude_error_ned
from gyroservice.config.profiles import load_sensor_profile
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.quat import exp_so3
from gyroservice.sim import ImuErrors, Pose, simulate_static

FOG100 = load_sensor_profile("fog100")
SITE = Site.from_deg(45.0)


def heading_errors(method, errors, duration_s, runs, profile=None, seed0=0, rate_hz=100.0):
    """Heading errors (rad) and sigmas (rad) over ``runs`` random attitudes at SITE."""
    out = np.zeros((runs, 2))
    for k in range(runs):
        rng = np.random.default_rng(seed0 + k)
        pose = Pose(SITE, rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0, 2 * np.pi))
        al = make_aligner(method, SITE, profile)
        for b in simulate_static(
            pose, errors, rate_hz, duration_s, seed=seed0 + 10_000 + k, block_s=duration_s
        ):
            al.update(b)
        sol = al.solution()
        out[k] = sol.error_ned_rad(pose.C_bn)[2], np.radians(sol.heading_sigma_deg)
    return out[:, 0], out[:, 1]


@pytest.mark.parametrize("arw_dpsh", [0.0005, 0.01])
@pytest.mark.parametrize("duration_s", [10.0, 60.0, 300.0])
def test_fine_noise_part_is_at_the_bound(arw_dpsh, duration_s):
    """Noise only (biases removed), FOG100 accelerometers: the filter's own heading sigma is
    the bound, and the errors it makes have that size. The RMS of 200 runs (10, 60 s) is known to
    +-5 % (1 sigma), of 60 runs (300 s) to +-9 %; the INS filter this replaced was at 1.5-2.8x."""
    arw = np.radians(arw_dpsh) / 60.0
    errors = ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=FOG100.accel_vrw_mps_sqrt_s)
    e, s = heading_errors("fine", errors, duration_s, runs=200 if duration_s < 100 else 60)
    bound = arw / (OMEGA_IE_RAD_S * np.cos(SITE.latitude_rad) * np.sqrt(duration_s))
    rms = float(np.sqrt(np.mean(e**2)))
    assert np.median(s) / bound == pytest.approx(1.0, abs=0.05)
    assert rms / bound < 1.2
    assert 0.8 < rms / np.median(s) < 1.25


def test_fine_sigma_holds_with_bias_drift():
    """FOG100 turn-on biases and bias instability (the simulator's flicker bank), profile
    given: |error| < 2 sigma in 90-98 % of the runs, error/sigma RMS near 1."""
    rng = np.random.default_rng(77)
    z = []
    for k in range(80):
        lat = rng.uniform(-60, 60)
        site = Site.from_deg(lat)
        pose = Pose(site, rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 2 * np.pi))
        errors = ImuErrors.from_profile(FOG100, rng)
        al = make_aligner("fine", site, FOG100)
        for b in simulate_static(pose, errors, 100.0, 120.0, seed=500 + k, block_s=120.0):
            al.update(b)
        sol = al.solution()
        z.append(sol.error_ned_rad(pose.C_bn)[2] / np.radians(sol.heading_sigma_deg))
    z = np.array(z)
    assert 0.88 <= np.mean(np.abs(z) < 2) <= 0.99
    assert 0.75 < np.sqrt(np.mean(z**2)) < 1.25


def test_fine_equals_its_sequential_form():
    """Constant states: the information update with the means is the end of a Kalman filter
    run sample block by block (each block's mean as a measurement, linearised at TRIAD)."""
    errors = ImuErrors(
        gyro_bias_rad_s=np.array([0.01, -0.02, 0.03]) * np.pi / 180 / 3600,
        gyro_arw_rad_sqrt_s=np.radians(0.002) / 60,
        accel_vrw_mps_sqrt_s=2e-4,
    )
    pose = Pose(SITE, 0.05, -0.1, 2.0)
    blocks = list(simulate_static(pose, errors, 100.0, 60.0, seed=5, block_s=1.0))
    al = make_aligner("fine", SITE, FOG100)
    for b in blocks:
        al.update(b)
    sol = al.solution()
    # a sequential Kalman filter over the 60 block means, same model and priors
    acc = al.acc
    est = acc.estimate()
    w, f = est.gyro_rad_s, est.accel_mps2
    C_nb = triad_bn(w, f).T
    prior, _ = al._priors()
    P = np.diag([1e2, 1e2, 1e2, prior[3], prior[5], prior[8]])
    x = np.zeros(6)
    n_per = len(blocks[0])
    R = al._mean_noise_covariance(est, C_nb) * acc.n / n_per
    # the estimator's means are robust (net rotation with the coning term, outlier blocks
    # dropped): on this clean data they differ from the plain means by ~1e-12 rad/s; each
    # block's measurement carries that same shift, so both forms see the same data
    dw, df = w - acc.gyro.mean, f - acc.accel.mean
    for b in blocks:
        r = np.concatenate(
            [
                C_nb @ (b.gyro_rad_s.mean(0) + dw) - al.w_ie,
                C_nb @ (b.accel_mps2.mean(0) + df) - np.array([0.0, 0.0, -al.g_mps2]),
            ]
        )
        S = al.H @ P @ al.H.T + R
        K = np.linalg.solve(S, al.H @ P).T
        x = x + K @ (r - al.H @ x)
        P = (np.eye(6) - K @ al.H) @ P
    C_bn_kf = (exp_so3(-x[0:3]) @ C_nb).T
    # 1e-8 rad: the sequential filter's round-off (its P starts at 1e2 rad^2 and shrinks by
    # ~1e12); the heading sigma here is ~1e-3 rad
    assert np.abs(attitude_error_ned(sol.C_bn, C_bn_kf)).max() < 1e-8
    assert sol.gyro_bias_ned_dph[0] == pytest.approx(x[3] / (np.pi / 180 / 3600), abs=1e-6)
    assert sol.heading_sigma_deg == pytest.approx(
        np.degrees(
            np.sqrt(
                (al.T_true[:, [0, 1, 2]] @ P[0:3, 0:3] @ al.T_true[:, [0, 1, 2]].T)[2, 2]
                + prior[4] / al.w_ie[0] ** 2
                + prior[7] * (al.w_ie[2] / (al.w_ie[0] * al.g_mps2)) ** 2
            )
        ),
        rel=1e-3,
    )
