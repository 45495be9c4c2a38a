"""The navigator's measurements against pyins truth: SOG/COG, position and water-speed
aiding, the chi-square gates (a 50 m position jump and a SOG of 40 kn rejected and
counted), ZUPT at a stop (the heading sigma shrinks), zero mean displacement while
swaying in place, stale and early records, the bounded queue."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.aiding.records import Position, SpeedCourse, WaterSpeed
from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site, radii_m
from gyroservice.nav import Navigator, NavigatorOptions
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
KN_MPS = 1852.0 / 3600.0
#: 30 min with turns every few minutes (the heading becomes observable through them)
TURNS_30MIN = ((90.0, 150.0), (-120.0, 400.0), (45.0, 650.0), (90.0, 1000.0), (-90.0, 1400.0))


def _setup(truth, seed, options=None, profile=None):
    prof = profile or fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(seed)
    err = draw_errors(prof, rng)
    sol = aligned_solution(truth, err, prof, rng)
    nav = Navigator(Site(*truth.lla[0]), sol, prof, RATE_HZ, options)
    return nav, err, sol


def _k(truth, t_s):
    return int(round(t_s * RATE_HZ))


def _lla(s):
    return np.array([s.latitude_rad, s.longitude_rad, s.height_m])


def _sog_cog(truth, k, rng):
    v = truth.v_ned_mps[k]
    sog = float(np.hypot(v[0], v[1]))
    return sog + rng.normal(0, 0.05), float(np.arctan2(v[1], v[0])) + rng.normal(0, np.radians(0.3))


@pytest.fixture(scope="module")
def voyage():
    return ship_truth(RATE_HZ, 1800.0, turns=TURNS_30MIN)


def test_sog_cog_aiding_keeps_the_heading(voyage):
    """SOG/COG at 1 Hz, 30 min under way: the heading error stays within the still-base
    alignment bound + 0.05 deg (R-NAV), the aiding is used, the sigma shrinks through
    the turns and stays honest; the velocity error stays at the aiding's level."""
    nav, err, sol = _setup(voyage, 5)
    nav.set_motion(BaseMotion.MOVING)
    rng = np.random.default_rng(6)
    worst_head, worst_v, z = 0.0, 0.0, []
    for b in noisy_blocks(voyage, err, 5, block_s=1.0):
        nav.update(b)
        k = _k(voyage, b.t_s[-1])
        if np.hypot(*voyage.v_ned_mps[k, :2]) > 0.5:
            nav.aid(SpeedCourse(float(b.t_s[-1]), *_sog_cog(voyage, k, rng), "test"))
        s = nav.state()
        e = attitude_error_ned(s.C_bn, voyage.C_bn(k))[2]
        worst_head = max(worst_head, abs(np.degrees(e)))
        worst_v = max(worst_v, float(np.abs(s.velocity_ned_mps[:2] - voyage.v_ned_mps[k, :2]).max()))
        z.append(e / s.heading_sigma_rad)
    c = nav.counters["speed_course"]
    assert c.received > 1700 and c.used == c.received and c.rejected == 0
    assert worst_head <= sol.heading_sigma_deg + 0.05
    assert np.degrees(nav.state().heading_sigma_rad) < 0.8 * sol.heading_sigma_deg
    assert np.mean(np.abs(z) < 2.5) > 0.95
    assert worst_v < 0.3


def test_bad_aids_are_rejected_and_counted(voyage):
    """Good 1 Hz fixes are used; a 50 m jump in one fix and one SOG of 40 kn are rejected
    by their gates, counted, and leave the estimate alone."""
    nav, err, _ = _setup(voyage, 8)
    nav.set_motion(BaseMotion.MOVING)
    rng = np.random.default_rng(9)
    stop = _k(voyage, 600.0)
    jump_at, sog_at = 300, 400
    for b in noisy_blocks(voyage, err, 8, block_s=1.0, stop=stop):
        nav.update(b)
        t = float(b.t_s[-1])
        k = _k(voyage, t)
        lat, lon, h = voyage.lla[k]
        rm, rn = radii_m(lat)
        dn, de = rng.normal(0, 3.0, 2) + (np.array([30.0, 40.0]) if int(t) == jump_at else 0.0)
        nav.aid(Position(t, lat + dn / (rm + h), lon + de / ((rn + h) * np.cos(lat)), None, 3.0, "test"))
        sog, cog = _sog_cog(voyage, k, rng)
        nav.aid(SpeedCourse(t, 40 * KN_MPS if int(t) == sog_at else sog, cog, "test"))
        if int(t) in (jump_at, sog_at):
            s = nav.state()
            assert np.hypot(*position_error_ned_m(_lla(s), voyage.lla[k])[:2]) < 10.0
            assert np.abs(s.velocity_ned_mps[:2] - voyage.v_ned_mps[k, :2]).max() < 0.3
    pos, sc = nav.counters["position"], nav.counters["speed_course"]
    assert pos.received == sc.received == 600
    assert pos.rejected == 1 and pos.used == 599
    assert sc.rejected == 1 and sc.used == 599
    assert pos.reacquired == sc.reacquired == 0  # one jump never re-acquires


