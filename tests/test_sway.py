"""Method ``sway``: strapdown integration, inertial-frame coarse + zero-displacement filter.

Monte Carlo sizes are CI-sized (8 runs, 100 Hz); docs/reports/bench/sway.md has the full size."""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from gyroservice.aligners.base import make_aligner, methods
from gyroservice.aligners.sway import SwayAligner, SwayOptions
from gyroservice.aligners.sway_model import swaying_base_bound_rad
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.quat import exp_so3, quat_to_dcm
from gyroservice.samples import ImuBlock
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory
from gyroservice.strapdown import BodyFrameIntegrator

DEG = np.pi / 180.0
ARW = 0.001 * DEG / 60.0  # rad/sqrt(s)
VRW = 10e-6 * 9.80665  # m/s/sqrt(s) = 10 ug/sqrt(Hz)
SITE = Site.from_deg(45.0)
NOISE_ONLY = SimpleNamespace(
    gyro_arw_rad_sqrt_s=ARW,
    accel_vrw_mps_sqrt_s=VRW,
    gyro_bias_sigma_rad_s=1e-12,
    accel_bias_sigma_mps2=1e-12,
    gyro_bias_instability_rad_s=0.0,
    accel_bias_instability_mps2=0.0,
)


def still_bound_rad(T_s, site=SITE):
    return ARW / (OMEGA_IE_RAD_S * np.cos(site.latitude_rad) * np.sqrt(T_s))


def sway_bound_rad(T_s, site=SITE):
    return swaying_base_bound_rad(ARW, VRW, site, T_s)


def rms_margin(n_runs, p_fail=0.01):
    """How far above its true value the RMS of ``n_runs`` Gaussian errors can come out:
    n RMS^2 / sigma^2 is chi-square with n degrees of freedom, so this is
    sqrt(chi2_{n, 1 - p_fail} / n) (1.54 for 12 runs at 1 %). A test allowing ratio x
    this fails a correct aligner once in 1 / p_fail seeds."""
    from scipy.stats import chi2

    return float(np.sqrt(chi2.ppf(1.0 - p_fail, n_runs) / n_runs))


def run(traj, errors, T_s, rate_hz=100.0, seed=0, times=(), profile=NOISE_ONLY, **opts):
    """Feed a run; returns {T: (heading error rad, sigma rad)} at each T in ``times`` and the aligner."""
    al = SwayAligner(traj.site, profile, SwayOptions(**opts))
    out = {}
    for b in simulate_trajectory(traj, errors, rate_hz, T_s, seed=seed, block_s=10.0):
        al.update(b)
        T = int(round(al.t_last))
        if T in times:
            s = al.solution()
            out[T] = (attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2], np.radians(s.heading_sigma_deg))
    return out, al


N_RUNS = 12
MC_TIMES = (120, 300)


def monte_carlo(motion, n_runs=N_RUNS, T_s=300.0, times=MC_TIMES):
    errs = {T: [] for T in times}
    sigs = {T: [] for T in times}
    nis = []
    for r in range(n_runs):
        rng = np.random.default_rng(1000 + r)
        traj = Trajectory(
            SITE,
            rng.normal(0, 0.03),
            rng.normal(0, 0.03),
            rng.uniform(0, 2 * np.pi),
            named_motion(motion).with_phases(rng),
        )
        res, al = run(
            traj, ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW), T_s, seed=r, times=times
        )
        for T in times:
            errs[T].append(res[T][0])
            sigs[T].append(res[T][1])
        nis.append(al.solution().details["innovation_nis_mean"])
    out = {T: (np.array(errs[T]), np.array(sigs[T])) for T in times}
    out["nis"] = np.array(nis)
    return out


@pytest.fixture(scope="module")
def mc():
    return {m: monte_carlo(m) for m in ("quay", "settle", "quay-surge", "quay-surge-random")}


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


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
    al_rate = SwayAligner(SITE, NOISE_ONLY, SwayOptions(sampling="rate"))
    for k in range(0, len(t), 1000):
        w, f = traj.truth_rates(t[k : k + 1000])
        al_rate.update(ImuBlock.from_arrays(t[k : k + 1000], w, f))
    (res_inc, _) = run(traj, ImuErrors(), T, times=(120,))
    e_rate = attitude_error_ned(al_rate.solution().C_bn, traj.C_bn(T))
    assert abs(e_rate[2] - res_inc[120][0]) < 1e-5
    assert np.linalg.norm(e_rate) < 2e-5


