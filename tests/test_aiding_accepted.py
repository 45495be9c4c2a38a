"""Aiding in the running service, counted by what the filter did with it: "aiding lost"
means no *accepted* record for ``[aiding] lost_after_s`` of data (records the gate rejects
keep it lost, THS leaves mode A); the status counts received / used / rejected /
dropped_rate per record source; true records at a high rate (129026 at 250 Hz, SOG 0 on a
still base) are decimated by the rate limit and then used, not rejected."""

from __future__ import annotations

import pytest

from gyroservice.aiding.inputs import AidingFeed
from gyroservice.config import load_config
from gyroservice.daemon.service import GyroService
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from tests.helpers.aiding import aiding_config_path
from tests.test_e2e_nav_pty import cog_sog_frame

RATE_HZ = 200.0
ALIGN_END_S = 8.0
POSE = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)


def _service(tmp_path, extra: str = "") -> GyroService:
    cfg = load_config(
        aiding_config_path(
            tmp_path,
            "accepted",
            "[aiding]\nlost_after_s = 10.0\n[aiding.nmea2000]\nenabled = true\n" + extra,
            rate_hz=RATE_HZ,
            n2k_enabled=False,
        )
    )
    svc = GyroService(cfg, status_socket=False, install_signals=False)
    svc.build_outputs()
    return svc


def _run(
    svc: GyroService, seconds: float, aid_hz: float, sog_mps: float, block_s: float, wrong_from_s: float = 0.0
) -> None:
    """``seconds`` of still data; after each block of ``block_s`` the 129026 frames of
    ``aid_hz`` (SOG ``sog_mps`` from data time ``wrong_from_s`` on, 0 before it; COG 0) that
    fall in it, through the daemon's feed."""
    feed = AidingFeed(lambda: svc.pipeline)
    src = svc.aiding.sources["nmea2000"]
    per_block = aid_hz * block_s
    owed, k = 0.0, 0
    blocks = simulate_static(
        POSE, ImuErrors.from_profile(svc.cfg.sensor_profile, None), RATE_HZ, seconds, block_s=block_s
    )
    for b in blocks:
        svc.pipeline.process(b)
        owed += per_block
        sog = sog_mps if float(b.t_s[-1]) >= wrong_from_s else 0.0
        while owed >= 1.0:
            feed.frame(src, cog_sog_frame(0.0, sog, k), "can0")
            owed -= 1.0
            k += 1
        svc.deliver()


@pytest.mark.parametrize("sog_mps, lost", [(20.0, True), (0.0, False)])
def test_only_rejected_records_are_aiding_lost(tmp_path, sog_mps, lost):
    """A still base aligned with the true SOG 0, then 30 s of a SOG of 20 m/s (a GNSS gone
    wrong): every record reaches the filter and its gate rejects it (no SOG re-acquisition by
    default); 10 s on the aiding is lost, the state DEGRADED and THS leaves A. The same run
    with the true SOG 0 throughout stays aided (the control: both outcomes are reachable).
    (A SOG of 20 m/s from the start is a start under way: an IMU cannot tell a constant
    velocity from rest, tests/test_under_way_start.py.)"""
    svc = _service(tmp_path)
    _run(svc, ALIGN_END_S + 30.0, 10.0, sog_mps, 0.1, wrong_from_s=ALIGN_END_S)
    st = svc.status_dict()
    assert svc.pipeline.nav is not None
    counts = svc.pipeline.nav.counters()["speed_course"]
    assert counts["received"] > 250
    assert st["aiding"]["lost"] is lost
    assert (st["aiding"]["age_s"] > 10.0) is lost
    assert (st["ths_mode"] != "A") is lost
    assert (st["state"] == "DEGRADED") is lost
    rec = st["aiding"]["records"]["n2k:129026"]
    assert rec["received"] >= counts["received"]  # also those before the alignment
    # (the navigator's counters per kind are those of its last window's snapshot: a record
    # applied since is in the per-source counts already)
    if lost:
        # used: only true ones from before the GNSS went wrong; every wrong one (300) rejected
        assert rec["used"] <= 10.0 * ALIGN_END_S and rec["rejected"] >= counts["rejected"] >= 295
        assert st["ths_mode_reason"] == "aiding lost"
    else:
        assert rec["used"] >= counts["used"] > 250 and rec["rejected"] == 0


def test_true_high_rate_records_are_decimated_and_used(tmp_path):
    """129026 at 250 Hz, SOG 0 and COG 0 (the truth) on a still base, for 25 s past the
    alignment: the rate limit takes 10 Hz of them (the rest counted as dropped_rate) and
    at least 99 % of the ones the navigator gets are used. Without the limit a 1 s window's
    250 records overflow the navigator's queue of 64 and three quarters are rejected."""
    svc = _service(tmp_path)
    _run(svc, ALIGN_END_S + 25.0, 250.0, 0.0, 0.02)
    counts = svc.pipeline.nav.counters()["speed_course"]
    assert counts["received"] >= 200  # ~10 Hz of 25 s
    assert counts["used"] >= 0.99 * counts["received"], counts
    rec = svc.status_dict()["aiding"]["records"]["n2k:129026"]
    assert rec["dropped_rate"] > 20 * rec["received"]
    assert rec["used"] >= counts["used"]
