"""The tests' independent truth of the real bases (tests/helpers) checked against physics:
gravity, the quantiser's bound, the narrow-band processes' spectra and envelopes, the
sensor model's parts. These check the helpers, not the product."""

from __future__ import annotations

import numpy as np
import pytest
from pyins import earth, transform
from scipy import signal

from tests.helpers import KINDS, SensorModel, make_base
from tests.helpers.motion import resonator
from tests.helpers.sensor import ARCSEC, UG, apply_sensor, quantise_carry, vibration_lines

DEG = np.pi / 180.0


def _specific_force_ned(accel, truth):
    """Each sample's specific force resolved in NED with the true attitude at its interval's
    midpoint (the mean of the rotations at both ends, re-orthonormalised)."""
    C0 = transform.mat_from_rph(np.degrees(truth.rph_rad[:-1]))
    C1 = transform.mat_from_rph(np.degrees(truth.rph_rad[1:]))
    u, _, vt = np.linalg.svd(0.5 * (C0 + C1))
    return np.einsum("nij,nj->ni", u @ vt, accel)


@pytest.mark.parametrize("kind", KINDS)
def test_mean_specific_force_is_gravity_within_the_motion(kind):
    """Over the run, mean(C_nb f_b) = mean(dv/dt) + Coriolis - g_n: the horizontal part is the
    net velocity change over T (plus Coriolis of the mean velocity), the vertical part normal
    gravity. The bound is the truth's own velocity change plus 1e-5 g for the attitude used."""
    T = 120.0
    _t, _g, a, truth = make_base(kind, T, sensor=None, seed=3)
    f_mean = _specific_force_ned(a, truth).mean(axis=0)
    v = truth.v_ned_mps
    lat_deg = np.degrees(truth.lla[0, 0])
    dv_dt = (v[-1] - v[0]) / T
    coriolis = np.cross(
        2 * earth.RATE * np.array([np.cos(truth.lla[0, 0]), 0.0, -np.sin(truth.lla[0, 0])]), v.mean(axis=0)
    )
    g_n = earth.gravity(lat_deg, truth.lla[:, 2].mean())
    expected = dv_dt + coriolis - np.array([0.0, 0.0, g_n])
    tol = 1e-5 * 9.81 + 0.02 * np.abs(dv_dt) + 1e-6
    assert np.all(np.abs(f_mean - expected) < tol), (kind, f_mean - expected, tol)


@pytest.mark.parametrize("kind", ["moored-yaw", "moored-random", "parked-engine", "underway"])
def test_truth_attitude_is_what_the_gyros_integrate(kind):
    """Integrating the error-free increments (rotation vectors, with the Earth and transport
    rates removed from the true navigation frame's rotation) from the first true attitude
    lands on the last true attitude: the truth at the last sample is the data's."""
    from scipy.spatial.transform import Rotation as R  # noqa: N817 - R, a rotation, as in the literature

    T = 60.0
    t, g, _a, truth = make_base(kind, T, sensor=None, seed=5)
    dt = t[1] - t[0]
    C_nb = R.from_matrix(transform.mat_from_rph(np.degrees(truth.rph_rad[0])))
    lat, h = truth.lla[:, 0], truth.lla[:, 2]
    v = truth.v_ned_mps
    rm, rn, _ = earth.principal_radii(np.degrees(lat), h)
    for k in range(len(t)):
        C_nb = C_nb * R.from_rotvec(g[k] * dt)
        lm = 0.5 * (lat[k] + lat[k + 1])
        vm = 0.5 * (v[k] + v[k + 1])
        w_in = np.array(
            [
                earth.RATE * np.cos(lm) + vm[1] / (rn[k] + h[k]),
                -vm[0] / (rm[k] + h[k]),
                -earth.RATE * np.sin(lm) - vm[1] * np.tan(lm) / (rn[k] + h[k]),
            ]
        )
        C_nb = R.from_rotvec(-w_in * dt) * C_nb
    C_true = R.from_matrix(transform.mat_from_rph(np.degrees(truth.rph_rad[-1])))
    err = (C_true.inv() * C_nb).magnitude()
    # first-order integration: the coning error of the swaying motions over 60 s (< 1e-4 rad)
    assert err < 2e-4, (kind, np.degrees(err))


