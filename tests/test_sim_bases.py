"""The product simulator's real bases (gyroservice.sim): the new motion terms against an
independent generator (PyPI python-ins), their derivatives, the random sea's spectrum, the
integer-count quantiser and the bias steps of the error model, and the simulate command's
flags for them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gyroservice.cli import main
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.imu import IncrementQuantiser
from gyroservice.sim.trajectory import (
    NAMED_MOTIONS,
    Burst,
    Cruise,
    Motion,
    Sinusoid,
    SmoothStep,
    Trajectory,
    named_motion,
    random_sea,
    sea_spectrum,
    simulate_trajectory,
)

pyins_sim = pytest.importorskip("pyins.sim", reason="python-ins is a test dependency ([test] extra)")

ARCSEC = np.pi / 180 / 3600
UG = 9.80665e-6


def _pyins_increments(traj: Trajectory, duration_s: float, rate_hz: float, oversample: int = 1):
    """pyins' increments of the same trajectory (generated at ``oversample`` x the rate and summed)."""
    fine = rate_hz * oversample
    t = np.arange(int(round(duration_s * fine)) + 1) / fine
    st = traj.state(t)
    (r, p, y), _ = traj.euler_rad(t)
    lla = np.column_stack([np.degrees(st["lat"]), np.degrees(st["lon"]), st["h"]])
    _, imu = pyins_sim.generate_imu(
        t, lla, np.degrees(np.column_stack([r, p, y])), st["v_n"], sensor_type="increment"
    )
    v = imu.values[1:]
    v = v.reshape(-1, oversample, 6).sum(axis=1)
    return t[oversample::oversample], v[:, :3], v[:, 3:]


@pytest.mark.parametrize(
    "motion, duration_s, oversample, tol",
    [
        ("boarding", 40.0, 10, 2e-5),
        ("moored-yaw", 20.0, 1, 1e-6),
        ("moored-yaw-random", 20.0, 1, 1e-6),
        ("parked-engine", 10.0, 20, 1e-4),
        ("travel", 40.0, 1, 1e-6),
    ],
)
def test_new_motions_match_pyins(motion, duration_s, oversample, tol):
    """Increments of the new terms (knocks, steps, engine lines to 42 Hz with the subdivided
    quadrature, a random sea, a speed-up to 5 m/s) agree with pyins' own integration of the
    same trajectory: relative difference per sample below ``tol`` (pyins' spline is the
    limit for the fast terms, hence its oversampling)."""
    m = (
        Motion(surge=(Cruise(5.0, 5.0, 20.0),), roll=(Sinusoid(0.03, 9.0),))
        if motion == "travel"
        else named_motion(motion)
    )
    if motion == "parked-engine":  # put a tilt step inside the window
        m = m + Motion(roll=(SmoothStep(np.radians(0.2), 4.0, 2.0),))
    traj = Trajectory(
        Site.from_deg(34.0, 108.0, 380.0), np.radians(1.0), np.radians(-2.0), np.radians(90.6), m
    )
    t_end, g_ref, a_ref = _pyins_increments(traj, duration_s, 100.0, oversample)
    dth, dv = traj.increments(t_end, 0.01)
    rel_g = np.linalg.norm(dth - g_ref, axis=1) / np.linalg.norm(g_ref, axis=1)
    rel_a = np.linalg.norm(dv - a_ref, axis=1) / np.linalg.norm(a_ref, axis=1)
    assert rel_g.max() < tol and rel_a.max() < tol, (rel_g.max(), rel_a.max())


@pytest.mark.parametrize(
    "term",
    [
        SmoothStep(0.3, 1.0, 2.0),
        Burst(0.02, 2.0, 5.0, 0.3, 0.4),
        Cruise(5.0, 1.0, 2.0, 4.0),
        Sinusoid(0.1, 3.0, 0.2),
    ],
)
def test_term_derivatives_are_consistent(term):
    """Central differences of the value and rate (step 1e-4 s; truncation error < 1e-5 of the
    scale, 2e-4 where the third derivative jumps) match the analytic rate and acceleration."""
    t = np.linspace(-1.0, 8.0, 90001)
    h = t[1] - t[0]
    x, xd, xdd = term.derivatives(t)
    np.testing.assert_allclose(
        (x[2:] - x[:-2]) / (2 * h), xd[1:-1], rtol=0, atol=1e-5 * max(1.0, np.abs(xd).max())
    )
    np.testing.assert_allclose(
        (xd[2:] - xd[:-2]) / (2 * h), xdd[1:-1], rtol=0, atol=2e-4 * max(1.0, np.abs(xdd).max())
    )


