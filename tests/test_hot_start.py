"""Hot start, the restore decision (gyroservice.engine.hot_start) and the pipeline's RESTORED
state, on independent data: PyPI ``python-ins`` truth at a pose, FOG100 noise (white and
low-passed), a fresh turn-on bias drawn from the profile for each start. The first run is
aligned by the differential method; its solution is what the state file would hold."""

import math

import numpy as np
import pytest

from gyroservice.earth import Site
from gyroservice.engine.hot_start import (
    MAX_CHECK_S,
    HotStart,
    HotStartVerdict,
    SavedSolution,
    grown_sigma_rad,
)
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.integrity import IntegrityRule, Verdict
from gyroservice.state import DaemonState
from tests.helpers.imu_errors import DPH
from tests.helpers.restart import (
    IDENT,
    LAT,
    PROF,
    RATE,
    SITE,
    pose,
    restart_block,
    saved_from_first_run,
    verdicts,
)


@pytest.mark.parametrize("noise", ["white", "lowpass"])
def test_unmoved_unit_is_restored_after_one_second_and_stays_agreeing(noise):
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        saved, _ = saved_from_first_run(rng, pose(seed), noise)
        hot = HotStart(saved, SITE, PROF, RATE, age_s=600.0, max_age_s=86_400.0, identity=IDENT)
        v = verdicts(hot, restart_block(rng, pose(seed), noise))
        assert v[0] is HotStartVerdict.AGREES, hot.reason  # decided on the first 1 s window
        assert all(x is HotStartVerdict.AGREES for x in v), hot.reason
        assert hot.account["outcome"] == "restored" and hot.account["decided_after_s"] == pytest.approx(1.0)


@pytest.mark.parametrize("change", ["turned 10 deg", "tilted 1 deg"])
def test_a_unit_moved_while_off_is_never_restored(change):
    """20 starts each: the unit turned by 10 deg (or rolled by 1 deg) between the save and the
    restart. None may be restored (a stale heading published)."""
    restored = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        r, p, y = pose(seed)
        saved, _ = saved_from_first_run(rng, (r, p, y), "lowpass" if seed % 2 else "white", duration_s=30.0)
        moved = (r, p, y + 10.0) if change.startswith("turned") else (r + 1.0, p, y)
        hot = HotStart(saved, SITE, PROF, RATE, age_s=3600.0, max_age_s=86_400.0, identity=IDENT)
        v = verdicts(hot, restart_block(rng, moved, duration_s=3.0))
        restored += any(x is HotStartVerdict.AGREES for x in v)
        assert hot.done and (
            "turned" in hot.reason if change.startswith("turned") else "tilted" in hot.reason
        )
    assert restored == 0


def test_a_small_turn_hidden_at_first_is_caught_as_the_data_grows():
    """A 1 deg turn: within the first second's bound at 45 deg N for some seeds, never
    within the bound after 10 s (the check goes on while restored)."""
    for seed in range(5):
        rng = np.random.default_rng(40 + seed)
        r, p, y = pose(seed)
        saved, _ = saved_from_first_run(rng, (r, p, y))
        hot = HotStart(saved, SITE, PROF, RATE, age_s=60.0, max_age_s=86_400.0, identity=IDENT)
        v = verdicts(hot, restart_block(rng, (r, p, y + 1.0), duration_s=10.0))
        assert v[-1] is HotStartVerdict.REFUSED and "turned" in hot.reason


@pytest.mark.parametrize(
    ("kwargs", "why"),
    [
        ({"age_s": 90_000.0}, "over hot_start_max_age_s"),
        ({"age_s": -3600.0}, "in the future"),
        ({"age_s": None}, "age is unknown"),
        ({"identity": "config-sha256:other"}, "identity differs"),
    ],
)
def test_refused_before_any_data(kwargs, why):
    rng = np.random.default_rng(7)
    saved, _ = saved_from_first_run(rng, pose(0), duration_s=20.0)
    args = {"age_s": 60.0, "max_age_s": 86_400.0, "identity": IDENT, **kwargs}
    hot = HotStart(saved, SITE, PROF, RATE, **args)
    assert hot.done and why in hot.reason
    assert verdicts(hot, restart_block(rng, pose(0), duration_s=2.0))[0] is HotStartVerdict.REFUSED


