"""The speed correction of a gyrocompass solution found under way
(gyroservice.engine.speed_correction) and the engine's use of it, against the independent
truth of PyPI ``python-ins`` (``pyins.sim.generate_imu``: its own Earth model and its own
trajectory-to-IMU integration).

A ship steaming straight at 5 m/s (calm, or in a narrow-band random swell), FOG class
(ARW 0.0005 deg/sqrt(h), bias 0.003 deg/h), the north finder alone: with a speed log its
heading is within the still-base bound + 0.1 deg, without one it is off by the predicted
v_N / (R Omega cos L). Under way with nothing giving the speed: the one reason string, in
the journal once, and no new heading.
"""

from __future__ import annotations

import logging
import math

import pytest

from gyroservice.aiding.records import SpeedCourse, WaterSpeed
from gyroservice.constants import OMEGA_IE_RAD_S
from gyroservice.earth import radii_m_scalar
from gyroservice.engine.speed_correction import (
    UNDER_WAY_NO_SPEED,
    correct_with_ground_track,
    correct_with_log,
    floor_rad,
    speed_error_rad,
    transport_rate_ned_rad_s,
)
from tests.helpers import voyage as vy
from tests.helpers.straight_leg import north_finder, straight_leg

DEG = math.pi / 180.0
RATE_HZ = 100.0  # the voyage's
ALIGN_S = 120.0
SPEED_MPS = 5.0


def predicted_error_deg(v_north_mps: float, lat_deg: float) -> float:
    """The classical gyrocompass speed error v_N / (R_M Omega cos L), deg."""
    rm, _ = radii_m_scalar(lat_deg * DEG)
    return math.degrees(v_north_mps / (rm * OMEGA_IE_RAD_S * math.cos(lat_deg * DEG)))


# ---------------------------------------------------------------- the formulas
def test_transport_rate_is_the_velocity_over_the_radii():
    """omega_en from (v_N, v_E): east/(R_N), -north/(R_M), -east tan L/(R_N)."""
    lat = 60.0 * DEG
    rm, rn = radii_m_scalar(lat)
    w = transport_rate_ned_rad_s(3.0, -4.0, lat, 100.0)
    assert w == pytest.approx([-4.0 / (rn + 100.0), -3.0 / (rm + 100.0), 4.0 * math.tan(lat) / (rn + 100.0)])


@pytest.mark.parametrize("lat_deg", [0.0, 45.0, 60.0, 70.0])
def test_speed_error_is_the_classical_one(lat_deg):
    """Small speeds: v_N / (R_M Omega cos L) (north course positive: the gyrocompass reads
    east of the truth); no error on an east or west course beyond the scale of the rate."""
    for course_deg in (0.0, 45.0, 180.0, 300.0):
        v_n, v_e = 0.5 * math.cos(course_deg * DEG), 0.5 * math.sin(course_deg * DEG)
        got = math.degrees(speed_error_rad(v_n, v_e, lat_deg * DEG))
        assert got == pytest.approx(predicted_error_deg(v_n, lat_deg), rel=0.01, abs=1e-9)
    assert speed_error_rad(0.0, 5.0, lat_deg * DEG) == 0.0


@pytest.mark.parametrize("lat_deg", [45.0, 60.0])
@pytest.mark.parametrize("course_deg", [0.0, 30.0, 135.0, 180.0, 250.0])
def test_the_log_correction_recovers_the_true_heading(lat_deg, course_deg):
    """A gyrocompass on a ship at ``course_deg`` reads psi + err(v): the correction from the
    speed through water along its own (iterated) heading gives psi back to 1e-9 rad, whatever
    the course; each iteration gains 1 / |d err / d psi| ~ R W cos L / stw (23 at 10 m/s,
    60 N), so from ~0.04 rad to the 1e-10 rad tolerance takes at most 7."""
    psi, lat = course_deg * DEG, lat_deg * DEG
    for stw in (2.0, 5.0, 10.0):
        psi_gc = psi + speed_error_rad(stw * math.cos(psi), stw * math.sin(psi), lat)
        c = correct_with_log(psi_gc, stw, lat)
        assert abs(c.heading_rad - psi) < 1e-9, (stw, c)
        assert c.iterations <= 7
        assert c.correction_rad == pytest.approx(psi_gc - psi, abs=1e-9)


def test_records_that_are_not_physical_are_ignored():
    """A NaN or negative speed, a NaN course or time is never used (no correction from it)."""
    from gyroservice.engine.speed_correction import SpeedAiding

    sa = SpeedAiding(
        1.0, 0.0, stw_sigma_mps=0.1, current_sigma_mps=0.5, sog_sigma_mps=0.1, cog_sigma_rad=0.01
    )
    for rec in (
        WaterSpeed(1.0, math.nan, "x"),
        WaterSpeed(1.0, -3.0, "x"),
        WaterSpeed(math.nan, 5.0, "x"),
        SpeedCourse(1.0, 5.0, math.nan, "x"),
        SpeedCourse(1.0, math.inf, 0.0, "x"),
    ):
        sa.take(rec)
    assert sa.speed_mps(2.0) is None and sa.correction(0.3, 2.0) is None
    sa.take(WaterSpeed(1.0, 5.0, "x"))
    assert sa.speed_mps(2.0) == 5.0 and sa.speed_mps(1.0 + 2.0 * sa.max_age_s) is None