def test_swaying_base_bound_is_the_cramer_rao_bound_of_the_slope():
    """The closed form against the generalised least squares of the model it solves,
    built independently here: z_k = a + b t_k + (g ARW) random walk + VRW white noise,
    sampled at 0.25 s; var(b) from (X^T K^-1 X)^-1. And its two limits: the still-base
    bound when the accelerometers are perfect, sqrt(12) VRW / (g W cos L T^1.5) when the
    gyros are."""
    g, w_h = SITE.gravity_mps2, OMEGA_IE_RAD_S * np.cos(SITE.latitude_rad)
    for T in (30.0, 120.0, 300.0):
        dt = 0.25
        t = dt * np.arange(1, int(T / dt) + 1)
        K = (g * ARW) ** 2 * np.minimum.outer(t, t) + VRW**2 / dt * np.eye(len(t))
        X = np.column_stack([np.ones_like(t), t])
        var_b = np.linalg.inv(X.T @ np.linalg.solve(K, X))[1, 1]
        gls = np.sqrt(var_b) / (g * w_h)
        assert sway_bound_rad(T) == pytest.approx(gls, rel=1e-3)
        assert swaying_base_bound_rad(ARW, 1e-12, SITE, T) == pytest.approx(still_bound_rad(T), rel=1e-6)
        assert swaying_base_bound_rad(0.0, VRW, SITE, T) == pytest.approx(
            np.sqrt(12.0 / T**3) * VRW / (g * w_h)
        )
    assert sway_bound_rad(120.0) / still_bound_rad(120.0) == pytest.approx(
        1.47, abs=0.01
    )  # FOG, 10 ug/sqrt(Hz)


@pytest.mark.parametrize("motion,limit", [("quay", 1.3), ("settle", 1.5)])
def test_monte_carlo_against_the_swaying_base_bound(mc, motion, limit):
    """R-SWAY's ratios (quay 1.3, settle 1.5) against the bound that holds on a
    swaying base (the still-base bound is not reachable there at 120 s: 1.47x it is
    the Cramer-Rao bound with these accelerometers), at 120 s and 300 s, allowing
    the sampling error of 12 runs' RMS (rms_margin)."""
    for T in MC_TIMES:
        e, _ = mc[motion][T]
        assert rms(e) < limit * rms_margin(N_RUNS) * sway_bound_rad(T), T


NAV_GRADE_VRW = 2e-6 * 9.80665  # m/s/sqrt(s) = 2 ug/sqrt(Hz): quartz pendulous accelerometers


@pytest.mark.parametrize("motion,limit", [("quay", 1.3), ("settle", 1.5)])
def test_issue_ratios_against_the_still_base_bound_with_navigation_grade_accelerometers(motion, limit):
    """R-SWAY's ratios as it states them, against the still-base bound, at 120 s and
    300 s, where the physics allows them: with 2 ug/sqrt(Hz) accelerometers the swaying-base
    bound is 1.06x / 1.02x the still-base bound (with 10 ug/sqrt(Hz), 1.47x at 120 s: out of
    reach of any estimator; docs/reports/bench/sway-accel-grade.md). 12 runs, up to their sampling error."""
    prof = SimpleNamespace(**{**vars(NOISE_ONLY), "accel_vrw_mps_sqrt_s": NAV_GRADE_VRW})
    errs = {T: [] for T in MC_TIMES}
    for r in range(N_RUNS):
        rng = np.random.default_rng(3000 + r)
        traj = Trajectory(
            SITE,
            rng.normal(0, 0.03),
            rng.normal(0, 0.03),
            rng.uniform(0, 2 * np.pi),
            named_motion(motion).with_phases(rng),
        )
        res, _ = run(
            traj,
            ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=NAV_GRADE_VRW),
            300.0,
            seed=r,
            times=MC_TIMES,
            profile=prof,
        )
        for T in MC_TIMES:
            errs[T].append(res[T][0])
    for T in MC_TIMES:
        assert swaying_base_bound_rad(ARW, NAV_GRADE_VRW, SITE, T) < 1.07 * still_bound_rad(T)
        assert rms(errs[T]) < limit * rms_margin(N_RUNS) * still_bound_rad(T), T


