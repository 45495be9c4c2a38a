"""The start under way through the engine's pipeline (gyroservice.engine.under_way): the
daemon starting on a ship already at speed, against the independent truth (PyPI
``python-ins``, tests/helpers/start_at_sea.py), FOG class, GNSS at 1 Hz (SOG sigma 0.05 m/s,
COG sigma 0.3 deg, fixes 2 m)."""

from __future__ import annotations

import numpy as np

from gyroservice.state import DaemonState
from tests.helpers.start_at_sea import sea_start

UW = str(DaemonState.ALIGNING_UNDER_WAY)


def _published(rows):
    return [(t, e, s, st) for t, e, s, st in rows if e is not None]


def test_straight_leg_aligns_under_way_and_hands_over_to_the_navigator():
    """Straight at 5 m/s from the first sample: aligning under way (nothing published), then
    the navigator from the fit (start "under way", method in-motion); every published
    heading within 3 sigma; the navigator's heading below 0.5 deg by 300 s."""
    r = sea_start(duration_s=300.0, seed=4)
    states = [st for *_, st in r.rows]
    assert UW in states
    first_pub = next(i for i, (_, e, _, _) in enumerate(r.rows) if e is not None)
    assert all(st == UW for st in states[2:first_pub])  # the still methods took none
    assert r.pipe.start_info.kind == "under way" and r.pipe.method_used == "in-motion"
    nav = r.pipe.navigation_status()
    assert nav["start"] == "under way" and nav["first_heading_t_s"] is not None
    hand = nav["under_way"]["handover"]
    assert hand is not None and 20.0 <= hand["aligning_s"] <= 200.0
    pub = np.array([(t, e, s) for t, e, s, _ in _published(r.rows)])
    assert np.all(np.abs(pub[:, 1]) < 3.0 * pub[:, 2])
    assert abs(pub[-1, 1]) < 0.5 and pub[-1, 2] < 0.5
    assert nav["measurements"]["speed_course"]["used"] > 0  # the filter goes on with them


def test_on_a_straight_leg_the_first_heading_comes_within_a_minute():
    """Straight at 5 m/s: while the fit collects (its own hand-over comes at 131 s at 45 N,
    docs/reports/start-at-sea.md), the configured north finder (sway here) takes the windows,
    from a first window of 60 s while aligning under way; at 60 s its solution, corrected for
    the speed, starts the navigator at the fit's velocity (start "under way"), within 2 deg
    and 3 sigma, with a sigma below the hand-over limit; every later heading within 3 sigma;
    the navigator's position never has to be re-acquired (it started at the ship's speed)."""
    from gyroservice.engine.under_way import FIRST_WINDOW_S, HANDOVER_SIGMA_DEG

    r = sea_start(duration_s=150.0, seed=5)
    pub = _published(r.rows)
    assert pub and pub[0][0] <= FIRST_WINDOW_S + 0.5
    _t0, e0, s0, _ = pub[0]
    assert abs(e0) < 2.0 and abs(e0) < 3.0 * s0 and s0 < HANDOVER_SIGMA_DEG
    assert r.pipe.start_info.kind == "under way"
    hand = r.pipe.under_way.handover
    assert hand is not None and hand["method"] != "in-motion" and hand["aligning_s"] <= FIRST_WINDOW_S
    assert r.pipe.speed_corrections >= 1
    assert all(abs(e) < 3.0 * s for _, e, s, _ in pub)
    assert r.pipe.navigation_status()["measurements"]["position"]["reacquired"] == 0


def test_with_a_turn_the_first_heading_comes_within_a_minute():
    """A 90 deg turn 20 s in: a published heading within 2 deg by 60 s of data, within 3
    sigma throughout."""
    r = sea_start(duration_s=90.0, turns=((90.0, 100.0),), seed=5)
    pub = _published(r.rows)
    assert pub and pub[0][0] <= 60.0
    at60 = [row for row in pub if row[0] <= 60.0][-1]
    assert abs(at60[1]) < 2.0
    assert all(abs(e) < 3.0 * s for _, e, s, _ in pub)


def test_at_rest_the_still_methods_align():
    """0 m/s (the ship alongside, GNSS on): never aligning under way; the still methods
    align as before (start "cold")."""
    r = sea_start(duration_s=150.0, start_s=0.0, speed_mps=0.0, seed=6)
    states = {st for *_, st in r.rows}
    assert UW not in states
    assert r.pipe.start_info.kind == "cold" and r.pipe.under_way.attempts == 0
    assert _published(r.rows), "the still alignment published a heading"


def test_without_aiding_there_is_no_start_under_way():
    """Under way with the aiding configured but silent: the start under way never begins
    (nothing tells the speed), the start is not "under way"."""
    r = sea_start(duration_s=60.0, gnss=False, seed=7)
    assert UW not in {st for *_, st in r.rows}
    assert r.pipe.under_way.attempts == 0 and r.pipe.start_info.kind == "cold"


def test_a_stop_before_the_hand_over_gives_the_still_methods_their_turn():
    """Under way at 0.8 m/s at the start, stopping 10 s in (at rest 60 s later; too small a
    change of velocity for the fit to reach its hand-over): the fit is given up once the SOG
    has been below 0.2 m/s for 10 s, and the still methods align in place (start "cold")."""
    r = sea_start(duration_s=320.0, speed_mps=0.8, stop_s=90.0, seed=9)
    states = [st for *_, st in r.rows]
    assert UW in states
    uw = r.pipe.navigation_status()["under_way"]
    assert uw["handover"] is None and not uw["aligning"] and uw["attempts"] == 1
    last_uw = max(i for i, st in enumerate(states) if st == UW)
    assert r.rows[last_uw][0] < 90.0  # given up soon after the stop
    pub = _published(r.rows)
    assert pub and pub[0][0] > r.rows[last_uw][0] and r.pipe.start_info.kind == "cold"