def test_another_site_is_refused():
    rng = np.random.default_rng(8)
    saved, _ = saved_from_first_run(rng, pose(0), duration_s=20.0)
    hot = HotStart(
        saved, Site.from_deg(LAT + 0.1, 7.0, 0.0), PROF, RATE, age_s=1.0, max_age_s=1e5, identity=IDENT
    )
    assert hot.done and "km from the configured site" in hot.reason


def test_sigma_grows_with_the_outage_as_bias_instability_times_time():
    rng = np.random.default_rng(9)
    saved, _ = saved_from_first_run(rng, pose(0), duration_s=20.0)
    age = 12 * 3600.0
    hot = HotStart(saved, SITE, PROF, RATE, age_s=age, max_age_s=86_400.0, identity=IDENT)
    b = PROF.gyro_bias_instability_dph * DPH
    assert hot.sigma_rad == pytest.approx(math.hypot(saved.heading_sigma_rad, b * age), rel=1e-12)
    assert hot.sigma_rad > saved.heading_sigma_rad
    assert grown_sigma_rad(0.001, 1e-6, -5.0) == 0.001  # no negative outage


def test_a_swaying_base_is_not_judged():
    """pyins: the hull rolls 3 deg / 10 s: the rate scatter is far beyond the noise: a cold start."""
    from tests.test_auto import pyins_still_then_sway

    block, _rph = pyins_still_then_sway(12.0, 0.0)  # lat 50, heading 120, sway from the start
    site = Site.from_deg(50.0, 7.0, 0.0)
    saved = SavedSolution.from_attitude(
        np.eye(3), 1e-3, 1e-4, None, None, site, 0.0, None, IDENT
    )  # any saved state: the sway must refuse it before the heading matters
    hot = HotStart(saved, site, PROF, RATE, age_s=60.0, max_age_s=1e5, identity=IDENT)
    v = verdicts(hot, block)
    assert HotStartVerdict.AGREES not in v and hot.done


def test_undecidable_sensor_waits_then_refuses():
    """The KVH 1750's noise (ARW 0.012 deg/sqrt(h)) with a FOG-class profile claim of 0.2 deg/sqrt(h)
    (a worse sensor): the heading bound cannot exclude a 10 deg turn within MAX_CHECK_S."""
    worse = PROF.model_copy(update={"gyro_arw_dpsh": 0.2})
    rng = np.random.default_rng(11)
    saved, _ = saved_from_first_run(rng, pose(0), duration_s=20.0)
    hot = HotStart(saved, SITE, worse, RATE, age_s=60.0, max_age_s=1e5, identity=IDENT)
    v = verdicts(hot, restart_block(rng, pose(0), duration_s=MAX_CHECK_S + 1.0))
    assert v[0] is HotStartVerdict.PENDING and v[-1] is HotStartVerdict.REFUSED
    assert HotStartVerdict.AGREES not in v and "cannot exclude" in hot.reason


def test_payload_round_trip_and_refusals():
    rng = np.random.default_rng(12)
    saved, _ = saved_from_first_run(rng, pose(1), duration_s=20.0)
    again = SavedSolution.from_payload(saved.to_payload())
    assert again == saved
    bad = saved.to_payload()
    bad["attitude_q_nb"] = [1.0, 1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="unit quaternion"):
        SavedSolution.from_payload(bad)
    bad = saved.to_payload()
    bad["heading_sigma_rad"] = "0.1"
    with pytest.raises(ValueError, match="heading_sigma_rad"):
        SavedSolution.from_payload(bad)


# ---------------------------------------------------------------- the pipeline
def _pipeline(duration_s=20.0):
    return Pipeline(
        EngineOptions(
            rate_hz=RATE,
            site=SITE,
            profile=PROF,
            max_rate_dps=0.1,
            max_vibration_mg=1.0,
            duration_s=duration_s,
            method="auto",
        )
    )