def test_cruise_travels_and_stops():
    c = Cruise(5.0, 10.0, 20.0, stop_s=100.0)
    x, v, _ = c.derivatives(np.array([0.0, 10.0, 30.0, 100.0, 120.0, 200.0]))
    np.testing.assert_allclose(v, [0, 0, 5, 5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(x[-1], 5.0 * 90.0, rtol=1e-12)  # half ramps at both ends: 5 m/s x (100 - 10) s


def test_random_sea_peaks_at_the_period_with_the_sinusoids_variance():
    """sea_spectrum: the variance of the sinusoid it replaces, power within 0.7-1.6 f0, peak
    within 10 % of f0, a wandering envelope and no repetition within a long run."""
    from scipy import signal

    term = Sinusoid(np.radians(5.0), 10.0)
    comps = sea_spectrum(term)
    assert abs(sum(c.amplitude**2 for c in comps) / term.amplitude**2 - 1.0) < 1e-12
    m = Motion(roll=comps).with_phases(np.random.default_rng(3))
    t = np.arange(0.0, 6000.0, 0.25)
    x = sum(c.derivatives(t)[0] for c in m.roll)
    f, p = signal.welch(x, fs=4.0, nperseg=4096)
    assert abs(f[np.argmax(p)] * 10.0 - 1.0) < 0.1
    env = np.abs(signal.hilbert(x))
    assert np.std(env) / np.mean(env) > 0.3
    lag = int(300.0 / 0.25)
    assert abs(np.corrcoef(x[:-lag], x[lag:])[0, 1]) < 0.5
    assert all(isinstance(c, Sinusoid) for c in random_sea(named_motion("moored-yaw")).yaw)


def test_with_phases_redraws_every_random_part():
    m = NAMED_MOTIONS["boarding"]
    d = m.with_phases(np.random.default_rng(1))
    assert [type(x) for x in d.roll] == [type(x) for x in m.roll]
    assert any(a != b for a, b in zip(m.roll, d.roll, strict=False))
    u = NAMED_MOTIONS["underway"].with_phases(np.random.default_rng(2))
    assert any(isinstance(x, Cruise) for x in u.surge)


def test_quantiser_never_drifts_more_than_half_a_count_across_blocks():
    rng = np.random.default_rng(0)
    q, dt = 0.1 * ARCSEC, 0.01
    qz = IncrementQuantiser(q, dt)
    x = 5e-5 + rng.normal(0, 1e-6, (50_000, 3))
    out = np.vstack([qz.apply(x[k : k + 777]) for k in range(0, len(x), 777)])  # blocks of odd size
    counts = out * dt / q
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.abs(np.cumsum((out - x) * dt, axis=0)).max() <= 0.5 * q * (1 + 1e-9)


def test_bias_steps_and_quanta_in_the_error_model():
    pose = Pose(Site.from_deg(45.0), 0.0, 0.0, 0.5)
    step_g = np.array([0.0, 0.0, 0.02]) * np.pi / 180 / 3600
    e = ImuErrors().with_real_unit(
        gyro_bias_step_rad_s=step_g,
        gyro_bias_step_t_s=30.0,
        accel_bias_step_mps2=[300 * UG, 0, 0],
        accel_bias_step_t_s=10.0,
    )
    b = list(simulate_static(pose, e, 100.0, 60.0, block_s=7.0))
    t = np.concatenate([x.t_s for x in b])
    g = np.concatenate([x.gyro_rad_s for x in b])
    a = np.concatenate([x.accel_mps2 for x in b])
    np.testing.assert_allclose(g[t >= 30.0] - g[0], np.tile(step_g, ((t >= 30.0).sum(), 1)), atol=1e-18)
    np.testing.assert_allclose(g[t < 30.0], np.tile(g[0], ((t < 30.0).sum(), 1)), atol=0)
    assert np.allclose(a[t >= 10.0, 0] - a[0, 0], 300 * UG) and np.all(a[t < 10.0, 0] == a[0, 0])
    eq = ImuErrors.from_profile(_fog(), np.random.default_rng(1)).with_real_unit(
        gyro_quantum_rad=0.1 * ARCSEC, accel_quantum_mps=125 * UG
    )
    traj = Trajectory(Site.from_deg(45.0), 0.0, 0.0, 0.5, named_motion("parked-engine"))
    bq = list(simulate_trajectory(traj, eq, 100.0, 20.0))
    gq = np.concatenate([x.gyro_rad_s for x in bq]) * 0.01 / (0.1 * ARCSEC)
    aq = np.concatenate([x.accel_mps2 for x in bq]) * 0.01 / (125 * UG)
    assert np.allclose(gq, np.round(gq), atol=1e-6) and np.allclose(aq, np.round(aq), atol=1e-6)
    with pytest.raises(ValueError, match="quantum"):
        ImuErrors(gyro_quantum_rad=-1.0)
    with pytest.raises(ValueError, match="NaN"):
        ImuErrors(gyro_bias_step_t_s=float("nan"))


def _fog():
    from gyroservice.config import load_sensor_profile

    return load_sensor_profile("fog100")


def test_simulate_command_takes_the_real_bases(tmp_path, capsys):
    out = tmp_path / "pe.csv"
    assert (
        main(
            [
                "simulate",
                "--motion",
                "parked-engine",
                "--duration",
                "5",
                "--gyro-quantum-arcsec",
                "0.1",
                "--accel-quantum-ugs",
                "125",
                "--gyro-bias-step-dph",
                "0,0,0.02",
                "--bias-step-at",
                "2",
                "--motion-seed",
                "4",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    info = json.loads(capsys.readouterr().out)
    assert info["samples"] == 500 and info["truth"]["motion"] == "parked-engine"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    counts = data[:, 1:4] * 0.01 / (0.1 * ARCSEC)
    assert np.allclose(counts, np.round(counts), atol=1e-4)
    for bad in (
        ["--gyro-bias-step-dph", "1,2"],
        ["--gyro-quantum-arcsec", "-1"],
        ["--gyro-bias-step-dph", "nan"],
    ):
        assert main(["simulate", "--motion", "boarding", "--duration", "1", "-o", str(out), *bad]) == 2
        assert "gyroservice simulate: error: --" in capsys.readouterr().err


def test_simulate_names_the_motions_on_an_unknown_one(tmp_path, capsys):
    assert main(["simulate", "--motion", "parked", "--duration", "1", "-o", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "unknown motion 'parked'" in err and "parked-engine" in err and "moored-yaw-random" in err