@pytest.mark.parametrize("motion", ["quay-surge", "quay-surge-random"])
def test_surge_at_300s(mc, motion):
    """With a 0.2 m / 25 s surge (a sinusoid, and the same as a narrow-band random
    process): 1.3x the still-base bound at 300 s (R-SWAY), up to 12 runs' sampling error."""
    e, _ = mc[motion][300]
    assert rms(e) < 1.3 * rms_margin(N_RUNS) * still_bound_rad(300.0)


def test_surge_at_120s_is_not_lost(mc):
    """At 120 s the surge costs (the bench: ~2x the still-base bound against ~11x with
    the previous single wide oscillator): below 3x here, up to the sampling error."""
    e, _ = mc["quay-surge"][120]
    assert rms(e) < 3.0 * rms_margin(N_RUNS) * still_bound_rad(120.0)


def test_surge_at_60s_answers_from_the_iterated_filter():
    """At 60 s of quay-surge the coarse gate has not passed (the fit is degrees off); the
    answer is the filter over the window re-linearised about its own result (the bench:
    ~10-12x the still-base bound, the coarse fit 66-69x): stage ``fine-provisional`` on
    most runs, its sigma covering the error, the RMS below 20x (6 runs at 50 Hz)."""
    errs, stages = [], []
    for r in range(6):
        rng = np.random.default_rng(2000 + r)
        traj = Trajectory(
            SITE,
            rng.normal(0, 0.03),
            rng.normal(0, 0.03),
            rng.uniform(0, 2 * np.pi),
            named_motion("quay-surge").with_phases(rng),
        )
        res, al = run(
            traj,
            ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW),
            60.0,
            rate_hz=50.0,
            seed=r,
            times=(60,),
        )
        e, sig = res[60]
        stages.append(al.solution().details["stage"])
        assert abs(e) < 3.0 * sig, r
        errs.append(e)
    assert stages.count("fine-provisional") >= 5, stages
    assert al.filter is None  # the provisional filter is not kept: the gate starts the filter
    assert rms(errs) < 20.0 * still_bound_rad(60.0)


def test_timestamp_jitter_keeps_the_filter_caches_bounded():
    """A logger's timestamps jitter by microseconds: the epoch lengths then differ in every
    epoch, and the cached discretisations must not grow with them (nor be rebuilt per epoch)."""
    from gyroservice.aligners import sway_filter

    rng = np.random.default_rng(5)
    traj = Trajectory(SITE, 0.01, -0.02, 1.0, named_motion("quay").with_phases(rng))
    al = SwayAligner(SITE, NOISE_ONLY)
    sway_filter._ins_discretisation.cache_clear()
    for b in simulate_trajectory(
        traj, ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW), 100.0, 120.0, seed=1, block_s=10.0
    ):
        t = b.t_s + rng.uniform(-3e-6, 3e-6, len(b))
        al.update(ImuBlock(t, b.gyro_rad_s, b.accel_mps2, b.valid))
    s = al.solution()
    assert s.details["stage"] == "fine"
    assert sway_filter._ins_discretisation.cache_info().misses <= 3  # built once per 10 us of epoch length
    assert len(al.filter._ins_cache) <= 3 and len(al.filter._osc_cache) <= 3
    assert abs(attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2]) < 3.0 * np.radians(s.heading_sigma_deg)


def test_sigma_coverage(mc):
    """|err| < 2 sigma in 85-100 % of the 96 cases here (issue: 90-98 %; the bench has
    the full count), and the sigma not inflated beyond use (median sigma below 2.5 x
    the RMS error)."""
    err = np.concatenate([mc[m][T][0] for m in mc for T in MC_TIMES])
    sig = np.concatenate([mc[m][T][1] for m in mc for T in MC_TIMES])
    assert 0.85 <= np.mean(np.abs(err) < 2 * sig) <= 1.0
    for m in mc:
        e, s = mc[m][300]
        assert np.median(s) < 2.5 * rms(e), m


