"""The heading sigma on the noise of real units, and every method on integer-count increments.

- the value lattice of count data is found (the quantum a motion gate needs to tell a count
  step from vibration), and continuous data has none;
- every static method and ``sway`` accept increments quantised to integer counts with the
  remainder carried, at and below one count of noise, and their sigma covers the error;
- ``sway``'s filter takes its white noise from the innovations when the high-rate measurement
  holds vibration and quantisation that do not accumulate (a bank of noise hypotheses), and is
  one filter, unchanged, when the measured noise is at the floor;
- on the PSINS laser-gyro recording (parked vehicle, engine running; skipped without it)
  ``sway`` is within 0.5 / 0.3 deg of the independent reference at 120 / 300 s with a sigma
  of at most 1.0 / 0.5 deg that covers the error.

Truth: PyPI python-ins (tests/helpers/imu_errors.py) for the static cases, the project simulator (its
increments checked against python-ins in test_trajectory) for the swaying ones.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gyroservice.aligners.base import make_aligner
from gyroservice.aligners.sway import SwayAligner
from gyroservice.attitude import attitude_error_ned
from gyroservice.constants import RAD_PER_ARCSEC
from gyroservice.earth import Site
from gyroservice.samples import ImuBlock
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Motion, Sinusoid, Trajectory, named_motion, simulate_trajectory
from gyroservice.stats import carried_quantisation_spread, value_quantum
from tests.helpers.imu_errors import (
    FOG_ARW_RAD_SQRT_S,
    FOG_VRW_MPS_SQRT_S,
    UG,
    heading_sigma_bound_rad,
    make_case,
    quantise,
)
from tests.helpers.robust_common import run

GYRO_COUNT_RAD = 0.1 * RAD_PER_ARCSEC  # the PSINS laser-gyro unit's counts
ACCEL_COUNT_MPS = 125.0 * UG
NOISE_ONLY = SimpleNamespace(
    gyro_arw_rad_sqrt_s=FOG_ARW_RAD_SQRT_S,
    accel_vrw_mps_sqrt_s=FOG_VRW_MPS_SQRT_S,
    gyro_bias_sigma_rad_s=1e-12,
    accel_bias_sigma_mps2=1e-12,
    gyro_bias_instability_rad_s=0.0,
    accel_bias_instability_mps2=0.0,
    gyro_scale_factor_sigma_ppm=None,
    gyro_misalignment_sigma_arcsec=None,
    accel_scale_factor_sigma_ppm=None,
    accel_misalignment_sigma_arcsec=None,
)
REFERENCE_HEADING_DEG = 90.6  # PSINS inertial-frame, Kalman and compass-loop alignments, within 0.09 deg
LASERGYRO_SITE = Site.from_deg(34.246048, 108.909664, 380.0)


def _counts(
    block: ImuBlock, gyro_lsb: float = GYRO_COUNT_RAD, accel_lsb: float = ACCEL_COUNT_MPS
) -> ImuBlock:
    dt = float(block.t_s[1] - block.t_s[0])
    return ImuBlock.from_arrays(
        block.t_s,
        quantise(block.gyro_rad_s, gyro_lsb, dt, True),
        quantise(block.accel_mps2, accel_lsb, dt, True),
    )


def _vibration(rng, t_s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Engine lines (13-46 Hz): 2 arcsec rms per axis of angle about one random axis per line (a
    returning oscillation: no coning) and 5 mg of specific force per line and axis, as interval
    means."""
    g = np.zeros((len(t_s), 3))
    f = np.zeros((len(t_s), 3))
    for hz in (13.0, 23.0, 31.0, 46.0):
        w = 2 * np.pi * hz
        u = rng.standard_normal(3)
        u *= np.sqrt(3.0) / np.linalg.norm(u)  # about one axis per line: no coning (the attitude returns)
        p = rng.uniform(0, 2 * np.pi)
        q = rng.uniform(0, 2 * np.pi, 3)
        g += 2.0 * RAD_PER_ARCSEC * np.outer(np.sin(w * t_s + p) - np.sin(w * (t_s - dt) + p), u) / dt
        f += 5e-3 * 9.80665 * np.sin(w * t_s[:, None] + q)
    return g, f


