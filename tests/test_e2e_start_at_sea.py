"""The start under way end to end: the daemon (in-process, tests/helpers/harness.py) starts on
a ship already at 5 m/s at its first sample (PyPI ``python-ins`` truth, a 90 deg turn 20 s
in), KVH 1750 frames at 1 kHz on a pty, GNSS at 1 Hz with the start-at-sea noise either as
NMEA 2000 (129026 SOG/COG and 129025 position rapid update on the same python-can virtual bus
as the daemon's output) or as NMEA 0183 (RMC and GGA on a second pty, ``[aiding.nmea0183]``).

The daemon aligns under way (state ALIGNING_UNDER_WAY, every 127250 "not available" until the
hand-over), its first heading comes within 60 s of data and within 2 deg of the truth, every
127250 after it (decoded by canboat's ``nmea2000``) is within 3 sigma (the status's) of the
truth, and the status names the start "under way" and its hand-over
(tests/helpers/sea_e2e.py); by the end of the turn its sigma is below the limit: NAVIGATING.
With ``[state] directory`` set it writes no state, not even at stop: a solution under way is
not one a hot start could use (docs/guide/start.md, "Restored")."""

from __future__ import annotations

import pytest

pytest.importorskip("nmea2000.decoder")

from tests.helpers.harness import PtyLink
from tests.helpers.sea_e2e import (
    FILTER_CONFIG,
    RATE_HZ,
    check_sea_start,
    n2k_aid,
    nmea0183_aid,
    run_at_sea,
    sea_truth,
)
from tests.test_e2e_nav_pty import nav_rig

START_S = 80.0  # the daemon's first sample: at 5 m/s since 60 s
DATA_S = 85.0  # the hand-over at ~52 s, the turn done at 80 s
TURN = ((90.0, START_S + 20.0),)


@pytest.mark.parametrize("aiding", ["nmea2000", "nmea0183"])
def test_a_start_under_way_through_the_daemon(short_dir, aiding):
    tr = sea_truth(START_S + DATA_S + 1.0, TURN)
    k0 = int(round(START_S * RATE_HZ))
    gnss = PtyLink(str(short_dir / "ttyGNSS")) if aiding == "nmea0183" else None
    state_dir = short_dir / "state"
    state_dir.mkdir()
    extra = FILTER_CONFIG + f'[state]\ndirectory = "{state_dir}"\n'
    if gnss is not None:
        extra += f'[aiding.nmea0183]\nenabled = true\nurl = "{gnss.path}"\nbaudrate = 38400\n'
    try:
        with nav_rig(short_dir, truth=tr, start=k0, extra=extra, align_s=120.0, seed=8) as rig:
            _tr, data, link, listener, daemon = rig
            aid = nmea0183_aid(gnss) if gnss is not None else n2k_aid(listener.bus)
            run = run_at_sea(tr, k0, data, link, listener, daemon, aid, DATA_S, seed=8)
    finally:
        if gnss is not None:
            gnss.close()
    got = check_sea_start(run)
    print("e2e start at sea", aiding, got)
    received = run.final["aiding"]["pipeline_received"]
    kinds = {"nmea2000": {"n2k:129026", "n2k:129025"}, "nmea0183": {"0183:RMC", "0183:GGA"}}[aiding]
    assert set(received) == kinds, received
    assert min(received.values()) >= DATA_S - 1
    assert run.final["navigation"]["measurements"]["speed_course"]["used"] > 0
    assert run.final["state"] == "NAVIGATING", run.final["state_reason"]  # its sigma below the limit by now
    # a solution found under way is not kept for a hot start (only one in place is), nor at stop
    assert run.final["state_file"]["enabled"] and run.final["state_file"]["writes"] == 0
    assert not (state_dir / "state.json").exists()