def test_the_gate_is_the_chi_square_quantile(voyage):
    """A fix 12 m off (chi-square ~14 with 2 rows) is rejected at gate 0.999 (threshold
    13.8) and used at 0.999999 (27.6): the gate, not luck, decides."""
    used = {}
    for gate in (0.999, 0.999999):
        nav, err, _ = _setup(voyage, 8, NavigatorOptions(gate_probability=gate))
        nav.set_motion(BaseMotion.MOVING)
        for b in noisy_blocks(voyage, err, 8, block_s=1.0, stop=_k(voyage, 200.0)):
            nav.update(b)
            t = float(b.t_s[-1])
            lat, lon, h = voyage.lla[_k(voyage, t)]
            nav.aid(Position(t, lat, lon, None, 3.0, "test"))
        rm, _ = radii_m(lat)
        nav.aid(Position(t, lat + 12.0 / (rm + h), lon, None, 3.0, "test"))
        c = nav.counters["position"]
        assert 11.0 < c.last_chi2 < 17.0
        used[gate] = (c.used, c.rejected)
    assert used[0.999] == (200, 1) and used[0.999999] == (201, 0)


def test_zupt_at_a_stop_shrinks_the_heading_sigma():
    """Under way with turns, then a stop: with ZUPT the heading sigma shrinks (the stop
    gyrocompasses again); without ZUPT it does not. The error stays inside the sigma."""
    truth = ship_truth(RATE_HZ, 1500.0, stop_s=600.0, turns=TURNS_30MIN[:3])
    ratio = {}
    for zupt in (True, False):
        nav, err, _ = _setup(truth, 11, NavigatorOptions(zupt=zupt))
        nav.set_motion(BaseMotion.MOVING)
        at_stop = None
        for b in noisy_blocks(truth, err, 11, block_s=1.0):
            nav.update(b)
            if float(b.t_s[-1]) >= 700.0 and nav.motion is BaseMotion.MOVING:  # at rest from 660 s
                at_stop = nav.state().heading_sigma_rad
                nav.set_motion(BaseMotion.STILL)
        s = nav.state()
        assert at_stop is not None
        ratio[zupt] = s.heading_sigma_rad / at_stop
        e = attitude_error_ned(s.C_bn, truth.C_bn(len(truth.t_s) - 1))[2]
        assert abs(e) < 2.5 * s.heading_sigma_rad
        c = nav.counters["zupt"]
        if zupt:
            assert c.used > 750 and c.rejected <= 2
            assert np.abs(s.velocity_ned_mps).max() < 0.01
        else:
            assert c.received == 0
    assert ratio[True] < 0.95 and ratio[False] >= 1.0, ratio


def test_swaying_in_place_bounds_the_position():
    """Moored and swaying for 20 min (no aiding): zero mean displacement keeps the
    position within metres, free inertial drifts far more; the anchor is dropped when
    the verdict changes."""
    truth = ship_truth(RATE_HZ, 1200.0, speed_mps=0.0, turns=())
    errors_m = {}
    for sway in (True, False):
        nav, err, _ = _setup(truth, 12, NavigatorOptions(sway_displacement=sway))
        nav.set_motion(BaseMotion.SWAYING)
        for b in noisy_blocks(truth, err, 12, block_s=5.0):
            nav.update(b)
        s = nav.state()
        errors_m[sway] = float(np.hypot(*position_error_ned_m(_lla(s), truth.lla[-1])[:2]))
        if sway:
            assert nav.counters["sway_displacement"].used >= 1190
            assert (
                s.position_sigma_m < 1.1 * nav.options.initial_position_sigma_m
            )  # relative: the site's sigma stays
            nav.set_motion(BaseMotion.MOVING)
            assert not nav.kf.anchor and np.all(nav.kf.P[18:21, :] == 0.0)
    assert errors_m[True] < 5.0 and errors_m[True] < 0.3 * errors_m[False], errors_m