# ------------------------------------------------------------------ the value lattice
def test_value_quantum_finds_the_counts_and_nothing_in_continuous_data():
    rng = np.random.default_rng(3)
    case = make_case(rng, duration_s=20.0)
    dt = 0.01
    lsb = np.repeat([GYRO_COUNT_RAD / dt, ACCEL_COUNT_MPS / dt], 3)
    q = _counts(case.block)
    found = value_quantum(np.hstack([q.gyro_rad_s, q.accel_mps2]))
    # still: a gyro axis that sees one count of Earth rate and 0.06 count of noise shows one
    # magnitude only (undetermined, 0); the others are found exactly
    seen = found > 0
    assert seen[2:].all()
    np.testing.assert_allclose(found[seen], lsb[seen], rtol=1e-9)
    # vibrating: every channel shows its lattice
    vg, va = _vibration(rng, case.block.t_s, dt)
    qv = _counts(ImuBlock.from_arrays(case.block.t_s, case.block.gyro_rad_s + vg, case.block.accel_mps2 + va))
    np.testing.assert_allclose(value_quantum(np.hstack([qv.gyro_rad_s, qv.accel_mps2])), lsb, rtol=1e-9)
    assert np.all(value_quantum(np.hstack([case.block.gyro_rad_s, case.block.accel_mps2])) == 0.0)
    # a constant channel (one magnitude) proves nothing; two levels off one lattice are none
    assert np.all(value_quantum(np.tile([1.0, 0.0, -1.0], (50, 1))) == 0.0)
    assert value_quantum(np.array([[0.3], [1.0], [0.3], [-1.0]]))[0] == 0.0
    assert value_quantum(np.array([[0.5], [1.0], [-1.5], [0.0]]))[0] == pytest.approx(0.5)


def test_carried_quantisation_spread_bounds_the_per_sample_spread():
    rng = np.random.default_rng(4)
    case = make_case(rng, duration_s=30.0)
    q = _counts(case.block)
    lsb_rate = ACCEL_COUNT_MPS / 0.01
    added = np.std(q.accel_mps2 - case.block.accel_mps2, axis=0)
    assert np.all(added <= carried_quantisation_spread(lsb_rate) * 1.05)
    assert np.all(added >= 0.5 * carried_quantisation_spread(lsb_rate))  # a count step is there, not noise


# ------------------------------------------------------------------ every method on counts
@pytest.mark.parametrize("method", ["coarse", "coarse-direct", "differential", "fine"])
@pytest.mark.parametrize("vibrating", [False, True])
def test_static_methods_accept_counts_and_their_sigma_holds(method, vibrating):
    """20 runs of 120 s: 0.06 count of gyro noise per sample (far below one count), Earth rate
    1.5 counts per sample; with engine vibration on top when ``vibrating``. The sigma stays at
    the white-noise bound (0.8-1.3x: the counts and the vibration do not accumulate) and covers
    (|err| < 2 sigma in at least 17 of 20; |err| < 3.5 sigma in all)."""
    ratios, sigmas = [], []
    for k in range(20):
        rng = np.random.default_rng(900 + k)
        case = make_case(rng, duration_s=120.0)
        if vibrating:
            vg, va = _vibration(rng, case.block.t_s, 0.01)
            case.block = ImuBlock.from_arrays(
                case.block.t_s, case.block.gyro_rad_s + vg, case.block.accel_mps2 + va
            )
        case.block = _counts(case.block)
        e, s, sol = run(method, case, profile=NOISE_ONLY)
        assert np.isfinite(sol.heading_deg) and s > 0
        ratios.append(e / s)
        sigmas.append(s)
    r = np.abs(np.array(ratios))
    bound = heading_sigma_bound_rad(FOG_ARW_RAD_SQRT_S, 45.0, 120.0)
    assert 0.8 < np.mean(sigmas) / bound < 1.3, np.mean(sigmas) / bound
    assert np.sum(r < 2.0) >= 17 and r.max() < 3.5, r


