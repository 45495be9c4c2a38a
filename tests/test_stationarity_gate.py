"""The motion gate without a sensor profile (a noise floor learned from the data) and
zero-mean vibration (tolerated while the means stay put), on KVH 1750-class data at 1 kHz."""

import logging

import numpy as np
import pytest

from gyroservice.config.profiles import load_sensor_profile
from gyroservice.earth import G0_MPS2, Site
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.stationarity import LEARN_WINDOWS, StationarityMonitor

RATE = 1000.0
KVH = load_sensor_profile("kvh1750")
POSE = Pose(Site.from_deg(45.0), 0.01, -0.02, 1.0)


def kvh_data(duration_s, seed=0):
    errors = ImuErrors.from_profile(KVH, np.random.default_rng(seed))
    return ImuBlock.concat(list(simulate_static(POSE, errors, RATE, duration_s, seed=seed)))


def with_(block, gyro=None, accel=None):
    g = block.gyro_rad_s.copy() if gyro is None else block.gyro_rad_s + gyro
    a = block.accel_mps2.copy() if accel is None else block.accel_mps2 + accel
    return ImuBlock(block.t_s, g, a, block.valid)


def vibration(t_s, t_on_s, rms_g=0.05, freq_hz=30.0, axis=0, t_off_s=np.inf):
    """Zero-mean sinusoidal vibration of ``rms_g`` on one accelerometer axis."""
    a = np.zeros((len(t_s), 3))
    on = (t_s >= t_on_s) & (t_s < t_off_s)
    a[on, axis] = rms_g * np.sqrt(2) * G0_MPS2 * np.sin(2 * np.pi * freq_hz * t_s[on])
    return a


def feed(mon, block, chunk_s=0.37):
    n = int(chunk_s * RATE)
    events = []
    for k in range(0, len(block), n):
        events += mon.update(block.select(slice(k, k + n)))
    return events


