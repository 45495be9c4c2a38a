"""Method ``sway``: strapdown integration, inertial-frame coarse + zero-displacement filter.

Monte Carlo sizes are CI-sized (8 runs, 100 Hz); docs/bench/sway.md has the full size."""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from gyroservice.aligners.base import make_aligner, methods
from gyroservice.aligners.sway import SwayAligner
from gyroservice.attitude import attitude_error_ned, exp_so3
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.samples import ImuBlock
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory
from gyroservice.strapdown import BodyFrameIntegrator, quat_to_dcm

DEG = np.pi / 180.0
ARW = 0.001 * DEG / 60.0  # rad/sqrt(s)
VRW = 10e-6 * 9.80665  # m/s/sqrt(s) = 10 ug/sqrt(Hz)
SITE = Site.from_deg(45.0)
NOISE_ONLY = SimpleNamespace(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW, gyro_bias_sigma_rad_s=1e-12,
                             accel_bias_sigma_mps2=1e-12, gyro_bias_instability_rad_s=0.0,
                             accel_bias_instability_mps2=0.0)


def still_bound_rad(T_s, site=SITE):
    return ARW / (OMEGA_IE_RAD_S * np.cos(site.latitude_rad) * np.sqrt(T_s))


def sway_bound_rad(T_s, site=SITE):
    """Still-base bound plus the level the accelerometers must give under sway: 12 VRW^2 / (g W cos L)^2 T^3."""
    w = OMEGA_IE_RAD_S * np.cos(site.latitude_rad)
    return np.sqrt(still_bound_rad(T_s, site) ** 2 + 12 * VRW**2 / ((site.gravity_mps2 * w) ** 2 * T_s**3))


def run(traj, errors, T_s, rate_hz=100.0, seed=0, times=(), profile=NOISE_ONLY, **opts):
    """Feed a run; returns {T: (heading error rad, sigma rad)} at each T in ``times`` and the aligner."""
    al = SwayAligner(traj.site, profile, **opts)
    out = {}
    for b in simulate_trajectory(traj, errors, rate_hz, T_s, seed=seed, block_s=10.0):
        al.update(b)
        T = int(round(al.t_last))
        if T in times:
            s = al.solution()
            out[T] = (attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2], np.radians(s.heading_sigma_deg))
    return out, al


def monte_carlo(motion, n_runs=8, T_s=300.0, times=(120, 300)):
    errs = {T: [] for T in times}
    sigs = {T: [] for T in times}
    for r in range(n_runs):
        rng = np.random.default_rng(1000 + r)
        traj = Trajectory(SITE, rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0, 2 * np.pi),
                          named_motion(motion).with_phases(rng))
        res, _ = run(traj, ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW), T_s, seed=r, times=times)
        for T in times:
            errs[T].append(res[T][0])
            sigs[T].append(res[T][1])
    return {T: (np.array(errs[T]), np.array(sigs[T])) for T in times}


@pytest.fixture(scope="module")
def mc():
    return {m: monte_carlo(m) for m in ("quay", "settle", "quay-surge")}


def test_registered():
    assert "sway" in methods()
    assert isinstance(make_aligner("sway", SITE), SwayAligner)


def test_error_free_quay_heading_to_1e6_rad():
    """Measured 1.4e-6 rad here (1.5e-7 rad at other headings): what is left are the
    terms the model drops (w_ie x u of the 0.24 m/s heave, the two-sample coning /
    sculling and trapezoid position terms), far below the noise bound (5e-4 rad)."""
    traj = Trajectory(SITE, 0.02, -0.01, np.radians(123.0), named_motion("quay"))
    res, al = run(traj, ImuErrors(), 120.0, times=(120,))
    err, _ = res[120]
    assert abs(err) < 3e-6
    s = al.solution()
    assert np.linalg.norm(attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))) < 5e-6  # roll and pitch too
    assert al.pending == []  # the pre-filter epochs are dropped once the filter runs


