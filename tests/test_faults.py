"""Bias steps of the sensor are seen (gyroservice.faults): a gyro or accelerometer bias step
on a still base is flagged with its sensor, axis, size and time; white noise, integer-count
quantisation with carried remainder, engine-like vibration and a tilt of the base are not
steps; the real recording (a parked vehicle, engine running, tilt steps) raises none; the
daemon's pipeline flags it in its status and restarts the alignment window.

Truth is PyPI ``python-ins`` (tests/helpers/imu_errors.py: its static trajectory-to-IMU generator,
or a trajectory with a tilt), not the project's simulator. Block-level Monte Carlo of the
false-alarm rate and the detection delays: benchmarks/fault_bench.py (docs/design/alignment.md
"Bias steps")."""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

import numpy as np
import pytest

from gyroservice.faults import BiasStepDetector, allan_variance_curve, noise_curve
from gyroservice.samples import ImuBlock
from tests.helpers.imu_errors import DEG, DPH, FOG_VRW_MPS_SQRT_S, UG, pyins_static, quantise, white

RATE = 100.0
LAT = 34.0
RPH = (1.0, -2.0, 90.0)
#: the real recording's counts: 0.1 arcsec per gyro count, 125 ug*s per accelerometer count
GYRO_LSB_RAD = 0.1 * DEG / 3600.0
ACCEL_LSB_MPS = 125.0 * UG
ARW_FOG = 0.001 * DEG / 60.0  # 0.001 deg/sqrt(h), rad/sqrt(s)
ARW_FOG_HALF = 0.0005 * DEG / 60.0


def engine(t_s: np.ndarray, rms_mps2: float = 0.02, rms_rad_s: float = 2e-4) -> tuple[np.ndarray, np.ndarray]:
    """Engine-like vibration: lines at 13, 27 and 46 Hz on every axis (zero mean over
    whole periods, nothing at low frequency), as interval means at RATE."""
    g = np.zeros((len(t_s), 3))
    a = np.zeros((len(t_s), 3))
    for k, f in enumerate((13.0, 27.0, 46.0)):
        for ax in range(3):
            ph = 0.7 * k + 1.3 * ax
            g[:, ax] += rms_rad_s * math.sqrt(2.0 / 3.0) * np.sin(2 * np.pi * f * t_s + ph)
            a[:, ax] += rms_mps2 * math.sqrt(2.0 / 3.0) * np.sin(2 * np.pi * f * t_s + 2 * ph)
    return g, a


def still(
    seed: int,
    duration_s: float = 300.0,
    *,
    arw: float = ARW_FOG,
    quantised: bool = True,
    vibration: bool = True,
    gyro_step=None,
    accel_step=None,
    t_step_s: float = 150.0,
) -> ImuBlock:
    """pyins truth at a still pose + white noise (ARW, VRW 10 ug/sqrt(Hz)), optionally
    engine vibration, a body-frame bias step from ``t_step_s`` and integer-count
    quantisation with the remainder carried."""
    rng = np.random.default_rng(seed)
    t, g0, a0 = pyins_static(LAT, RPH, RATE, duration_s)
    g = g0 + white(rng, len(t), arw, RATE)
    a = a0 + white(rng, len(t), FOG_VRW_MPS_SQRT_S, RATE)
    if vibration:
        vg, va = engine(t)
        g, a = g + vg, a + va
    on = t >= t_step_s
    if gyro_step is not None:
        g[on] += np.asarray(gyro_step)
    if accel_step is not None:
        a[on] += np.asarray(accel_step)
    if quantised:
        g = quantise(g, GYRO_LSB_RAD, 1.0 / RATE, carry=True)
        a = quantise(a, ACCEL_LSB_MPS, 1.0 / RATE, carry=True)
    return ImuBlock.from_arrays(t, g, a)


def white_profile(arw: float):
    """A sensor profile of a white sensor: ARW ``arw`` (rad/sqrt(s)), VRW 10 ug/sqrt(Hz), no
    bias instability (what the data here have)."""
    from gyroservice.config.profiles import load_sensor_profile

    return load_sensor_profile("fog100").model_copy(
        update={
            "gyro_arw_dpsh": arw / DEG * 60.0,
            "gyro_bias_instability_dph": 0.0,
            "accel_bias_instability_ug": 0.0,
        }
    )