def test_healthy_kvh_at_1khz_without_profile_is_stationary_and_the_floor_is_logged(caplog):
    mon = StationarityMonitor(RATE, None)
    with caplog.at_level(logging.INFO, logger="gyroservice.stationarity"):
        events = feed(mon, kvh_data(60.0))
    assert events == [] and mon.is_stationary
    fl = mon.noise_floor
    assert fl["source"] == "learned"
    # the learned per-sample floors are the profile's densities at 1 kHz
    assert fl["accel_mg"] == pytest.approx(KVH.accel_vrw_mps_sqrt_s * np.sqrt(RATE) / G0_MPS2 * 1e3, rel=0.1)
    assert fl["gyro_dps"] == pytest.approx(np.degrees(KVH.gyro_arw_rad_sqrt_s * np.sqrt(RATE)), rel=0.1)
    assert any("noise floor learned" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("profile", [None, KVH], ids=["learned-floor", "profile"])
@pytest.mark.parametrize(
    "kind,expect",
    [
        ("turn 0.5 deg/s", "rotation"),
        ("tilt 5 mg", "motion: specific force changed"),
        ("knock", "motion: specific force changed"),
        ("knock in vibration", "motion: specific force changed"),
    ],
)
def test_real_motion_is_still_motion(profile, kind, expect):
    b = kvh_data(30.0, seed=1)
    t = b.t_s
    after = t >= 20.0
    g = np.zeros((len(t), 3))
    a = np.zeros((len(t), 3))
    if kind.startswith("turn"):
        g[(t >= 20.0) & (t < 22.0), 2] = np.radians(0.5)
    elif kind.startswith("tilt"):
        a[after, 0] = 5e-3 * G0_MPS2
    else:
        a[(t >= 20.3) & (t < 20.35), 2] = -0.3 * G0_MPS2
        if kind == "knock in vibration":
            a += vibration(t, 10.0)
    mon = StationarityMonitor(RATE, profile)
    events = feed(mon, with_(b, g, a))
    assert events, kind
    assert events[0].reason.startswith(expect) and 19.9 < events[0].t_s < 21.1, events[0]


@pytest.mark.parametrize("profile", [None, KVH], ids=["learned-floor", "profile"])
def test_zero_mean_vibration_is_tolerated_with_the_reason_logged(profile, caplog):
    b = kvh_data(40.0, seed=2)
    mon = StationarityMonitor(RATE, profile)
    with caplog.at_level(logging.INFO, logger="gyroservice.stationarity"):
        events = feed(mon, with_(b, accel=vibration(b.t_s, 10.0, axis=1)))
    assert events == []
    assert mon.vibration_windows == 30 and mon.is_stationary
    assert mon.last_vibration_note == "vibration 0.05 g rms tolerated: means stable"
    notes = [r.getMessage() for r in caplog.records if "tolerated" in r.getMessage()]
    assert notes == ["vibration 0.05 g rms tolerated: means stable"]  # once per episode
    # the vibration did not become the noise floor
    assert mon.noise_floor["accel_mg"] < 5.0


def test_vibration_that_shifts_the_mean_is_motion():
    """Rectified vibration (a mean offset of 3 mg with it, e.g. a clipping or asymmetric mount)."""
    b = kvh_data(30.0, seed=3)
    a = vibration(b.t_s, 10.0)
    a[b.t_s >= 10.0, 2] += 3e-3 * G0_MPS2
    events = feed(StationarityMonitor(RATE, None), with_(b, accel=a))
    assert events and events[0].reason.startswith("motion: specific force changed")


def test_a_floor_learned_while_vibrating_is_capped_and_relearned_when_quiet():
    """Starting inside vibration: below the ceiling it is learned as the floor (the gate is
    fooled, but no further than the ceiling: a sensor that noisy could not gyrocompass);
    above it, it stays at the ceiling and is tolerated. Either way the floor falls back to the
    unit's own noise within a few quiet windows, so a later oscillation is caught again."""
    b = kvh_data(40.0, seed=4)
    strong = StationarityMonitor(RATE, None)
    feed(
        strong,
        with_(b, accel=vibration(b.t_s, 0.0, rms_g=0.3, t_off_s=12.0)).select(slice(0, int(12 * RATE))),
    )
    assert strong.noise_floor["source"] == "learning" and strong.noise_a_mps2 == strong.ceiling_a_mps2
    assert strong.vibration_windows == 11  # the first window has no steady means to show
    # a unit that starts on a vibrating, rocking base (0.02 g rms, 0.06 deg/s rms: neither is motion)
    a = vibration(b.t_s, 0.0, rms_g=0.02, t_off_s=12.0)
    g = np.zeros_like(a)
    g[b.t_s < 12.0, 2] = np.radians(0.06) * np.sqrt(2) * np.sin(2 * np.pi * 3.0 * b.t_s[b.t_s < 12.0])
    shaken = with_(b, gyro=g, accel=a)
    mon = StationarityMonitor(RATE, None)
    assert feed(mon, shaken.select(slice(0, int(12 * RATE)))) == []
    assert mon.noise_floor["source"] == "learned"
    true_a = KVH.accel_vrw_mps_sqrt_s * np.sqrt(RATE)
    true_g = KVH.gyro_arw_rad_sqrt_s * np.sqrt(RATE)
    assert 2 * true_a < mon.noise_a_mps2 <= mon.ceiling_a_mps2
    assert 2 * true_g < mon.noise_g_rad_s <= mon.ceiling_g_rad_s
    feed(mon, shaken.select(slice(int(12 * RATE), int(30 * RATE))))
    assert mon.noise_a_mps2 < 1.2 * true_a and mon.noise_g_rad_s < 1.2 * true_g
    # a rotational oscillation of 0.2 deg/s rms now trips the rate-spread test
    t = b.t_s[int(30 * RATE) :]
    g = np.zeros((len(t), 3))
    g[:, 2] = np.radians(0.2) * np.sqrt(2) * np.sin(2 * np.pi * 2.0 * t)
    events = feed(mon, with_(b.select(slice(int(30 * RATE), None)), gyro=g))
    assert events and events[0].reason.startswith("rotation")


def test_learning_needs_the_documented_number_of_windows():
    mon = StationarityMonitor(RATE, None)
    b = kvh_data(LEARN_WINDOWS + 0.5)
    n = int((LEARN_WINDOWS - 0.5) * RATE)
    feed(mon, b.select(slice(0, n)))
    assert mon.noise_floor["source"] == "learning"
    feed(mon, b.select(slice(n, None)))
    assert mon.noise_floor["source"] == "learned"


def test_cli_aligns_a_kvh_recording_at_1khz_without_a_profile(tmp_path, capsys):
    """What users run: `gyroservice align` on a KVH 1750 recording with no --sensor (it used to
    stop with 'data is moving: vibration: 3.8 mg above the noise floor')."""
    from gyroservice.cli import main

    f = tmp_path / "kvh.csv"
    assert (
        main(
            [
                "simulate",
                "--lat",
                "45",
                "--heading",
                "77",
                "--duration",
                "12",
                "--sensor",
                "kvh1750",
                "--no-bias",
                "--rate",
                "1000",
                "-o",
                str(f),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["align", str(f), "--lat", "45", "--method", "coarse", "--json"]) == 0
    assert '"heading_deg"' in capsys.readouterr().out