def test_ground_track_correction_needs_no_iteration():
    """From SOG/COG: the velocity itself (course and heading need not agree: leeway, drift)."""
    lat, psi, cog = 60.0 * DEG, 10.0 * DEG, 20.0 * DEG
    v_n, v_e = 5.0 * math.cos(cog), 5.0 * math.sin(cog)
    psi_gc = psi + speed_error_rad(v_n, v_e, lat)
    c = correct_with_ground_track(psi_gc, 5.0, cog, lat)
    assert abs(c.heading_rad - psi) < 1e-12 and c.source == "sog_cog"


@pytest.mark.parametrize("lat_deg", [45.0, 60.0])
def test_the_floor_is_the_current_and_the_log_error(lat_deg):
    """The log does not see the current: a current c_N over ground, or a log reading
    d_stw too high, leaves exactly c_N / (R_M W cos L), d_stw cos psi / (R_M W cos L): the
    floor :func:`floor_rad` states, and the correction's sigma is that of both."""
    lat, psi = lat_deg * DEG, 20.0 * DEG
    for c_n, d_stw in ((0.5, 0.0), (0.0, 0.1), (-0.3, 0.1)):
        v_n, v_e = SPEED_MPS * math.cos(psi) + c_n, SPEED_MPS * math.sin(psi)  # over ground
        psi_gc = psi + speed_error_rad(v_n, v_e, lat)
        corr = correct_with_log(psi_gc, SPEED_MPS + d_stw, lat)
        left = psi_gc - psi - corr.correction_rad  # what the correction did not remove
        expected = floor_rad(c_n - d_stw * math.cos(psi), lat)
        assert left == pytest.approx(expected, rel=0.03, abs=1e-7), (c_n, d_stw)
    sig = correct_with_log(psi, SPEED_MPS, lat, stw_sigma_mps=0.1, current_sigma_mps=0.5).sigma_rad
    assert sig == pytest.approx(floor_rad(math.hypot(0.1 * math.cos(psi), 0.5), lat), rel=0.02)


def test_under_way_only_a_speed_corrected_solution_is_judged():
    """Realignment.judge under way: a solution without ``speed_correction`` in its details
    proposes nothing (counted as dropped), whatever its sigma; the same solution corrected
    goes to the usual rules (here: a better heading, a small jump: a refinement)."""
    from types import SimpleNamespace

    from gyroservice.attitude import dcm_bn_from_euler
    from gyroservice.engine.realignment import Realignment, RealignMode

    def sol(details):
        return SimpleNamespace(
            C_bn=dcm_bn_from_euler(0.0, 0.0, 0.3),
            heading_deg=math.degrees(0.3),
            heading_sigma_deg=0.01,
            details=details,
        )

    def nav_now():
        return dcm_bn_from_euler(0.0, 0.0, 0.3001), math.radians(0.1)

    r = Realignment(None, 100)
    r.navigator_started()
    assert r.judge(sol({}), math.radians(0.1), nav_now, under_way=True) is None
    assert r.refinements_dropped == 1
    assert r.judge(sol({}), math.radians(0.1), nav_now) is RealignMode.REFINE  # in place: as before
    corrected = sol({"speed_correction": {"correction_deg": 1.2}})
    assert r.judge(corrected, math.radians(0.1), nav_now, under_way=True) is RealignMode.REFINE
    assert r.refinements_dropped == 1


# ---------------------------------------------------------------- through the engine
def log_of(speed_mps):
    """A speed log at 1 Hz reading ``speed_mps`` through water (no current)."""
    return lambda t_s: [WaterSpeed(t_s, speed_mps, "n2k:128259")]


def still_bound_deg(lat_deg: float, T_s: float) -> float:
    """The still-base bound of the FOG class at ``T_s``: ARW / (W cos L sqrt T) with the
    gyro bias floor b / (W cos L), deg."""
    p = vy.fog_class_profile(RATE_HZ)
    w = OMEGA_IE_RAD_S * math.cos(lat_deg * DEG)
    return math.degrees(math.hypot(p.gyro_arw_rad_sqrt_s / (w * math.sqrt(T_s)), p.gyro_bias_sigma_rad_s / w))