def run(
    block: ImuBlock, profile=None, chunk: int = 37, track_level: bool = False
) -> tuple[BiasStepDetector, list]:
    det = BiasStepDetector(RATE, profile)
    det.track_level = track_level
    steps = []
    for k in range(0, len(block), chunk):
        steps += det.update(block.select(slice(k, k + chunk)))
    return det, steps


def test_accel_step_of_300_ug_on_quantised_vibrating_data_is_flagged_within_seconds(caplog):
    with caplog.at_level(logging.WARNING, logger="gyroservice.faults"):
        det, steps = run(still(1, accel_step=[0.0, 300.0 * UG, 0.0]))
    assert len(steps) == 1
    s = steps[0]
    assert (s.sensor, s.axis, s.unit) == ("accel", "y", "ug")
    assert s.step == pytest.approx(300.0, rel=0.1)
    assert abs(s.t_step_s - 150.0) <= 2.0
    assert s.t_detected_s - 150.0 <= 10.0  # the 60 s target, with room: a 300 ug step is ~200 noise sigmas
    assert det.status()["flagged"] == 1 and det.status()["last"]["axis"] == "y"
    assert any(r.__dict__.get("event") == "bias_step" for r in caplog.records)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_gyro_step_is_flagged_within_60_s_where_physics_allows(seed):
    # ARW 0.0005 deg/sqrt(h): a 32 s mean has a noise of 0.0053 deg/h, so a 0.05 deg/h step
    # is ~8 sigma of the 32 s test (0.02 deg/h needs ~70 s at this ARW and ~280 s at 0.001)
    _det, steps = run(
        still(seed, arw=ARW_FOG_HALF, quantised=False, vibration=False, gyro_step=[0.0, 0.0, 0.05 * DPH]),
        white_profile(ARW_FOG_HALF),
    )
    assert [(s.sensor, s.axis) for s in steps] == [("gyro", "z")]
    s = steps[0]
    assert s.t_detected_s - 150.0 <= 60.0
    assert s.step == pytest.approx(0.05, rel=0.35)


@pytest.mark.parametrize("seed", [2, 3])
def test_gyro_step_on_carried_counts_is_flagged_later(seed):
    # the same step on integer counts (0.1 arcsec, remainder carried) with engine lines: the
    # counts make the short-scale curve fall faster than white noise, and the white-plus-
    # flicker extrapolation is conservative there: measured 58-64 s, not the 12-26 s of
    # white noise (docs/design/alignment.md "Bias steps")
    _det, steps = run(
        still(seed, arw=ARW_FOG_HALF, gyro_step=[0.0, 0.0, 0.05 * DPH]), white_profile(ARW_FOG_HALF)
    )
    assert [(s.sensor, s.axis) for s in steps] == [("gyro", "z")]
    assert steps[0].t_detected_s - 150.0 <= 120.0


def test_no_alarm_on_white_quantised_and_vibrating_still_data():
    for seed in range(10, 16):
        det, steps = run(still(seed, duration_s=400.0), track_level=True)
        assert steps == [], steps[0].describe()
        assert det.max_level < det.z_threshold


def test_noise_is_learned_at_the_test_scale_not_from_per_sample_scatter():
    # engine vibration and integer counts with carry: one count in one sample is 12.5 mg,
    # but neither accumulates: the noise of a 64 s mean is what the detector judges with
    b = still(20, duration_s=300.0, vibration=True)
    n = len(b) // 100
    x = np.hstack(
        [
            b.gyro_rad_s[: n * 100].reshape(n, 100, 3).mean(axis=1),
            b.accel_mps2[: n * 100].reshape(n, 100, 3).mean(axis=1),
        ]
    )
    var, pos = allan_variance_curve(x)
    curve = noise_curve(var[None], pos[None])[0]
    per_sample_64 = np.var(b.accel_mps2[:, 1]) / (64.0 * RATE)  # a per-sample model of a 64 s mean
    white_64 = FOG_VRW_MPS_SQRT_S**2 / 64.0
    assert per_sample_64 > 50.0 * curve[6, 4]
    # never below the white floor (the carried counts fall faster than white noise: the
    # extrapolation from the measured scales keeps the white slope, on the safe side)
    assert curve[6, 4] > 0.5 * white_64