def test_water_speed_with_a_current(voyage):
    """Speed through water along the fore axis with an unknown 0.3 m/s current: used, the
    velocity error stays at the current's level and inside the filter's sigma (the
    current is a state: with the log alone it is not averaged away as noise)."""
    nav, err, _ = _setup(voyage, 13)
    nav.set_motion(BaseMotion.MOVING)
    current = np.array([0.2, -0.22, 0.0])
    rng = np.random.default_rng(14)
    for b in noisy_blocks(voyage, err, 13, block_s=1.0, stop=_k(voyage, 900.0)):
        nav.update(b)
        k = _k(voyage, float(b.t_s[-1]))
        stw = float(voyage.C_bn(k)[0] @ (voyage.v_ned_mps[k] - current)) + rng.normal(0, 0.05)
        nav.aid(WaterSpeed(float(b.t_s[-1]), stw, "test"))
    s = nav.state()
    c = nav.counters["water_speed"]
    assert c.used >= 890 and c.rejected <= 5
    ev = np.abs(s.velocity_ned_mps[:2] - voyage.v_ned_mps[_k(voyage, 900.0), :2])
    assert ev.max() < 1.0
    assert ev.max() < 3 * s.velocity_sigma_mps


def test_stale_early_and_switched_off_records(voyage):
    nav, err, _ = _setup(voyage, 15, NavigatorOptions(aid_queue_length=8, water_speed=False))
    nav.set_motion(BaseMotion.MOVING)
    blocks = noisy_blocks(voyage, err, 15, block_s=1.0)
    for _ in range(10):
        nav.update(next(blocks))
    lat, lon, _h = voyage.lla[_k(voyage, 5.0)]
    nav.aid(Position(5.0, lat, lon, None, 3.0, "test"))  # 5 s old: stale
    assert nav.counters["position"].rejected == 1
    nav.aid(WaterSpeed(9.5, 0.0, "test"))  # switched off: received only
    assert nav.counters["water_speed"].received == 1 and nav.counters["water_speed"].used == 0
    for j in range(20):  # from the future: queued, at most 8
        lat, lon, _h = voyage.lla[_k(voyage, 11.0 + j)]
        nav.aid(Position(11.0 + j, lat, lon, None, 3.0, "test"))
    assert len(nav._queue) == 8 and nav.counters["position"].rejected == 13
    for _ in range(25):
        nav.update(next(blocks))
    assert len(nav._queue) == 0 and nav.counters["position"].used == 8
    assert len(nav.mech.history.t_s) == nav.mech.history.size  # a fixed ring


def test_malformed_records(voyage):
    """Not a record: a clear TypeError at once. A NaN SOG: received and rejected."""
    nav, err, _ = _setup(voyage, 16)
    nav.update(next(noisy_blocks(voyage, err, 16, block_s=2.0)))
    with pytest.raises(TypeError, match="not an aiding record"):
        nav.aid((1.0, 2.0))  # type: ignore[arg-type]
    nav.aid(SpeedCourse(1.5, float("nan"), 0.0, "test"))
    c = nav.counters["speed_course"]
    assert (c.received, c.used, c.rejected) == (1, 0, 1)


def test_scalar_radii_are_the_array_ones_to_the_bit():
    """earth.radii_m_scalar (the aids' and the filter correction's) gives radii_m's numbers."""
    from gyroservice.earth import radii_m, radii_m_scalar

    lats = np.random.default_rng(8).uniform(-0.5 * np.pi, 0.5 * np.pi, 2000)
    rm, rn = radii_m(lats)
    got = np.array([radii_m_scalar(float(x)) for x in lats])
    np.testing.assert_array_equal(got[:, 0], rm)
    np.testing.assert_array_equal(got[:, 1], rn)
