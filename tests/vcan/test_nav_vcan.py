"""Navigation mode end to end on the kernel's CAN stack (R-NAV): the run of
tests/test_e2e_nav_pty.py, shorter (95 s: the alignment, the speed-up and the +90 deg
turn), with the daemon's output, the 129026 aiding frames and the listener on vcan0
(socketcan)."""

from __future__ import annotations

import pytest

pytest.importorskip("nmea2000.decoder")

from tests.test_e2e_nav_pty import nav_rig, run_under_way

pytestmark = pytest.mark.vcan


def test_under_way_on_vcan_with_cog_sog_aiding(vcan0, tmp_path):
    # tmp_path: the guest's own tmpfs in the VM (TMPDIR=/run/tmp); the pty's symlink in the
    # host's /tmp would be followed by 9p to a special file it refuses to open
    with nav_rig(tmp_path, interface="socketcan", channel=vcan0, t_end_s=95.0) as rig:
        run_under_way(*rig, t_end_s=95.0)