# ------------------------------------------------------------------ sway
ROCKING = Motion(
    roll=(Sinusoid(np.radians(0.05), 1 / 1.8, 0.0),),
    pitch=(Sinusoid(np.radians(0.03), 0.6, 1.0),),
    heave=(Sinusoid(0.002, 0.5, 2.0),),
)


def _sway(seed: int, motion: Motion, vibrating: bool, T_s: float = 120.0, counts: bool = True):
    rng = np.random.default_rng(seed)
    site = Site.from_deg(45.0)
    traj = Trajectory(
        site, rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0, 2 * np.pi), motion.with_phases(rng)
    )
    errors = ImuErrors(gyro_arw_rad_sqrt_s=FOG_ARW_RAD_SQRT_S, accel_vrw_mps_sqrt_s=FOG_VRW_MPS_SQRT_S)
    blk = ImuBlock.concat(list(simulate_trajectory(traj, errors, 100.0, T_s, seed=seed, block_s=10.0)))
    if vibrating:
        vg, va = _vibration(rng, blk.t_s, 0.01)
        blk = ImuBlock.from_arrays(blk.t_s, blk.gyro_rad_s + vg, blk.accel_mps2 + va)
    if counts:
        blk = _counts(blk)
    al = SwayAligner(site, NOISE_ONLY)
    for i in range(0, len(blk), 1000):
        al.update(blk.select(slice(i, i + 1000)))
    s = al.solution()
    return (
        float(attitude_error_ned(s.C_bn, traj.C_bn(al.t_last))[2]),
        float(np.radians(s.heading_sigma_deg)),
        s,
        al,
    )


def test_sway_on_white_noise_is_one_filter():
    """Measured noise at the floor: one hypothesis, the filter of before (every bench)."""
    _, _, s, al = _sway(11, named_motion("quay"), vibrating=False, counts=False)
    assert len(al.bank) == 1 and s.details["white_noise_used"]["scale_of_measured"] == 1.0
    assert "as the innovations show it" not in s.sigma_basis


def test_sway_sigma_on_a_vibrating_rocking_base_is_not_inflated():
    """Engine lines and counts on a 1.8 Hz rocking base: the high-rate white noise reads them
    as 100x the sensor's; the bank's innovations bring the sigma back to within 3x the
    swaying-base bound (it was 30-40x), and it covers (6 runs, |err| < 3 sigma each)."""
    from gyroservice.aligners.sway_model import swaying_base_bound_rad

    bound = swaying_base_bound_rad(FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, Site.from_deg(45.0), 120.0)
    for seed in range(6):
        e, s, sol, _al = _sway(300 + seed, ROCKING, vibrating=True)
        scale = sol.details["white_noise_used"]["scale_of_measured"]
        assert len(sol.details["noise_hypotheses"]) >= 2 and scale < 0.1, sol.details["noise_hypotheses"]
        assert s < 3.0 * bound, (seed, s / bound)
        assert abs(e) < 3.0 * s, (seed, e / s)


def _realdata_dir() -> Path | None:
    env = os.environ.get("GYROSERVICE_REALDATA_DIR")
    for d in ([Path(env)] if env else []) + [
        Path(__file__).resolve().parent.parent.parent / "shared" / "realdata"
    ]:
        if (d / "lg300.csv").is_file():
            return d
    return None


