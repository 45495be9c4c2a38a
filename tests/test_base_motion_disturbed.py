"""The base-motion classifier on disturbed bases (gyroservice.stationarity): integer-count data
(the LSB inferred from the values' lattice), a moored ship whose heading sways +-1-2 deg
(periodic and narrow-band random, truth from PyPI ``python-ins``), real turns from it, and the
real ring-laser-gyro recording of a parked vehicle with its engine running (skipped when the
recording is absent: it may not be committed)."""

import os
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from gyroservice.config.profiles import load_sensor_profile
from gyroservice.samples import ImuBlock
from gyroservice.state import BaseMotion
from gyroservice.stationarity import StationarityMonitor, infer_quantum
from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, make_case, quantise, white

RATE = 100.0
FOG = load_sensor_profile("fog100")
ARCSEC = np.pi / 180.0 / 3600.0
#: the PSINS laser-gyro unit's counts: 0.1 arcsec per gyro count, 125 ug s per accelerometer count
RLG_GYRO_LSB_RAD = 0.1 * ARCSEC
RLG_ACCEL_LSB_MPS = 125e-6 * 9.80665


def verdicts(block, profile=FOG, chunk=997):
    """[(window start s, verdict, event or None)] of every window."""
    mon = StationarityMonitor(RATE, profile)
    events = {}
    for k in range(0, len(block), chunk):
        events.update({e.t_s: e for e in mon.update(block.select(slice(k, k + chunk)))})
    starts = block.t_s[0 : mon.windows * mon.window_n : mon.window_n]
    return [(float(t), events[t].verdict if t in events else BaseMotion.STILL, events.get(t)) for t in starts]


def definite_moving(out):
    return [(t, e) for t, v, e in out if v is BaseMotion.MOVING and not e.provisional]


# ------------------------------------------------------------------ the data's quantum
def test_the_lsb_is_inferred_from_integer_counts_and_float_data_have_none():
    rng = np.random.default_rng(0)
    x = white(rng, 4000, FOG_ARW_RAD_SQRT_S, RATE) + np.array([1e-5, -2e-5, 7e-5])
    for carry in (True, False):
        q = quantise(x, RLG_GYRO_LSB_RAD, 1.0 / RATE, carry)
        assert infer_quantum(q) == pytest.approx(RLG_GYRO_LSB_RAD * RATE, rel=1e-9)
    assert infer_quantum(x) == 0.0
    assert infer_quantum(np.zeros((100, 3))) == 0.0


@pytest.mark.parametrize("profile", [FOG, None], ids=["profile", "learned-floor"])
def test_coarse_integer_counts_on_a_still_base_are_still(profile):
    """The RLG's counts at 100 Hz: one accelerometer count is 12.5 mg per sample, far above a
    FOG's 0.1 mg of noise (the case that read as '5.17 mg of vibration'); remainder carried."""
    case = make_case(np.random.default_rng(5), noise="white", duration_s=90.0)
    b = case.block
    g = quantise(b.gyro_rad_s, RLG_GYRO_LSB_RAD, 1.0 / RATE, True)
    a = quantise(b.accel_mps2, RLG_ACCEL_LSB_MPS, 1.0 / RATE, True)
    out = verdicts(ImuBlock(b.t_s, g, a, b.valid), profile)
    assert all(v is BaseMotion.STILL for _, v, _ in out), [e.reason for _, _, e in out if e][:2]


# ------------------------------------------------------------------ a moored ship, pyins truth
def narrow_band(rng, n, period_s, amplitude, bandwidth=0.1):
    """Narrow-band random motion: white noise through a resonator at 1/period_s (relative
    bandwidth ``bandwidth``), scaled to the rms of a sinusoid of ``amplitude``."""
    w0 = 2 * np.pi / period_s
    b, a = signal.bilinear([w0 * w0 * bandwidth], [1.0, bandwidth * w0, w0 * w0], fs=RATE)
    warm = int(40 * period_s * RATE)
    x = signal.lfilter(b, a, rng.standard_normal(n + warm))[warm:]
    return x / x.std() * amplitude / np.sqrt(2.0)


def moored_ship(duration_s, seed, *, random, yaw_amp_deg, turn_dps=0.0, turn_at_s=np.inf, turn_deg=90.0):
    """A moored hull at 45 N, heading 60: roll 5 deg / 10 s, pitch 3 deg / 7 s, yaw
    ``yaw_amp_deg`` / 12 s, surge 0.2 m / 25 s, heave 0.5 m / 8 s, periodic (random phases) or
    narrow-band random with the same rms; optionally a turn of ``turn_deg`` at ``turn_dps``
    from ``turn_at_s``. pyins increments plus FOG white noise."""
    from pyins import sim

    rng = np.random.default_rng(seed)
    n = int(round(duration_s * RATE))
    t = np.arange(n + 1) / RATE
    if random:
        m = lambda period, amp: narrow_band(rng, n + 1, period, amp)  # noqa: E731
    else:
        m = lambda period, amp: amp * np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi))  # noqa: E731
    roll, pitch, yaw = 2.0 + m(10.0, 5.0), -1.0 + m(7.0, 3.0), 60.0 + m(12.0, yaw_amp_deg)
    surge, heave = m(25.0, 0.2), m(8.0, 0.5)
    if turn_dps:
        yaw = yaw + np.clip((t - turn_at_s) * turn_dps, 0.0, turn_deg)
    lat = 45.0 + np.degrees(surge * 0.5 / 6_367_000.0)
    lon = 7.0 + np.degrees(surge * 0.866 / (6_388_000.0 * np.cos(np.radians(45.0))))
    _, imu = sim.generate_imu(
        t, np.column_stack([lat, lon, heave]), np.column_stack([roll, pitch, yaw]), sensor_type="increment"
    )
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_ARW_RAD_SQRT_S, RATE)
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_VRW_MPS_SQRT_S, RATE)
    return ImuBlock.from_arrays(t[1:], g, a)