def test_tilt_of_the_base_is_not_an_accelerometer_bias_step():
    """A 0.2 deg roll step in 2 s (a vehicle settling): gravity moves by ~3500 ug in the body,
    and the gyros see the rotation; no bias step."""
    from pyins import sim

    rng = np.random.default_rng(5)
    T = 300.0
    n = int(T * RATE)
    t = np.arange(n + 1) / RATE
    rph = np.tile(np.asarray(RPH, dtype=float), (n + 1, 1))
    ramp = np.clip((t - 150.0) / 2.0, 0.0, 1.0)
    rph[:, 0] += 0.2 * (3 * ramp**2 - 2 * ramp**3)  # smooth step
    lla = np.tile([LAT, 0.0, 0.0], (n + 1, 1))
    _, imu = sim.generate_imu(t, lla, rph, sensor_type="increment")
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE + white(rng, n, ARW_FOG, RATE)
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_VRW_MPS_SQRT_S, RATE)
    raw_change_ug = (a[int(160 * RATE) :].mean(axis=0) - a[: int(140 * RATE)].mean(axis=0)) / UG
    assert np.abs(raw_change_ug).max() > 2000.0  # the tilt is large against a 300 ug step
    det, steps = run(ImuBlock.from_arrays(t[1:], g, a))
    assert steps == [], steps[0].describe()
    assert det.tilts >= 1  # the raw means did change: the detector saw it and explained it


def test_a_knock_in_one_block_is_not_a_step():
    b = still(6, vibration=False)
    g = b.gyro_rad_s.copy()
    a = b.accel_mps2.copy()
    k = int(200.0 * RATE)
    g[k : k + 20, 0] += 0.5 * DEG  # 0.2 s at 0.5 deg/s and back: a knock, not a bias
    a[k : k + 20, 2] += 0.05 * 9.80665
    _det, steps = run(ImuBlock.from_arrays(b.t_s, g, a))
    assert steps == []


def test_bad_samples_are_skipped_and_bad_settings_refused():
    b = still(7, duration_s=200.0, vibration=False, accel_step=[0.0, 0.0, 500.0 * UG], t_step_s=120.0)
    g = b.gyro_rad_s.copy()
    g[1000:1010] = np.nan
    valid = np.ones(len(b), dtype=bool)
    valid[5000:5050] = False
    _det, steps = run(ImuBlock(b.t_s, g, b.accel_mps2, valid))
    assert [(s.sensor, s.axis) for s in steps] == [("accel", "z")]
    assert all(math.isfinite(v) for v in (steps[0].step, steps[0].z, steps[0].t_step_s))
    for bad in (
        dict(rate_hz=0.0),
        dict(rate_hz=float("nan")),
        dict(rate_hz=100.0, z_threshold=-1.0),
        dict(rate_hz=100.0, scales_blocks=(3, 8)),
    ):
        with pytest.raises(ValueError):
            BiasStepDetector(**bad)


def test_detector_restarts_its_reference_after_a_step_and_sees_the_next():
    b = still(8, duration_s=400.0, vibration=False, accel_step=[300.0 * UG, 0.0, 0.0], t_step_s=120.0)
    a = b.accel_mps2.copy()
    a[b.t_s >= 280.0, 2] -= 300.0 * UG
    _det, steps = run(ImuBlock.from_arrays(b.t_s, b.gyro_rad_s, a))
    assert [(s.axis, round(s.t_step_s / 10)) for s in steps] == [("x", 12), ("z", 28)]
    assert steps[1].step == pytest.approx(-300.0, rel=0.1)


# ---------------------------------------------------------------- the real recording


def _realdata_dir() -> Path | None:
    env = os.environ.get("GYROSERVICE_REALDATA_DIR")
    d = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
    return d if (d / "lasergyro.csv").is_file() else None


@pytest.fixture(scope="module")
def lasergyro() -> ImuBlock:
    d = _realdata_dir()
    if d is None:
        pytest.skip(
            "the real recording lasergyro.csv (PSINS, BSD-2) is not here: set GYROSERVICE_REALDATA_DIR "
            "to its directory (or put it in <repo>/../shared/realdata/)"
        )
    x = np.loadtxt(d / "lasergyro.csv", delimiter=",", skiprows=1)
    return ImuBlock.from_arrays(x[:, 0], x[:, 1:4], x[:, 4:7])


def test_real_recording_raises_no_false_alarm_and_its_tilts_are_explained(lasergyro):
    det, steps = run(lasergyro, chunk=100)
    assert steps == [], [s.describe() for s in steps]
    assert det.tilts >= 1  # it has tilt steps: seen, and explained by the gyros' rotation