def test_quantiser_cumulative_sum_stays_within_half_a_count():
    rng = np.random.default_rng(1)
    dt = 0.01
    q = 0.1 * ARCSEC
    x = 7.3e-5 + rng.normal(0.0, 3e-6, (200_000, 3))  # Earth rate-ish plus noise, rad/s
    y = quantise_carry(x, q, dt)
    counts = y * dt / q
    assert np.allclose(counts, np.round(counts), atol=1e-6)  # whole counts
    drift = np.abs(np.cumsum(y * dt, axis=0) - np.cumsum(x * dt, axis=0))
    assert drift.max() <= 0.5 * q * (1 + 1e-6)
    # and without the carry the error does accumulate (the bound is a property of the carry)
    y_nc = np.round(x * dt / q) * q / dt
    assert np.abs(np.cumsum((y_nc - x) * dt, axis=0)).max() > 10 * q


@pytest.mark.parametrize("period_s", [1 / 1.8, 8.0, 12.0])
def test_narrow_band_process_peaks_at_its_period_with_a_wandering_envelope(period_s):
    """The resonator's spectrum peaks at the set period (within 5 %), its rms is the set one
    (within 12 % over 1500 periods: the sampling spread there is ~3.5 %), its envelope wanders
    (coefficient of variation of the Hilbert envelope > 0.3; a sinusoid's is ~0) and it does not
    repeat (correlation at 20 periods < 0.5)."""
    rng = np.random.default_rng(11)
    dt = 0.01 if period_s < 2 else 0.1
    n = int(1500 * period_s / dt)
    x = resonator(rng, n, dt, period_s, rms=2.0)
    f, p = signal.welch(x, fs=1 / dt, nperseg=min(n, int(16 * period_s / dt)))
    f_peak = f[np.argmax(p)]
    assert abs(f_peak * period_s - 1.0) < 0.05 + (f[1] - f[0]) * period_s
    assert abs(np.std(x) / 2.0 - 1.0) < 0.12
    env = np.abs(signal.hilbert(x))
    assert np.std(env) / np.mean(env) > 0.3
    lag = int(20 * period_s / dt)
    assert abs(np.corrcoef(x[:-lag], x[lag:])[0, 1]) < 0.5
    # the periodic case, for contrast: the same checks fail on a sinusoid
    s = np.sin(2 * np.pi * np.arange(n) * dt / period_s)
    assert np.std(np.abs(signal.hilbert(s))[n // 10 : -n // 10]) / np.mean(np.abs(signal.hilbert(s))) < 0.05


def test_random_sea_has_the_rms_of_the_sinusoids_it_replaces():
    """moored-random's roll has the rms of moored-yaw's 5 deg sinusoid (5 / sqrt 2) within the
    spread of an 8-run mean (periodic and random swell of the same size)."""
    rms = [
        np.std(make_base("moored-random", 300.0, 10.0, sensor=None, seed=s)[3].rph_rad[:, 0])
        for s in range(8)
    ]
    assert abs(np.mean(rms) / (5.0 * DEG / np.sqrt(2)) - 1.0) < 0.2
    per = np.std(make_base("moored-yaw", 300.0, 10.0, sensor=None, seed=0)[3].rph_rad[:, 0])
    assert abs(per / (5.0 * DEG / np.sqrt(2)) - 1.0) < 0.05


def test_lowpassed_noise_keeps_the_low_frequency_density():
    """2 Hz low-passed noise: per-sample spread well under the white one's, the 10-s mean's
    spread (what sets the heading) the same within 15 %."""
    rng = np.random.default_rng(2)
    n, rate = 400_000, 100.0
    z = np.zeros((n, 3))
    t = np.arange(1, n + 1) / rate
    white = SensorModel(vrw_mps_sqrt_s=0.0)
    lp = SensorModel(vrw_mps_sqrt_s=0.0, lowpass_hz=2.0)
    gw, _ = apply_sensor(white, rng, t, z, z)
    gl, _ = apply_sensor(lp, rng, t, z, z)
    assert np.std(gl) < 0.3 * np.std(gw)
    m = int(10 * rate)
    sw = np.std(gw[: n // m * m].reshape(-1, m, 3).mean(axis=1))
    sl = np.std(gl[: n // m * m].reshape(-1, m, 3).mean(axis=1))
    assert abs(sl / sw - 1.0) < 0.15


def test_bias_steps_start_at_their_time():
    t = np.arange(1, 12001) / 100.0
    z = np.zeros((len(t), 3))
    step_g, step_a = np.array([0.0, 0.0, 0.02]) * DEG / 3600, np.array([300.0, 0.0, 0.0]) * UG
    m = SensorModel(
        arw_rad_sqrt_s=0.0,
        vrw_mps_sqrt_s=0.0,
        gyro_step_rad_s=tuple(step_g),
        gyro_step_t_s=60.0,
        accel_step_mps2=tuple(step_a),
        accel_step_t_s=30.0,
    )
    g, a = apply_sensor(m, np.random.default_rng(0), t, z, z)
    assert np.all(g[t < 60.0] == 0) and np.allclose(g[t >= 60.0], step_g)
    assert np.all(a[t < 30.0] == 0) and np.allclose(a[t >= 30.0], step_a)
    ramp = np.array([1e-9, 0.0, -2e-9])  # rad/s^2: a slow drift, from 0 at the run's start
    g, _ = apply_sensor(
        SensorModel(arw_rad_sqrt_s=0.0, vrw_mps_sqrt_s=0.0, gyro_ramp_rad_s2=tuple(ramp)),
        np.random.default_rng(0),
        t,
        z,
        z,
    )
    np.testing.assert_allclose(g, np.outer(t, ramp), rtol=1e-12, atol=1e-20)


def test_engine_lines_are_zero_mean_lines_at_their_frequencies():
    """The vibration lines: spectral peaks at the set frequencies, a mean that vanishes (their
    integral is a bounded wobble: the summed increments stay below amplitude / w)."""
    rng = np.random.default_rng(4)
    rate, n = 100.0, 60_000
    lines = ((15.0, 0.01 * DEG, 0.02), (23.0, 0.02 * DEG, 0.04), (46.0, 0.01 * DEG, 0.02))
    _g, a = vibration_lines(rng, n, rate, lines, wander=0.02)
    f, p = signal.welch(a[:, 0] + a[:, 1] + a[:, 2], fs=rate, nperseg=512)
    floor = np.median(p)
    for f0 in (15.0, 23.0, 46.0):  # each line's band (the engine speed wanders 2 %) stands far above the rest
        band = np.abs(f - f0) < 0.05 * f0
        assert p[band].max() > 1e3 * floor, (f0, p[band].max() / floor)
    empty = (np.abs(f - 15.0) > 2) & (np.abs(f - 23.0) > 2) & (np.abs(f - 46.0) > 3)
    assert p[empty].max() < 1e-2 * p.max()
    bound_a = sum(2 * amp / (2 * np.pi * f0) for f0, _, amp in lines) * np.sqrt(3)
    assert np.abs(np.cumsum(a / rate, axis=0)).max() < bound_a
    assert np.abs(a.mean(axis=0)).max() < bound_a / (n / rate)


def test_make_base_refuses_unknown_kinds_and_bad_durations():
    with pytest.raises(ValueError, match="unknown base"):
        make_base("ship", 10.0)
    with pytest.raises(ValueError, match="duration"):
        make_base("still", -1.0)


def test_helpers_do_not_use_the_product():
    """The independent truth stays independent: making every base loads no gyroservice module."""
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import helpers\n"
        "for k in helpers.KINDS: helpers.make_base(k, 2.0, sensor='rlg-real')\n"
        "print(','.join(m for m in sys.modules if m.startswith('gyroservice')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == ""