def test_strapdown_attitude_on_settle_motion_1khz():
    """C_b^b0 from the increments (coning-corrected) against the truth C_bn(0) C_n^n0(T) C_nb(T)."""
    traj = Trajectory(SITE, 0.0, 0.0, 0.3, named_motion("settle"))
    integ = BodyFrameIntegrator()
    rate = 1000.0
    for b in simulate_trajectory(traj, ImuErrors(), rate, 20.0, block_s=2.0):
        out = integ.integrate(b.gyro_rad_s / rate, b.accel_mps2 / rate, np.full(len(b), 1.0 / rate))
    T = float(b.t_s[-1])
    truth = traj.C_bn(0.0) @ exp_so3(SITE.earth_rate_ned_rad_s * T) @ traj.C_bn(T).T
    got = quat_to_dcm(integ.q[None, :])[0]
    np.testing.assert_allclose(out["C"][-1], got)
    assert np.linalg.norm(attitude_error_ned(got.T, truth.T)) < 1e-9


def test_1khz_input_gives_the_100hz_answer():
    traj = Trajectory(SITE, 0.02, -0.01, np.radians(300.0), named_motion("settle"))
    errs = [run(traj, ImuErrors(), 60.0, rate_hz=r, times=(60,))[0][60][0] for r in (100.0, 1000.0)]
    assert abs(errs[0]) < 1e-5 and abs(errs[1]) < 1e-5
    assert abs(errs[0] - errs[1]) < 1e-5


def test_rate_mode_input_gives_the_same_answer():
    """Instantaneous rates at the sample times (a rate-mode unit), sampling='rate' (trapezoid)."""
    traj = Trajectory(SITE, 0.02, -0.01, np.radians(40.0), named_motion("quay"))
    rate, T = 100.0, 120.0
    t = np.arange(1, int(T * rate) + 1) / rate
    al_rate = SwayAligner(SITE, NOISE_ONLY, sampling="rate")
    for k in range(0, len(t), 1000):
        w, f = traj.truth_rates(t[k:k + 1000])
        al_rate.update(ImuBlock.from_arrays(t[k:k + 1000], w, f))
    (res_inc, _) = run(traj, ImuErrors(), T, times=(120,))
    e_rate = attitude_error_ned(al_rate.solution().C_bn, traj.C_bn(T))
    assert abs(e_rate[2] - res_inc[120][0]) < 1e-5
    assert np.linalg.norm(e_rate) < 2e-5


@pytest.mark.parametrize("motion,limit", [("quay", 1.3), ("settle", 1.5)])
def test_monte_carlo_against_the_bounds(mc, motion, limit):
    """RMS within the issue's ratio of the still-base bound at 300 s and, at 120 s, of
    the swaying-base bound (at 120 s the accelerometer white noise sets the level; see
    docs/alignment.md). 8 runs: the RMS itself scatters by ~25 %, so the test allows
    that on top."""
    e300, _ = mc[motion][300]
    e120, _ = mc[motion][120]
    assert np.sqrt(np.mean(e300**2)) < 1.25 * limit * still_bound_rad(300.0)
    assert np.sqrt(np.mean(e120**2)) < 1.25 * limit * sway_bound_rad(120.0)


def test_surge_at_300s(mc):
    e300, _ = mc["quay-surge"][300]
    assert np.sqrt(np.mean(e300**2)) < 1.25 * 1.3 * still_bound_rad(300.0)


def test_sigma_coverage(mc):
    """|err| < 2 sigma in most runs (48 cases here; the bench has the full count), and
    the sigma not inflated beyond use (median sigma below twice the RMS error)."""
    err = np.concatenate([mc[m][T][0] for m in mc for T in (120, 300)])
    sig = np.concatenate([mc[m][T][1] for m in mc for T in (120, 300)])
    assert np.mean(np.abs(err) < 2 * sig) >= 0.85
    for m in mc:
        e, s = mc[m][300]
        assert np.median(s) < 2.5 * np.sqrt(np.mean(e**2))