def test_real_recording_with_a_vertical_accel_step_is_flagged(lasergyro):
    a = lasergyro.accel_mps2.copy()
    a[lasergyro.t_s >= 600.0, 2] += 300.0 * UG
    _det, steps = run(ImuBlock.from_arrays(lasergyro.t_s, lasergyro.gyro_rad_s, a), chunk=100)
    assert [(s.sensor, s.axis) for s in steps] == [("accel", "z")]
    assert 0.0 <= steps[0].t_detected_s - 600.0 <= 60.0
    assert steps[0].step == pytest.approx(300.0, rel=0.25)


# ---------------------------------------------------------------- the daemon


def test_pipeline_flags_the_step_in_status_and_restarts_the_alignment(tmp_path, caplog):
    from gyroservice.config import load_config
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from tests.helpers.harness import write_config

    cfg = load_config(
        write_config(
            tmp_path,
            driver="csv",
            url=str(tmp_path / "x.csv"),
            transport="file",
            rate_hz=RATE,
            channel="vcan0",
            duration_s=60.0,
            n2k_enabled=False,
            extra="[navigation]\nenabled = false\n",
        )
    )
    pipe = Pipeline(EngineOptions.from_config(cfg))
    b = still(
        9,
        duration_s=260.0,
        vibration=False,
        quantised=False,
        accel_step=[0.0, 300.0 * UG, 0.0],
        t_step_s=200.0,
    )
    with caplog.at_level(logging.WARNING):
        for k in range(0, len(b), 50):
            pipe.process(b.select(slice(k, k + 50)))
    st = pipe.bias_steps.status()
    assert st["flagged"] == 1 and st["last"]["sensor"] == "accel" and st["last"]["axis"] == "y"
    assert "bias step" in st["last_text"]
    assert pipe.state.publishes_heading  # the heading found before the step is kept
    # the window restarted at the detection (~203 s): what the aligner holds is the data after it
    assert pipe.aligned_samples <= (260.0 - 200.0) * RATE
    assert any(r.__dict__.get("event") == "bias_step_restart" for r in caplog.records)


@pytest.mark.parametrize("kind, seed", [("sea-random", 2), ("moored-random", 1)])
def test_pipeline_raises_no_bias_step_on_a_swaying_base(tmp_path, kind, seed):
    """A moored hull in a narrow-band random sea (independent truth, tests/helpers): its 1-16 s
    means carry the sway's tilt and acceleration (tens of mg), which the detector must not
    read as a bias step (fed, it flagged a 63 mg "step" at 12 000 sigma on the first case and
    restarted the alignment): the pipeline watches still windows only."""
    from gyroservice.config import load_config
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from tests.helpers import make_base
    from tests.helpers.harness import write_config

    path = write_config(
        tmp_path,
        driver="csv",
        url=str(tmp_path / "x.csv"),
        transport="file",
        rate_hz=RATE,
        channel="vcan0",
        duration_s=120.0,
        n2k_enabled=False,
        level="WARNING",
    )
    path.write_text(path.read_text().replace('method = "differential"', 'method = "auto"'))
    pipe = Pipeline(EngineOptions.from_config(load_config(path)))
    t, g, a, _ = make_base(kind, duration_s=400.0, rate_hz=RATE, seed=seed)
    b = ImuBlock(t, g, a, np.ones(len(t), dtype=bool))
    for k in range(0, len(b), 50):
        pipe.process(b.select(slice(k, k + 50)))
    assert pipe.bias_steps.status()["flagged"] == 0
    assert pipe.state.publishes_heading  # aligned on the swaying base, never restarted by a false step


def test_noise_free_data_and_a_zero_noise_profile_never_give_a_non_finite_alarm():
    from gyroservice.config.profiles import load_sensor_profile

    fog = load_sensor_profile("fog100")
    silent = fog.model_copy(
        update={
            "gyro_arw_dpsh": 0.0,
            "accel_vrw_mpsph": 0.0,
            "gyro_bias_instability_dph": 0.0,
            "accel_bias_instability_ug": 0.0,
        }
    )
    t, g0, a0 = pyins_static(LAT, RPH, RATE, 200.0)
    clean = ImuBlock.from_arrays(t, g0, a0)
    for profile in (None, fog, silent):
        det, steps = run(clean, profile)
        assert steps == []
    a = a0.copy()
    a[t >= 120.0, 0] += 300.0 * UG
    det, steps = run(ImuBlock.from_arrays(t, g0, a), fog)  # the profile's noise: the step is seen
    assert [(s.sensor, s.axis) for s in steps] == [("accel", "x")]
    assert all(math.isfinite(v) for v in (steps[0].step, steps[0].z))
    import json

    json.dumps(det.status(), allow_nan=False)