@pytest.mark.parametrize("random", [False, True], ids=["periodic", "random"])
@pytest.mark.parametrize("yaw_amp_deg", [1.0, 2.0])
def test_a_moored_ship_whose_heading_sways_is_swaying_not_turning(random, yaw_amp_deg):
    """A zero-mean yaw sway is not a turn (it tripped 'heading changed by 3.05 deg within 60 s'),
    3 seeds of 300 s each: no definite MOVING, and swaying once the horizon is full."""
    for seed in range(3):
        out = verdicts(moored_ship(300.0, 40 + seed, random=random, yaw_amp_deg=yaw_amp_deg))
        assert definite_moving(out) == [], (seed, definite_moving(out)[0][1].reason)
        late = [v for t, v, e in out if t >= 60.0]
        assert late.count(BaseMotion.SWAYING) >= 0.9 * len(late)


@pytest.mark.parametrize("random", [False, True], ids=["periodic", "random"])
@pytest.mark.parametrize(
    "yaw_amp_deg,rate_dps,within_s", [(1.0, 3.0, 5.0), (2.0, 3.0, 7.5), (1.0, 1.0, 10.0)]
)
def test_a_real_turn_from_a_swaying_ship_is_caught_within_seconds(random, yaw_amp_deg, rate_dps, within_s):
    """90 deg at ``rate_dps`` from t = 150 s: a definite MOVING (a turn) within ``within_s`` of
    its start (measured at the window's end, periodic / random: 3 / 4 s, 5 / 7 s, 7 / 9 s:
    where the sway sets the limit, 3 windows beyond it or one 1.5x beyond confirm), none
    before, and no window of the turn called swaying after it."""
    out = verdicts(
        moored_ship(200.0, 7, random=random, yaw_amp_deg=yaw_amp_deg, turn_dps=rate_dps, turn_at_s=150.0)
    )
    hits = definite_moving(out)
    assert hits and hits[0][0] >= 150.0, hits[:1]
    assert hits[0][0] + 1.0 - 150.0 <= within_s and "a turn" in hits[0][1].reason
    end = 150.0 + 90.0 / rate_dps
    assert all(v is BaseMotion.MOVING for t, v, e in out if hits[0][0] <= t < min(end, 200.0) - 1.0)


# ------------------------------------------------------------------ the real recording
def realdata_dir() -> Path | None:
    env = os.environ.get("GYROSERVICE_REALDATA_DIR")
    d = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
    return d if (d / "lg300.csv").is_file() else None


REAL = realdata_dir()
needs_real = pytest.mark.skipif(
    REAL is None,
    reason="the PSINS laser-gyro recording (lg300.csv) is not here: set "
    "GYROSERVICE_REALDATA_DIR or put it in <repo>/../shared/realdata/",
)
#: the recording's site, and the independent reference heading (PSINS's inertial-frame, Kalman and
#: compass-loop alignments agree within 0.09 deg at 300 s on ~90.6 deg)
REAL_SITE = ["--lat", "34.246048", "--lon", "108.909664", "--height", "380"]
REAL_HEADING_DEG = 90.6


@needs_real
def test_the_parked_vehicle_with_its_engine_running_is_a_disturbed_base():
    """No sensor profile: the counts' LSB is found, the engine's vibration is not motion, the
    rocking is (swaying, disturbed), and no window is a turn or travel."""
    from gyroservice.io_csv import read_csv_blocks

    block = ImuBlock.concat(list(read_csv_blocks(str(REAL / "lg300.csv"))))
    mon = StationarityMonitor(RATE, None)
    events = []
    for k in range(0, len(block), 1000):
        events += mon.update(block.select(slice(k, k + 1000)))
    fl = mon.noise_floor
    assert fl["gyro_quantum_dps"] == pytest.approx(np.degrees(RLG_GYRO_LSB_RAD * RATE), rel=1e-3)
    assert fl["accel_quantum_mg"] == pytest.approx(125e-6 * RATE * 1e3, rel=1e-2)
    assert not [e for e in events if e.verdict is BaseMotion.MOVING and not e.provisional]
    assert sum(e.verdict is BaseMotion.SWAYING for e in events) >= 30


@needs_real
@pytest.mark.parametrize("name,limit_deg", [("lg120", 0.5), ("lg300", 0.3)])
def test_align_on_the_real_recording_answers_from_all_of_it(name, limit_deg, capsys):
    """auto and sway within the issue's bound of the reference, from the whole window (auto
    answered 152 +- 47 deg from the last 8 s); a still method refuses, naming sway and auto."""
    import json

    from gyroservice.cli import main

    f = str(REAL / f"{name}.csv")
    for method in ("auto", "sway"):
        assert main(["align", f, *REAL_SITE, "--method", method, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert abs(out["heading_deg"] - REAL_HEADING_DEG) < limit_deg, (method, out["heading_deg"])
        if method == "auto":
            assert out["method_used"] == "sway"
            auto = out["details"]["auto"]
            assert auto["data_used_s"] == pytest.approx(auto["window_s"], abs=0.02)
            assert auto["window_s"] == pytest.approx(120.0 if name == "lg120" else 300.0, abs=0.02)
    assert main(["align", f, *REAL_SITE, "--method", "differential"]) == 2
    err = capsys.readouterr().err
    assert "swaying base: method differential needs a still base" in err and "sway" in err
