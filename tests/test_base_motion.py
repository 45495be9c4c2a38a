"""The base-motion classifier (gyroservice.stationarity): still, swaying, moving, on
trajectories it was not built from: the project's trajectory simulator, pyins-generated
sway with turns and accelerations, and the independent noise kinds of tests/helpers/imu_errors.py."""

import numpy as np
import pytest

from gyroservice.config.profiles import load_sensor_profile
from gyroservice.earth import Site
from gyroservice.samples import ImuBlock
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory
from gyroservice.state import BaseMotion
from gyroservice.stationarity import StationarityMonitor
from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, make_case, white

RATE = 100.0
FOG = load_sensor_profile("fog100")
SITE = Site.from_deg(45.0, 7.0, 0.0)
HORIZON_S = 60.0  # the default sway_horizon_s


def verdicts(block, profile=FOG, chunk=437, **options):
    """[(window start s, verdict, event or None)] of every window, fed in odd chunks."""
    mon = StationarityMonitor(RATE, profile, **options)
    out, events = [], {}
    for k in range(0, len(block), chunk):
        w0 = mon.windows
        piece = block.select(slice(k, k + chunk))
        events.update({e.t_s: e for e in mon.update(piece)})
        out += [None] * (mon.windows - w0)
    starts = block.t_s[0 : mon.windows * mon.window_n : mon.window_n]
    return [(float(t), events[t].verdict if t in events else BaseMotion.STILL, events.get(t)) for t in starts]


def trajectory_block(motion, duration_s, seed=1):
    traj = Trajectory(SITE, np.radians(2.0), np.radians(-3.0), np.radians(30.0), named_motion(motion))
    errors = ImuErrors.from_profile(FOG, np.random.default_rng(seed))
    return ImuBlock.concat(list(simulate_trajectory(traj, errors, RATE, duration_s, seed=seed)))


@pytest.mark.parametrize("motion", ["quay", "settle", "quay-surge"])
def test_swaying_trajectories_are_swaying_once_the_horizon_is_full(motion):
    out = verdicts(trajectory_block(motion, 150.0))
    early = [v for t, v, e in out if t < HORIZON_S - 1.5]
    late = [v for t, v, e in out if t >= HORIZON_S]
    # the first windows: MOVING, provisional (swaying cannot yet be told), never SWAYING
    assert all(v is not BaseMotion.SWAYING for v in early)
    assert all(e is None or e.provisional for t, v, e in out if t < HORIZON_S - 1.5)
    # then swaying, never moving (a still-looking window now and then is allowed)
    assert BaseMotion.MOVING not in late
    assert late.count(BaseMotion.SWAYING) >= 0.9 * len(late)


def test_still_trajectory_is_still():
    assert all(v is BaseMotion.STILL for _, v, _ in verdicts(trajectory_block("still", 90.0)))


@pytest.mark.parametrize("noise", ["white", "lowpass", "quant", "quant-carry"])
@pytest.mark.parametrize("profile", [FOG, None], ids=["profile", "learned-floor"])
def test_noise_kinds_on_a_still_base_are_still(noise, profile):
    case = make_case(
        np.random.default_rng(3), noise=noise, duration_s=90.0, gyro_bias_rad_s=[2e-7, -1e-7, 3e-7]
    )
    assert all(v is BaseMotion.STILL for _, v, _ in verdicts(case.block, profile))


# ------------------------------------------------------------------ pyins trajectories
def pyins_block(
    duration_s,
    *,
    sway=True,
    turn_deg=0.0,
    turn_dps=1.0,
    turn_at_s=80.0,
    accel_mps2=0.0,
    accel_at_s=80.0,
    list_deg=0.0,
    seed=0,
):
    """pyins increments (as interval means) plus FOG white noise: a hull at 45 N with
    quay-like sway (roll 3 deg / 10 s, pitch 1 deg / 6.7 s, yaw 0.5 deg / 20 s, heave
    0.3 m / 8 s) if ``sway``, then a turn of ``turn_deg`` at ``turn_dps`` from ``turn_at_s``,
    a northward acceleration ``accel_mps2`` from ``accel_at_s``, or a list of ``list_deg``
    taken over 10 s from ``turn_at_s``."""
    from pyins import sim

    n = int(round(duration_s * RATE))
    t = np.arange(n + 1) / RATE
    w = 2 * np.pi
    s = 1.0 if sway else 0.0
    roll = 2.0 + s * 3.0 * np.sin(w * t / 10.0) + list_deg * np.clip((t - turn_at_s) / 10.0, 0.0, 1.0)
    pitch = -3.0 + s * 1.0 * np.sin(w * t / 6.7 + 0.7)
    yaw = 30.0 + s * 0.5 * np.sin(w * t / 20.0 + 1.2) + np.clip((t - turn_at_s) * turn_dps, 0.0, turn_deg)
    north_m = 0.5 * accel_mps2 * np.clip(t - accel_at_s, 0.0, None) ** 2
    lat = 45.0 + np.degrees(north_m / 6_367_000.0)
    lla = np.column_stack([lat, np.full_like(t, 7.0), s * 0.3 * np.sin(w * t / 8.0 + 1.0)])
    _, imu = sim.generate_imu(t, lla, np.column_stack([roll, pitch, yaw]), sensor_type="increment")
    rng = np.random.default_rng(seed)
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_ARW_RAD_SQRT_S, RATE)
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_VRW_MPS_SQRT_S, RATE)
    return ImuBlock.from_arrays(t[1:], g, a)