@pytest.mark.parametrize(("lat_deg", "course_deg"), [(60.0, 0.0), (45.0, 180.0), (60.0, 225.0), (45.0, 30.0)])
def test_straight_leg_with_a_log_is_corrected(tmp_path, lat_deg, course_deg):
    """Calm sea, 5 m/s, the north finder alone: with the log every published heading is
    within the still-base bound + 0.1 deg and its sigma covers it (3 sigma); without it the
    same data are off by the predicted speed error (within 0.1 deg of it): the gap between
    the two is the correction."""
    tr = straight_leg(lat_deg, course_deg, SPEED_MPS, 0.0)
    pipe, rows = north_finder(tmp_path, tr, lat_deg, log_of(SPEED_MPS))
    bound = still_bound_deg(lat_deg, ALIGN_S)
    assert rows and rows[0][0] <= ALIGN_S + 5.0
    worst = max(abs(e) for _, e, _ in rows)
    assert worst <= bound + 0.1, (worst, bound)
    assert all(abs(e) <= 3.0 * s for _, e, s in rows)
    assert pipe.speed_corrections >= 1 and "speed_correction" in pipe.solution.details
    _, raw = north_finder(tmp_path, tr, lat_deg)
    pred = predicted_error_deg(SPEED_MPS * math.cos(course_deg * DEG), lat_deg)
    assert abs(raw[-1][1] - pred) <= 0.1 + bound, (raw[-1][1], pred)
    assert raw[-1][1] - rows[-1][1] == pytest.approx(pred, abs=0.02)


def test_straight_leg_in_a_swell_with_a_log_matches_the_moored_ship(tmp_path):
    """In the random swell (``sway``): the corrected heading on a 5 m/s leg south at 60 N
    is what the same unit in the same sea finds at rest (within 0.1 deg at every published
    step), the correction applied the predicted -1.23 deg (the unaided error on these data:
    benchmarks/speed_correction.py)."""
    lat = 60.0
    rest = north_finder(tmp_path, straight_leg(lat, 180.0, 0.0, 1.0), lat)[1]
    tr = straight_leg(lat, 180.0, SPEED_MPS, 1.0)
    pipe, logged = north_finder(tmp_path, tr, lat, log_of(SPEED_MPS))
    assert pipe.method_used == "sway" and len(logged) == len(rest)
    gap = max(abs(a[1] - b[1]) for a, b in zip(logged, rest, strict=True))
    assert gap <= 0.1, gap
    pred = predicted_error_deg(-SPEED_MPS, lat)
    assert pipe.solution.details["speed_correction"]["correction_deg"] == pytest.approx(pred, rel=0.02)


def test_sog_cog_corrects_too(tmp_path):
    """SOG/COG instead of a log: the velocity over ground, the same correction."""
    lat, course = 60.0, 0.0
    tr = straight_leg(lat, course, SPEED_MPS, 0.0)
    pipe, rows = north_finder(
        tmp_path, tr, lat, lambda t_s: [SpeedCourse(t_s, SPEED_MPS, course * DEG, "n2k:129026")]
    )
    assert max(abs(e) for _, e, _ in rows) <= still_bound_deg(lat, ALIGN_S) + 0.1
    assert pipe.solution.details["speed_correction"]["source"] == "sog_cog"


def test_at_rest_a_log_reading_zero_changes_nothing(tmp_path):
    """A log at the quay (0 m/s): no correction, the same headings and sigmas as without."""
    lat = 45.0
    tr = straight_leg(lat, 30.0, 0.0, 0.0)
    pipe, logged = north_finder(tmp_path, tr, lat, log_of(0.0))
    _, plain = north_finder(tmp_path, tr, lat)
    assert pipe.speed_corrections == 0 and logged == plain


# ---------------------------------------------------------------- under way with nothing
@pytest.fixture(scope="module")
def unaided_voyage(tmp_path_factory):
    """The under-way tests' voyage (calm quay, three turns, 10 min south at 60 N), unaided,
    through the pipeline (tests.helpers.voyage.daemon_voyage), the journal captured."""
    handler = _Capture()
    lg = logging.getLogger("gyroservice.daemon")
    lg.addHandler(handler)
    old = lg.level
    lg.setLevel(logging.INFO)
    try:
        out = vy.daemon_voyage(tmp_path_factory.mktemp("sc"), 0.0, 180.0, 60.0)
    finally:
        lg.removeHandler(handler)
        lg.setLevel(old)
    out["journal"] = handler.messages
    return out


class _Capture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.messages: list[tuple[str | None, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append((getattr(record, "event", None), record.getMessage()))


def test_under_way_without_speed_says_so_once_and_adds_nothing(unaided_voyage):
    """Under way, no speed from anywhere: the status reason is the one string, the journal
    says it once, no refinement or re-alignment is adopted (the navigator's heading
    continues), and the heading is not the speed-error one (-1.23 deg)."""
    run = unaided_voyage
    pipe, rows, tr = run["pipe"], run["rows"], run["truth"]
    assert pipe.state_reason == UNDER_WAY_NO_SPEED
    said = [m for ev, m in run["journal"] if ev == "under_way_no_speed"]
    assert len(said) == 1 and said[0].startswith(UNDER_WAY_NO_SPEED), said
    assert run["end"]["refinements"] == run["departure"]["refinements"] and run["end"]["realignments"] == 0
    leg = [r for r in rows if r[0] > tr.leg_s * RATE_HZ]
    assert leg and all(not r[4] for r in leg)
    e, s = rows[-1][1], rows[-1][2]
    pred = predicted_error_deg(-SPEED_MPS, 60.0)
    assert abs(e) <= 3.0 * s and abs(e - pred) > 0.5 * abs(pred), (e, s, pred)
