"""Re-acquisition after a long outage (gyroservice.nav.measurements.Reacquisition) against
PyPI ``python-ins`` truth (tests/helpers/voyage.py).

The failure it mends: fixes at 1 Hz, then a 500 s outage in which the accelerometers pick
up a bias step the profile does not allow for (400 / -300 ug), so the free-inertial
position drifts ~500 m, far past its sigma (~65 m). When the fixes come back every one is
rejected by the gate, forever. With re-acquisition, the 10th consistent rejected fix
inflates the covariance and is used: the position is back to metres, the velocity to
decimetres, the heading no worse. One 50 m jump, or a burst of fixes that scatter (or
one shorter than the run), is still rejected."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from gyroservice.aiding.records import Position, SpeedCourse
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site, radii_m
from gyroservice.nav import Navigator, NavigatorOptions
from gyroservice.nav import measurements as meas
from gyroservice.samples import ImuBlock
from gyroservice.state import BaseMotion
from tests.helpers.voyage import (
    aligned_solution,
    draw_errors,
    fog_class_profile,
    noisy_blocks,
    position_error_ned_m,
    ship_truth,
)

RATE_HZ = 25.0
T_END_S = 800.0
OUTAGE_S = (200.0, 700.0)
#: the unmodelled accelerometer bias step at the outage's start (body, ug)
BIAS_STEP_MPS2 = np.array([400.0, -300.0, 0.0]) * 9.80665e-6
TURNS = ((90.0, 150.0), (-120.0, 400.0), (45.0, 650.0))


@pytest.fixture(scope="module")
def truth():
    return ship_truth(RATE_HZ, 900.0, turns=TURNS)


def _lla(s):
    return np.array([s.latitude_rad, s.longitude_rad, s.height_m])


def _fix(truth, k, t, rng, offset_ne_m=(0.0, 0.0), sigma_m=3.0):
    lat, lon, h = truth.lla[k]
    rm, rn = radii_m(lat)
    dn, de = rng.normal(0.0, sigma_m, 2) + np.asarray(offset_ne_m)
    return Position(t, lat + dn / (rm + h), lon + de / ((rn + h) * np.cos(lat)), None, sigma_m, "test")


def _sog(truth, k, t, rng):
    v = truth.v_ned_mps[k]
    return SpeedCourse(
        t,
        float(np.hypot(v[0], v[1])) + rng.normal(0, 0.05),
        float(np.arctan2(v[1], v[0])) + rng.normal(0, np.radians(0.3)),
        "test",
    )


def outage_run(truth, options, aid="position", t_end_s=T_END_S):
    """Aid at 1 Hz outside OUTAGE_S (``aid``: "position", "speed_course" or "both"); from its
    start on the accelerometers carry BIAS_STEP_MPS2. Returns the navigator and the last errors
    (position m, velocity m/s, heading deg) and the heading sigma (deg)."""
    prof = fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(8)
    err = draw_errors(prof, rng)
    nav = Navigator(Site(*truth.lla[0]), aligned_solution(truth, err, prof, rng), prof, RATE_HZ, options)
    nav.set_motion(BaseMotion.MOVING)
    rng = np.random.default_rng(9)
    for clean in noisy_blocks(truth, err, 8, block_s=1.0, stop=int(round(t_end_s * RATE_HZ))):
        t = float(clean.t_s[-1])
        b = clean
        if t > OUTAGE_S[0]:
            b = ImuBlock.from_arrays(clean.t_s, clean.gyro_rad_s, clean.accel_mps2 + BIAS_STEP_MPS2)
        nav.update(b)
        k = int(round(t * RATE_HZ))
        if not OUTAGE_S[0] <= t < OUTAGE_S[1]:
            if aid in ("position", "both"):
                nav.aid(_fix(truth, k, t, rng))
            if aid in ("speed_course", "both"):
                nav.aid(_sog(truth, k, t, rng))
    s = nav.state()
    pos_err = float(np.hypot(*position_error_ned_m(_lla(s), truth.lla[k])[:2]))
    vel_err = float(np.abs(s.velocity_ned_mps[:2] - truth.v_ned_mps[k, :2]).max())
    head_err = float(np.degrees(attitude_error_ned(s.C_bn, truth.C_bn(k))[2]))
    return nav, pos_err, vel_err, head_err, float(np.degrees(s.heading_sigma_rad))


N_AFTER = int(T_END_S - OUTAGE_S[1]) + 1  # records after the outage (at 700, 701, ... 800 s)


@pytest.fixture(scope="module")
def never(truth):
    return outage_run(truth, NavigatorOptions(position_reacquire_after=0))


def test_without_reacquisition_the_fixes_after_the_outage_are_rejected_forever(never):
    nav, pos_err, *_ = never
    c = nav.counters["position"]
    assert c.rejected == N_AFTER and c.reacquired == 0  # every one after the outage
    assert pos_err > 300.0


def test_the_tenth_consistent_rejected_fix_reacquires(truth, never, caplog):
    """Defaults (10 fixes): 9 rejected, the 10th re-acquires (counted, logged at WARNING),
    every later one used; the position back within metres, the velocity within 0.3 m/s,
    the heading error within a sigma of the run that never re-acquired."""
    with caplog.at_level(logging.WARNING, logger="gyroservice.nav"):
        nav, pos_err, vel_err, head_err, head_sigma = outage_run(truth, NavigatorOptions())
    c = nav.counters["position"]
    print(
        "reacquire: rejected",
        c.rejected,
        "position error m",
        pos_err,
        "velocity m/s",
        vel_err,
        "heading deg",
        head_err,
        "never:",
        never[1],
        never[3],
    )
    assert NavigatorOptions().position_reacquire_after == 10
    assert c.reacquired == 1 and c.rejected == 9 and c.used == c.received - 9
    assert pos_err < 10.0 and vel_err < 0.3
    assert abs(head_err) < abs(never[3]) + head_sigma
    warned = [r for r in caplog.records if getattr(r, "event", None) == "reacquired"]
    assert (
        len(warned) == 1
        and warned[0].levelno == logging.WARNING
        and "position re-acquired" in warned[0].getMessage()
    )


def test_speed_course_reacquires_only_when_asked(truth):
    """The same outage with SOG/COG instead of fixes: the velocity is ~1 m/s off and every
    record is rejected with the default (SOG never re-acquires); with
    speed_course_reacquire_after = 10 the 10th re-acquires and the velocity recovers."""
    nav, _, vel_err, *_ = outage_run(truth, NavigatorOptions(), aid="speed_course")
    c = nav.counters["speed_course"]
    assert c.rejected == N_AFTER and c.reacquired == 0 and vel_err > 0.5
    nav, _, vel_err, *_ = outage_run(
        truth, NavigatorOptions(speed_course_reacquire_after=10), aid="speed_course"
    )
    c = nav.counters["speed_course"]
    assert c.reacquired == 1 and c.rejected == 9 and vel_err < 0.3


def test_fixes_that_reacquire_let_sog_back_in(truth):
    """Fixes and SOG/COG after the outage (SOG never re-acquires by default): both are
    rejected until the 10th fix re-acquires; its velocity inflation lets SOG/COG pass the
    gate again at once."""
    nav, pos_err, vel_err, *_ = outage_run(truth, NavigatorOptions(), aid="both")
    pos, sc = nav.counters["position"], nav.counters["speed_course"]
    assert pos.reacquired == 1 and pos.rejected == 9
    assert sc.reacquired == 0 and sc.rejected == 9 and sc.used == sc.received - 9
    assert pos_err < 10.0 and vel_err < 0.3


def test_a_jump_and_bursts_that_do_not_agree_stay_rejected(truth):
    """Under way with good 1 Hz fixes: one fix 50 m off, later 15 in a row each 50 m off
    in a random direction, later 6 in a row all 50 m off the same way (fewer than the 10
    a re-acquisition needs): all 22 rejected, none re-acquires, the estimate unmoved."""
    prof = fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(8)
    err = draw_errors(prof, rng)
    nav = Navigator(Site(*truth.lla[0]), aligned_solution(truth, err, prof, rng), prof, RATE_HZ)
    nav.set_motion(BaseMotion.MOVING)
    rng = np.random.default_rng(3)
    worst = 0.0
    for b in noisy_blocks(truth, err, 8, block_s=1.0, stop=int(round(300 * RATE_HZ))):
        nav.update(b)
        t = float(b.t_s[-1])
        k = int(round(t * RATE_HZ))
        sec = int(round(t))
        offset = (0.0, 0.0)
        if sec == 100:
            offset = (30.0, 40.0)
        elif 150 <= sec < 165:
            a = rng.uniform(0, 2 * np.pi)
            offset = (50.0 * np.cos(a), 50.0 * np.sin(a))
        elif 200 <= sec < 206:
            offset = (-50.0, 0.0)
        nav.aid(_fix(truth, k, t, rng, offset))
        worst = max(worst, float(np.hypot(*position_error_ned_m(_lla(nav.state()), truth.lla[k])[:2])))
    c = nav.counters["position"]
    assert c.rejected == 22 and c.reacquired == 0 and c.used == c.received - 22
    assert worst < 10.0


def _z(y, sigma=3.0):
    return meas.Measurement(
        "position", np.asarray(y, dtype=float), np.zeros((2, meas.N_STATES)), np.eye(2) * sigma**2
    )


def test_the_run_fits_an_offset_and_a_drift():
    """Innovations 200 m + 1.5 m/s drift with 3 m noise: found on the 5th, offset and drift
    right; the same with one record 40 m out of line: not found; a record past the window
    drops the oldest."""
    rng = np.random.default_rng(1)
    r = meas.Reacquisition(5, 60.0, 0.9999)
    ys = [np.array([200.0, -120.0]) + np.array([1.5, 0.5]) * t + rng.normal(0, 3.0, 2) for t in range(5)]
    assert all(r.rejected(float(t), _z(y)) is None for t, y in enumerate(ys[:4]))
    found = r.rejected(4.0, _z(ys[4]))
    assert found is not None
    assert np.allclose(found.offset, [206.0, -118.0], atol=6.0) and np.allclose(
        found.drift_per_s, [1.5, 0.5], atol=2.0
    )
    bad = [y.copy() for y in ys]
    bad[2] += [40.0, 0.0]
    assert all(r.rejected(float(t), _z(y)) is None for t, y in enumerate(bad))
    r = meas.Reacquisition(3, 10.0, 0.9999)
    assert r.rejected(0.0, _z([100.0, 0.0])) is None and r.rejected(1.0, _z([100.0, 0.0])) is None
    assert r.rejected(20.0, _z([100.0, 0.0])) is None  # the first two are older than the window
    with pytest.raises(ValueError):
        meas.Reacquisition(2, 10.0, 0.9999)
    # records at one time (several sources at one epoch): the drift is not defined, the offset is
    r = meas.Reacquisition(3, 10.0, 0.9999)
    assert r.rejected(5.0, _z([100.0, 1.0])) is None and r.rejected(5.0, _z([101.0, -1.0])) is None
    found = r.rejected(5.0, _z([99.0, 0.0]))
    assert (
        found is not None and np.allclose(found.offset, [100.0, 0.0]) and np.allclose(found.drift_per_s, 0.0)
    )


@pytest.mark.parametrize("n", [1, 2])
def test_one_or_two_records_are_refused_by_the_options(n):
    with pytest.raises(ValueError, match="neither 0"):
        NavigatorOptions(position_reacquire_after=n)