def _published(pipe, block, step_s=0.1):
    """(t_s, state, heading_rad, sigma_rad, verdict) after every ``step_s`` of ``block``."""
    rule = IntegrityRule(math.radians(0.5))
    out = []
    n = int(round(step_s * RATE))
    for k in range(0, len(block), n):
        pipe.process(block.select(slice(k, k + n)))
        s = pipe.snapshot
        v = rule.judge(s.state, s.heading_rad, s.sigma_rad, state_reason=pipe.state_reason)
        out.append((pipe.last_t_s, s.state, s.heading_rad, s.sigma_rad, v.verdict))
    return out


def test_pipeline_restores_within_two_seconds_estimated_then_the_alignment_confirms_it():
    rng = np.random.default_rng(21)
    rph = pose(2)
    saved, _ = saved_from_first_run(rng, rph, duration_s=30.0)
    pipe = _pipeline()
    pipe.arm_hot_start(
        lambda t0: HotStart(saved, SITE, PROF, RATE, age_s=1800.0, max_age_s=1e5, identity=IDENT)
    )
    block = restart_block(rng, rph, duration_s=24.0)
    steps = _published(pipe, block)
    t0 = float(block.t_s[0])
    first = next(s for s in steps if s[2] is not None)
    assert first[0] - t0 <= 2.0 and first[1] is DaemonState.RESTORED and first[4] is Verdict.ESTIMATED
    assert first[3] > saved.heading_sigma_rad  # grown for the outage
    assert abs((first[2] - math.radians(rph[2]) + math.pi) % (2 * math.pi) - math.pi) < 3 * first[3]
    assert pipe.start_info.kind == "restored" and pipe.start_info.first_heading_t_s <= 2.0
    assert pipe.progress < 100.0 or pipe.state is not DaemonState.RESTORED
    end = steps[-1]
    assert end[1] is DaemonState.ALIGNED and end[4] is Verdict.VALID
    assert pipe.start_info.hot_start["outcome"] == "confirmed"


def test_pipeline_replaces_a_restored_heading_the_alignment_disagrees_with(caplog):
    """The saved heading is 1 deg off with a saved sigma of 0.05 deg: within the first
    second's bound (restored), not within the bound as the data grows: dropped, a WARNING."""
    rng = np.random.default_rng(22)
    rph = pose(3)
    saved, _ = saved_from_first_run(rng, rph, duration_s=30.0)
    r, p, y = saved.euler_rad
    from gyroservice.attitude import dcm_bn_from_euler

    off = SavedSolution.from_attitude(
        dcm_bn_from_euler(r, p, y + math.radians(1.0)).T,
        math.radians(0.05),
        1e-4,
        None,
        None,
        SITE,
        0.0,
        None,
        IDENT,
    )
    pipe = _pipeline()
    pipe.arm_hot_start(HotStart(off, SITE, PROF, RATE, age_s=60.0, max_age_s=1e5, identity=IDENT))
    with caplog.at_level("WARNING", logger="gyroservice.daemon"):
        steps = _published(pipe, restart_block(rng, rph, duration_s=24.0))
    assert pipe.start_info.kind == "restored"
    assert any("restored heading dropped" in r.getMessage() for r in caplog.records)
    assert pipe.start_info.hot_start["outcome"] in ("dropped", "replaced")
    assert steps[-1][1] is DaemonState.ALIGNED
    # never published as valid with the stale heading
    for _t, state, h, _s, verdict in steps:
        if verdict is Verdict.VALID:
            assert state is DaemonState.ALIGNED and abs(h - y - math.radians(1.0)) > 1e-4


def test_pipeline_without_a_state_starts_cold():
    rng = np.random.default_rng(23)
    pipe = _pipeline()
    steps = _published(pipe, restart_block(rng, pose(0), duration_s=22.0))
    assert all(s[1] is not DaemonState.RESTORED for s in steps)
    assert pipe.start_info.kind == "cold" and pipe.start_info.first_heading_t_s >= 19.0