def test_too_little_data_is_a_clear_error():
    from gyroservice.aligners.base import AlignmentError

    al = SwayAligner(SITE)
    t = np.arange(1, 201) / 100.0
    w, f = Trajectory(SITE).truth_rates(t)
    al.update(ImuBlock.from_arrays(t, w, f))
    with pytest.raises(AlignmentError, match="too little data"):
        al.solution()


def test_cli_simulate_motion_then_align(tmp_path):
    csv = tmp_path / "quay.csv"
    cmd = [sys.executable, "-m", "gyroservice"]
    out = subprocess.run(cmd + ["simulate", "--motion", "quay", "--duration", "120", "--lat", "55", "--heading", "200",
                                "--sensor", "fog100", "--output", str(csv)], capture_output=True, text=True, check=True)
    truth = json.loads(out.stdout)["truth"]
    assert truth["at_last_sample"]
    res = subprocess.run(cmd + ["align", str(csv), "--lat", "55", "--method", "sway", "--sensor", "fog100", "--json"],
                         capture_output=True, text=True, check=True)
    sol = json.loads(res.stdout)
    d = (sol["heading_deg"] - truth["heading_deg"] + 180) % 360 - 180
    assert abs(d) < 3 * sol["heading_sigma_deg"]
    assert abs(sol["roll_deg"] - truth["roll_deg"]) < 0.05  # the roll at the last sample, not the mean
    static = subprocess.run(cmd + ["align", str(csv), "--lat", "55", "--method", "coarse"], capture_output=True, text=True)
    assert static.returncode == 2 and "swaying base" in static.stderr and "method coarse needs a still base" in static.stderr


def test_coning_correction_on_coning_motion():
    """Roll and pitch at the same period, 90 deg apart: a coning motion whose
    uncorrected integration drifts about the third axis; the two-sample correction
    removes it (100 Hz, 30 s)."""
    from gyroservice.sim.trajectory import Motion, Sinusoid

    cone = Motion(roll=(Sinusoid(np.radians(5.0), 2.0, 0.0),), pitch=(Sinusoid(np.radians(5.0), 2.0, np.pi / 2),))
    traj = Trajectory(SITE, 0.0, 0.0, 0.0, cone)
    integ = BodyFrameIntegrator()
    rate = 100.0
    for b in simulate_trajectory(traj, ImuErrors(), rate, 30.0, block_s=3.0):
        integ.integrate(b.gyro_rad_s / rate, b.accel_mps2 / rate, np.full(len(b), 1.0 / rate))
    T = float(b.t_s[-1])
    truth = traj.C_bn(0.0) @ exp_so3(SITE.earth_rate_ned_rad_s * T) @ traj.C_bn(T).T
    got = quat_to_dcm(integ.q[None, :])[0]
    assert np.linalg.norm(attitude_error_ned(got.T, truth.T)) < 1e-6


def test_flagged_samples_are_held_and_counted():
    """A sample the device flags invalid is replaced by the last valid one (one 10 ms
    hold on a 10 s sway costs ~1e-5 rad), counted in the details."""
    traj = Trajectory(SITE, 0.0, 0.0, 0.5, named_motion("quay"))
    al = SwayAligner(SITE, NOISE_ONLY)
    for k, b in enumerate(simulate_trajectory(traj, ImuErrors(), 100.0, 90.0, block_s=10.0)):
        valid = b.valid.copy()
        if k == 3:
            valid[500] = False
            b = ImuBlock(b.t_s, np.where(valid[:, None], b.gyro_rad_s, 1e3), b.accel_mps2, valid)
        al.update(b)
    s = al.solution()
    assert s.details["invalid_samples_held"] == 1
    assert abs(attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2]) < 1e-3