def first_definite_moving_s(out, after_s):
    hits = [t for t, v, e in out if t >= after_s and v is BaseMotion.MOVING and not e.provisional]
    return hits[0] + 1.0 - after_s if hits else None  # the window's end, from the turn's start


def test_pyins_sway_is_swaying():
    out = verdicts(pyins_block(130.0))
    late = [v for t, v, e in out if t >= HORIZON_S]
    assert BaseMotion.MOVING not in late
    assert late.count(BaseMotion.SWAYING) >= 0.9 * len(late)


@pytest.mark.parametrize("rate_dps,within_s", [(3.0, 2.5), (1.0, 4.5)])
def test_a_turn_on_a_swaying_base_is_moving_within_seconds(rate_dps, within_s):
    """30 deg at 3 and 1 deg/s from t = 80 s, the horizon full of sway: a definite MOVING
    (the heading test) within ``within_s`` of the turn's start (measured at the window's end:
    2.0 s and 3.0 s; the window that ends 1 s into the turn is still SWAYING)."""
    out = verdicts(pyins_block(120.0, turn_deg=30.0, turn_dps=rate_dps))
    assert all(v is not BaseMotion.MOVING for t, v, e in out if HORIZON_S <= t < 79.0)
    n_s = first_definite_moving_s(out, 80.0)
    assert n_s is not None and n_s <= within_s, n_s
    e = next(e for t, v, e in out if t >= 80.0 and v is BaseMotion.MOVING and not e.provisional)
    assert "a turn: heading changed" in e.reason
    # from then on until the turn is done, no window of it is called swaying
    assert all(v is BaseMotion.MOVING for t, v, e in out if 80.0 + n_s <= t < 80.0 + 30.0 / rate_dps)


@pytest.mark.parametrize("rate_dps", [3.0, 1.0])
def test_a_turn_on_a_still_base_is_moving_at_once_with_the_still_reason(rate_dps):
    out = verdicts(pyins_block(110.0, sway=False, turn_deg=30.0, turn_dps=rate_dps))
    assert all(v is BaseMotion.STILL for t, v, e in out if t < 79.0)
    turn = [(t, v, e) for t, v, e in out if 80.0 <= t < 80.0 + 30.0 / rate_dps - 1.0]
    assert turn[0][1] is BaseMotion.MOVING and turn[0][2].reason.startswith("rotation")
    assert all(v is BaseMotion.MOVING for t, v, e in turn)


def test_a_sustained_acceleration_on_a_swaying_base_is_moving():
    """0.1 m/s^2 (10 mg) north from t = 80 s: the 30 s mean of the horizontal specific force
    less the gyro-carried gravity crosses 5 mg once it outweighs the horizon's mean (~30 s)."""
    out = verdicts(pyins_block(150.0, accel_mps2=0.1))
    assert all(v is not BaseMotion.MOVING for t, v, e in out if HORIZON_S <= t < 80.0)
    hits = [(t, e) for t, v, e in out if t >= 80.0 and v is BaseMotion.MOVING and not e.provisional]
    assert hits and hits[0][0] < 125.0 and "accelerating" in hits[0][1].reason


def test_a_list_beyond_the_tilt_limit_is_moving():
    out = verdicts(pyins_block(120.0, list_deg=20.0))
    hits = [(t, e) for t, v, e in out if t >= 80.0 and v is BaseMotion.MOVING and not e.provisional]
    assert hits and hits[0][0] < 95.0 and "tilted" in hits[0][1].reason


def test_the_horizon_is_configurable():
    out = verdicts(trajectory_block("quay", 60.0), sway_horizon_s=20.0, sway_accel_average_s=10.0)
    assert BaseMotion.SWAYING not in [v for t, v, e in out if t < 18.5]
    late = [v for t, v, e in out if t >= 20.0]
    assert BaseMotion.MOVING not in late and late.count(BaseMotion.SWAYING) >= 0.9 * len(late)


def test_the_config_refuses_an_acceleration_average_longer_than_the_horizon():
    from pydantic import ValidationError

    from gyroservice.config.sections import StationarityConfig

    assert (
        StationarityConfig(sway_horizon_s=20.0, sway_accel_average_s=20.0).classifier_options()[
            "sway_horizon_s"
        ]
        == 20.0
    )
    with pytest.raises(ValidationError, match="sway_accel_average_s: must be at most sway_horizon_s"):
        StationarityConfig(sway_horizon_s=20.0, sway_accel_average_s=30.0)
