"""gyroservice.engine.realignment: the mode as an Enum, the one periodic rule, the refinement
schedule, the jump test and the status block, on their own (the pipeline's use of them is
in tests/test_engine_navigation.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from gyroservice.attitude import dcm_bn_from_euler
from gyroservice.engine.realignment import (
    REALIGN_GROWTH,
    REFINE_DATA_GROWTH,
    REFINE_GAIN,
    REFINE_JUMP_SIGMAS,
    REFINE_NAV_GROWTH,
    Realignment,
    RealignMode,
)


def solution(heading_deg: float, sigma_deg: float):
    """What the rules read of an aligner's Solution: C_bn, heading and its sigma (deg)."""
    return SimpleNamespace(
        C_bn=dcm_bn_from_euler(0.0, 0.0, math.radians(heading_deg)),
        heading_deg=heading_deg,
        heading_sigma_deg=sigma_deg,
    )


def navigator_at(heading_deg: float, sigma_deg: float):
    calls = []

    def nav_now():
        calls.append(1)
        return dcm_bn_from_euler(0.0, 0.0, math.radians(heading_deg)), math.radians(sigma_deg)

    return nav_now, calls


def test_the_periodic_rule_is_one_and_off_without_an_interval():
    r = Realignment(200, 50)
    assert not r.interval_due(199) and r.interval_due(200) and r.interval_due(10_000)
    off = Realignment(None, 50)
    assert not off.interval_due(10**9)


def test_navigating_the_interval_asks_for_a_realignment_once():
    r = Realignment(300, 50)
    r.navigator_started()
    assert r.mode is RealignMode.REFINE and not r.mode.realigning
    asked = [r.ask(False, 0.01, 0.01, 100) for _ in range(5)]
    assert asked == [False, False, True, False, False]  # due at 300 samples; then it collects (no second ask)
    assert r.mode is RealignMode.INTERVAL and r.status()["realigning"] == "interval"
    assert r.status()["refining"] is False


def test_the_sigma_asks_only_when_nothing_collects_and_it_has_grown():
    r = Realignment(None, 50)
    assert not r.ask(True, 1.2 * 0.01, 0.01, 10)  # not grown by REALIGN_GROWTH
    assert r.mode is RealignMode.NONE
    assert r.ask(True, (REALIGN_GROWTH + 0.01) * 0.01, 0.01, 10) and r.mode is RealignMode.SIGMA
    refining = Realignment(None, 50)
    refining.navigator_started()  # the standing refinement collects: the sigma does not take it over
    assert not refining.ask(True, 10.0, 0.01, 10) and refining.mode is RealignMode.REFINE


def test_the_refinement_waits_for_more_data_or_a_grown_navigator_sigma():
    r = Realignment(None, 100)
    # 100 samples since a solve at 1000: data grew by 1.1 < REFINE_DATA_GROWTH
    assert not r.refine_due(1100, 100, False, 0.010, 0.010)
    assert r.refine_due(
        int(1000 * REFINE_DATA_GROWTH) + 1, int(1000 * REFINE_DATA_GROWTH) + 1 - 1000, False, 0.010, 0.010
    )
    assert r.refine_due(1100, 100, False, REFINE_NAV_GROWTH * 0.010, 0.010)  # the navigator drifted
    assert not r.refine_due(1100, 99, False, 1.0, 0.010)  # not a refinement period since the last solve
    assert not r.refine_due(5000, 4000, True, 1.0, 0.010)  # a candidate from the last solve waits


def test_a_better_refinement_is_proposed_and_a_jump_is_refused_and_counted():
    r = Realignment(None, 100)
    r.navigator_started()
    nav_now, calls = navigator_at(30.0, 0.05)
    assert (
        r.judge(solution(30.01, REFINE_GAIN * 0.05 * 0.9), math.radians(0.05), nav_now) is RealignMode.REFINE
    )
    assert calls  # the navigator was brought to this sample for the jump
    worse = solution(30.0, REFINE_GAIN * 0.05 * 1.1)
    assert r.judge(worse, math.radians(0.05), nav_now) is None and r.refinements_refused == 0
    far = 30.0 + 1.1 * REFINE_JUMP_SIGMAS * math.hypot(0.02, 0.05)
    assert r.judge(solution(far, 0.02), math.radians(0.05), nav_now) is None
    assert r.refinements_refused == 1 and r.status()["refinements_refused"] == 1
    assert r.mode is RealignMode.REFINE  # a refinement never ends the standing collection


def test_an_interval_realignment_is_adopted_whatever_the_jump_and_hands_back_to_refinement():
    r = Realignment(10, 5)
    r.navigator_started()
    assert r.ask(False, 0.01, 0.01, 10)
    nav_now, _ = navigator_at(30.0, 0.05)
    assert r.judge(solution(35.0, 0.5), math.radians(0.05), nav_now) is RealignMode.INTERVAL
    assert r.mode is RealignMode.REFINE and r.nav_samples == 0 and r.refinements_refused == 0
    r.adopted(RealignMode.INTERVAL)
    r.adopted(RealignMode.REFINE)
    assert (r.realignments, r.refinements) == (1, 1)
    r.dropped()
    assert r.status() == {
        "realignments": 1,
        "refinements": 1,
        "refinements_refused": 0,
        "refinements_dropped": 1,
        "realigning": None,
        "refining": True,
    }
    r.stopped()
    assert r.mode is RealignMode.NONE and r.status()["refining"] is False


def test_the_jump_is_the_down_component_between_the_two_attitudes():
    jump_deg, combined_deg = Realignment(None, 1).jump(solution(31.0, 0.3), navigator_at(30.0, 0.4)[0])
    assert abs(jump_deg) == pytest.approx(1.0, abs=1e-9)
    assert combined_deg == pytest.approx(0.5, rel=1e-12)
    assert np.isfinite(jump_deg)
