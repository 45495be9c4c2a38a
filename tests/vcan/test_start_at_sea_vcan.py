"""A restart at sea on the kernel's CAN stack: the daemon's output, the aiding frames (129026,
129025) and the listener on vcan0 (socketcan). A daemon with ``[state] directory`` set aligns
at the quay (its state is written there: a good solution in place), leaves and navigates
under way, and is stopped at sea; a second daemon on the same ship 35 s later (it has turned
by -60 deg meanwhile) must not restore that state (the base moves): it starts under way, its
first heading within 60 s of data and every 127250 within 3 sigma of the truth
(tests/helpers/sea_e2e.py ``restart_at_sea``)."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("nmea2000.decoder")

from tests.helpers.sea_e2e import restart_at_sea

pytestmark = pytest.mark.vcan

#: why a saved state is refused when the unit has moved (gyroservice/engine/hot_start.py)
MOVED = ("rotating", "the base is moving", "tilted since the save", "the specific force")


def test_a_restart_at_sea_starts_under_way_not_restored(vcan0, tmp_path):
    # tmp_path: the guest's own tmpfs in the VM (the pty's symlink, tests/vcan/test_nav_vcan.py)
    r = restart_at_sea(tmp_path, interface="socketcan", channel=vcan0)
    first, saved, run = r["first"], r["saved"], r["run"]
    # the first daemon kept the quay's solution (aligned at 30 s, the ship leaves at 40 s)
    assert first["start"] == "cold" and first["state_file"]["writes"] >= 1, first["state_file"]
    assert saved.data_t_s <= 40.0
    assert abs(math.degrees(saved.euler_rad[2]) - 30.0) < 1.0
    # the second one read it and refused it for the motion, then aligned under way
    hot = run.final["hot_start"]
    assert hot is not None and hot["outcome"] == "not restored", hot
    assert hot["reason"].startswith(MOVED), hot["reason"]
    states = {st["state"] for *_, st, _h in run.seconds}
    assert "RESTORED" not in states, states
    assert run.final["start"] == "under way"
    print("restart at sea:", r["got"], hot["reason"])