@pytest.mark.skipif(
    _realdata_dir() is None,
    reason="the PSINS laser-gyro recording is not here: set "
    "GYROSERVICE_REALDATA_DIR to the directory holding lg300.csv (it may not be committed)",
)
def test_sway_on_the_laser_gyro_recording():
    d = np.loadtxt(_realdata_dir() / "lg300.csv", delimiter=",", skiprows=1)  # type: ignore[operator]
    blk = ImuBlock.from_arrays(d[:, 0], d[:, 1:4], d[:, 4:7])
    al = make_aligner("sway", LASERGYRO_SITE)
    got = {}
    for i in range(0, len(blk), 1000):
        al.update(blk.select(slice(i, i + 1000)))
        T = int(round(al.t_last))
        if T in (120, 300):
            got[T] = al.solution()
    for T, tol, max_sigma in ((120, 0.5, 1.0), (300, 0.3, 0.5)):
        s = got[T]
        err = (s.heading_deg - REFERENCE_HEADING_DEG + 180.0) % 360.0 - 180.0
        assert abs(err) < tol, (T, s.heading_deg)
        assert s.heading_sigma_deg <= max_sigma, (T, s.heading_sigma_deg)
        assert abs(err) <= 3.0 * s.heading_sigma_deg + 0.09, (
            T,
            err,
            s.heading_sigma_deg,
        )  # 0.09: the reference's spread
        assert "as the innovations show it" in s.sigma_basis


@pytest.mark.parametrize("counts", [False, True])
def test_sway_keeps_the_measured_noise_of_a_white_noisy_gyro(counts):
    """The innovations hardly see the gyros' noise, so a gyro whose high-rate noise is white
    (10x the FOG-class default here, no profile) keeps its measured ARW, with counts on top
    too (their share falls with the time scale, the white noise's does not): the bank may not
    talk it down to the default."""
    rng = np.random.default_rng(21)
    site = Site.from_deg(45.0)
    arw = 10 * FOG_ARW_RAD_SQRT_S
    traj = Trajectory(site, 0.01, -0.02, rng.uniform(0, 2 * np.pi), named_motion("quay").with_phases(rng))
    blk = ImuBlock.concat(
        list(
            simulate_trajectory(
                traj,
                ImuErrors(gyro_arw_rad_sqrt_s=arw, accel_vrw_mps_sqrt_s=FOG_VRW_MPS_SQRT_S),
                100.0,
                120.0,
                seed=21,
            )
        )
    )
    if counts:
        blk = _counts(blk)
    al = SwayAligner(site, None)
    for i in range(0, len(blk), 1000):
        al.update(blk.select(slice(i, i + 1000)))
    used = al.solution().details["white_noise_used"]["gyro_rad_sqrt_s"]
    assert used >= 0.9 * arw, used / arw


def test_sway_on_the_parked_engine_base_of_the_independent_truth():
    """tests/helpers' parked vehicle (python-ins truth: narrow-band suspension rocking, tilt
    steps once a minute, engine lines at 15/23/46 Hz) with the RLG-like unit (its counts,
    carried): its gyros' high-rate noise is dominated by the lines (D2/D1 ~5: not white), so
    it is scaled with the bank; the sigma is a few times the error instead of ~30x (1.3-1.7
    deg before), and covers (4 runs at 120 s, |err| < 3 sigma each, sigma <= 0.5 deg)."""
    from tests.helpers.bases import make_base
    from tests.helpers.sensor import SENSORS

    s_model = SENSORS["rlg-real"]
    profile = SimpleNamespace(
        **{
            **vars(NOISE_ONLY),
            "gyro_arw_rad_sqrt_s": s_model.arw_rad_sqrt_s,
            "accel_vrw_mps_sqrt_s": s_model.vrw_mps_sqrt_s,
        }
    )
    site = Site.from_deg(45.0)
    for seed in range(4):
        t, g, a, truth = make_base("parked-engine", duration_s=120.0, seed=seed, sensor="rlg-real")
        al = make_aligner("sway", site, profile)
        blk = ImuBlock.from_arrays(t, g, a)
        for i in range(0, len(blk), 1000):
            al.update(blk.select(slice(i, i + 1000)))
        sol = al.solution()
        e = float(attitude_error_ned(sol.C_bn, truth.C_bn())[2])
        s = float(np.radians(sol.heading_sigma_deg))
        assert not al.gyro_noise_white() and sol.details["white_noise_used"]["scale_of_measured"] < 0.5
        assert sol.heading_sigma_deg <= 0.5, (seed, sol.heading_sigma_deg)
        assert abs(e) < 3.0 * s, (seed, e / s)