def test_innovations_are_not_larger_than_the_filter_predicts(mc):
    """Normalised innovations (nu^2 / S, mean over the epochs, per n0 axis) at most ~1:
    the filter's displacement and noise models cover what the data do (a mean above 1
    is an unmodelled signal: the heave leaking into east in n0 before the model moved
    to the local frame gave 5 at 300 s)."""
    for m in mc:
        assert mc[m]["nis"].max() < 1.5, m


def test_too_little_data_is_a_clear_error():
    from gyroservice.errors import AlignmentError

    al = SwayAligner(SITE)
    t = np.arange(1, 201) / 100.0
    w, f = Trajectory(SITE).truth_rates(t)
    al.update(ImuBlock.from_arrays(t, w, f))
    with pytest.raises(AlignmentError, match="too little data"):
        al.solution()


def test_cli_simulate_motion_then_align(tmp_path):
    csv = tmp_path / "quay.csv"
    cmd = [sys.executable, "-m", "gyroservice"]
    out = subprocess.run(
        cmd
        + [
            "simulate",
            "--motion",
            "quay",
            "--duration",
            "120",
            "--lat",
            "55",
            "--heading",
            "200",
            "--sensor",
            "fog100",
            "--output",
            str(csv),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    truth = json.loads(out.stdout)["truth"]
    assert truth["at_last_sample"]
    res = subprocess.run(
        cmd + ["align", str(csv), "--lat", "55", "--method", "sway", "--sensor", "fog100", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    sol = json.loads(res.stdout)
    d = (sol["heading_deg"] - truth["heading_deg"] + 180) % 360 - 180
    assert abs(d) < 3 * sol["heading_sigma_deg"]
    assert abs(sol["roll_deg"] - truth["roll_deg"]) < 0.05  # the roll at the last sample, not the mean
    static = subprocess.run(
        cmd + ["align", str(csv), "--lat", "55", "--method", "coarse"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert (
        static.returncode == 2
        and "swaying base" in static.stderr
        and "method coarse needs a still base" in static.stderr
    )


def test_coning_correction_on_coning_motion():
    """Roll and pitch at the same period, 90 deg apart: a coning motion whose
    uncorrected integration drifts about the third axis; the two-sample correction
    removes it (100 Hz, 30 s)."""
    from gyroservice.sim.trajectory import Motion, Sinusoid

    cone = Motion(
        roll=(Sinusoid(np.radians(5.0), 2.0, 0.0),), pitch=(Sinusoid(np.radians(5.0), 2.0, np.pi / 2),)
    )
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
    for k, clean in enumerate(simulate_trajectory(traj, ImuErrors(), 100.0, 90.0, block_s=10.0)):
        valid = clean.valid.copy()
        b = clean
        if k == 3:
            valid[500] = False
            b = ImuBlock(clean.t_s, np.where(valid[:, None], clean.gyro_rad_s, 1e3), clean.accel_mps2, valid)
        al.update(b)
    s = al.solution()
    assert s.details["invalid_samples_held"] == 1
    assert abs(attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2]) < 1e-3


def test_displacement_model_takes_the_period_and_size_the_data_show():
    """The filter's displacement model per local axis (N, E, D) comes from the coarse
    residuals: on quay-surge the horizontal period is the surge's (25 s) and its RMS
    the surge's 0.2 / sqrt(2) m, the vertical the heave's (8 s, 0.3 / sqrt(2) m)."""
    traj = Trajectory(SITE, 0.01, 0.02, np.radians(70.0), named_motion("quay-surge"))
    _, al = run(traj, ImuErrors(gyro_arw_rad_sqrt_s=ARW, accel_vrw_mps_sqrt_s=VRW), 200.0)
    model = al.solution().details["displacement_model"]
    np.testing.assert_allclose(model["period_s"], [25.0, 25.0, 8.0], rtol=0.1)
    np.testing.assert_allclose(
        model["sigma_m"], [0.2 / np.sqrt(2), 0.2 / np.sqrt(2), 0.3 / np.sqrt(2)], rtol=0.15
    )
