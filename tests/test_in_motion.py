"""The in-motion alignment (gyroservice.aligners.in_motion) against the independent truth:
a ship under way made by PyPI ``python-ins`` (tests/helpers/voyage.py), sway throughout,
the FOG-class unit's errors, GNSS at 1 Hz (SOG sigma 0.05 m/s, COG sigma 0.3 deg, fixes
2 m)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.aiding.records import Position, SpeedCourse
from gyroservice.aligners.in_motion import InMotionAligner
from gyroservice.attitude import attitude_error_ned
from gyroservice.sim.imu import ImuErrors
from tests.helpers.start_at_sea import aiding_records
from tests.helpers.voyage import draw_errors, fog_class_profile, noisy_blocks, ship_truth

RATE_HZ = 100.0
START_S = 80.0  # the ship is at 5 m/s from 60 s on


def run_fit(
    duration_s, turns=(), *, clean=False, seed=0, lat_deg=45.0, every_s=10.0, accel_instability_mps2=0.0
):
    """(time since the start s, heading error deg, heading sigma deg, tilt error deg, tilt
    sigma deg) every ``every_s`` of a fit started under way; ``accel_instability_mps2``: the
    accelerometers' bias instability the fit's sigma allows for (the data's own errors are
    the profile's unless ``clean``)."""
    tr = ship_truth(RATE_HZ, START_S + duration_s, lat_deg=lat_deg, turns=turns, start_s=0.0, speed_up_s=60.0)
    prof = fog_class_profile(RATE_HZ)
    errors = ImuErrors() if clean else draw_errors(prof, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    k0 = int(round(START_S * RATE_HZ))
    al = InMotionAligner(
        RATE_HZ,
        tr.lla[k0, 0],
        tr.lla[k0, 1],
        0.0,
        gyro_bias_sigma_rad_s=0.0 if clean else prof.gyro_bias_sigma_rad_s,
        accel_bias_sigma_mps2=0.0 if clean else prof.accel_bias_sigma_mps2,
        accel_bias_instability_mps2=accel_instability_mps2,
    )
    rows = []
    next_aid = START_S + 0.5
    for b in noisy_blocks(tr, errors, seed, block_s=1.0, start=k0):
        t_end = float(b.t_s[-1])
        while next_aid <= t_end:
            if clean:
                k = int(round(next_aid * RATE_HZ))
                v = tr.v_ned_mps[k]
                al.aid(
                    SpeedCourse(next_aid, math.hypot(v[0], v[1]), math.atan2(v[1], v[0]) % (2 * math.pi), "t")
                )
                al.aid(Position(next_aid, tr.lla[k, 0], tr.lla[k, 1], None, None, "t"))
            else:
                for r in aiding_records(tr, next_aid, rng):
                    al.aid(r)
            next_aid += 1.0
        al.update(b)
        t = t_end - START_S
        est = al.estimate()
        if est is not None and abs(t / every_s - round(t / every_s)) < 1e-6:
            k = int(round(t_end * RATE_HZ))
            d = np.degrees(attitude_error_ned(est.C_bn, tr.C_bn(k)))
            rows.append(
                (
                    t,
                    float(d[2]),
                    math.degrees(est.heading_sigma_rad),
                    float(np.hypot(d[0], d[1])),
                    math.degrees(est.tilt_sigma_rad),
                )
            )
    return np.array(rows), al


def test_the_fit_is_the_truth_on_error_free_data():
    """No sensor or aiding error: the velocity-integration pairs are exact (the Earth's
    rotation, the transport rate, Coriolis and gravity as python-ins has them), so the fit
    is the truth to within the two Earth models' and the 1 Hz trapezoid's difference."""
    rows, _ = run_fit(120.0, clean=True)
    assert len(rows) >= 10
    late = rows[rows[:, 0] >= 60.0]
    assert np.max(np.abs(late[:, 1])) < 0.01  # deg of heading
    assert np.max(late[:, 3]) < 0.001  # deg of tilt


def test_straight_leg_converges_within_its_sigma():
    """Straight at 5 m/s, 45 N: only the Earth's rotation of gravity tells the heading (a
    gyrocompass with the speed known), sigma falling as T^-2.5: below 1 deg by 150 s and
    0.3 deg by 300 s; the error within 3 sigma throughout after 30 s."""
    rows, al = run_fit(300.0, seed=2)
    late = rows[rows[:, 0] >= 30.0]
    assert np.all(np.abs(late[:, 1]) < 3.0 * late[:, 2])
    s = dict(zip(rows[:, 0], rows[:, 2], strict=True))
    assert s[150.0] < 1.0 and s[300.0] < 0.3
    assert s[300.0] < s[150.0] / 3.0  # it keeps falling
    assert al.dropped == 0 and al.restarts == 0


def test_the_sigma_carries_the_accelerometers_bias_instability():
    """On a straight leg a drift of the accelerometers' bias has the t^3 content a heading
    error makes of the pairs: the fit's sigma carries the profile's instability (10 ug) as the
    swaying-base gyrocompass's own term for the same span (within 20 %), the floor its error
    sits on at 600 s; after a 90 deg turn the heading is told by the change of velocity too,
    and the instability's part is lower (0.7 x here)."""
    from gyroservice.aligners.sway_model import accel_flicker_heading_var_rad2
    from gyroservice.earth import Site

    b = fog_class_profile(RATE_HZ).accel_bias_instability_mps2
    _, al = run_fit(300.0, clean=True, accel_instability_mps2=b, every_s=300.0)
    est = al.estimate()
    assert est is not None
    site = Site(est.latitude_rad, est.longitude_rad, 0.0)
    expected = math.sqrt(accel_flicker_heading_var_rad2(b, 0.0, site, est.duration_s))
    assert 0.8 < est.heading_drift_sigma_rad / expected < 1.2
    assert est.heading_sigma_rad > est.heading_drift_sigma_rad
    _, turned = run_fit(
        300.0, turns=((90.0, START_S + 20.0),), clean=True, accel_instability_mps2=b, every_s=300.0
    )
    t_est = turned.estimate()
    assert t_est is not None and t_est.heading_drift_sigma_rad < 0.9 * est.heading_drift_sigma_rad


def test_a_turn_makes_the_heading_observable_at_once():
    """A 90 deg turn 20 s into the data: within 2 deg (and its sigma below 1 deg) by 60 s,
    far sooner than on the straight leg."""
    rows, _ = run_fit(60.0, turns=((90.0, START_S + 20.0),), seed=3)
    t60 = rows[rows[:, 0] == 60.0][0]
    assert abs(t60[1]) < 2.0 and t60[2] < 1.0 and abs(t60[1]) < 3.0 * t60[2]
    straight, _ = run_fit(60.0, seed=3)
    assert straight[straight[:, 0] == 60.0][0][2] > 3.0 * t60[2]


def test_no_aiding_no_estimate_and_a_late_record_is_counted():
    tr = ship_truth(RATE_HZ, 30.0, turns=(), start_s=0.0, speed_up_s=10.0)
    al = InMotionAligner(RATE_HZ, tr.lla[0, 0], tr.lla[0, 1])
    blocks = list(noisy_blocks(tr, ImuErrors(), 0, block_s=1.0))
    for b in blocks[:10]:
        al.update(b)
    assert al.estimate() is None  # IMU data alone: no heading
    al.aid(SpeedCourse(1.0, 1.0, 0.0, "t"))  # older than the IMU data kept
    assert al.dropped == 1
    al.aid(SpeedCourse(9.5, 1.0, 0.0, "t"))
    assert al.estimate() is None  # one velocity epoch: no pair yet
    al.aid(SpeedCourse(20.5, 1.0, 0.0, "t"))  # waits for the data
    assert al.dropped == 1 and al.duration_s == 0.0


@pytest.mark.parametrize("gap_s", [8.0])
def test_a_gap_in_the_velocity_restarts_the_fit(gap_s):
    tr = ship_truth(RATE_HZ, 40.0, turns=(), start_s=0.0, speed_up_s=10.0)
    al = InMotionAligner(RATE_HZ, tr.lla[0, 0], tr.lla[0, 1])
    t_aid = 0.5
    for b in noisy_blocks(tr, ImuErrors(), 0, block_s=1.0):
        if t_aid <= b.t_s[-1] and not 15.0 < t_aid < 15.0 + gap_s:
            k = int(round(t_aid * RATE_HZ))
            v = tr.v_ned_mps[k]
            al.aid(SpeedCourse(t_aid, math.hypot(v[0], v[1]), math.atan2(v[1], v[0]) % (2 * math.pi), "t"))
        t_aid += 1.0
        al.update(b)
    assert al.restarts == 1
    assert al.duration_s < 40.0 - 15.0 - gap_s
