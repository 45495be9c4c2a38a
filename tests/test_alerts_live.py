"""The alerts of a running daemon (``gyroservice run`` as a subprocess, tests/helpers/
daemon_cycle.py): the IMU falls silent, ``heading_lost`` and ``sensor_fault`` are raised on
the status socket and as ALR on the NMEA 0183 pty; an ACK written to the aiding NMEA 0183 pty
acknowledges the alarm, and the next ALR says so."""

from __future__ import annotations

import re

from gyroservice.wire.nmea0183 import sentence
from tests.helpers.alert_sentences import read
from tests.helpers.daemon_cycle import DaemonCycle
from tests.helpers.harness import PtyLink

ALR_RE = re.compile(rb"\$HEALR,[^\r]*\r\n")


def _alr(cycle: DaemonCycle) -> list[dict[str, str]]:
    return [read(m.group(0).decode("ascii")) for m in ALR_RE.finditer(bytes(cycle.nmea0183))]


def _alerts(cycle: DaemonCycle) -> dict[str, dict]:
    return {a["name"]: a for a in cycle.status()["alerts"]}


def test_a_silent_imu_raises_heading_lost_and_sensor_fault_and_an_ack_acknowledges(short_dir):
    gnss = PtyLink(str(short_dir / "gnss"))
    cycle = DaemonCycle(
        short_dir,
        extra=f'alerts = "alr"\n\n[aiding.nmea0183]\nenabled = true\nurl = "{gnss.path}"\n',
    )
    try:
        st = cycle.run_to_outputs()
        assert {a["name"]: a["state"] for a in st["alerts"]}["heading_lost"] == "normal"
        assert not any(m["alarm_id"] == "001" for m in _alr(cycle))
        cycle.stop_feed()
        cycle.wait(
            lambda: (
                _alerts(cycle)["heading_lost"]["state"] == "active_unacknowledged"
                and _alerts(cycle)["sensor_fault"]["state"] == "active_unacknowledged"
            ),
            15.0,
            "heading_lost and sensor_fault raised on the status socket",
        )
        assert _alerts(cycle)["sensor_fault"]["reason"] == "input silent"
        cycle.wait(
            lambda: (
                {("001", "A", "V"), ("004", "A", "V")}
                <= {(m["alarm_id"], m["condition"], m["ack"]) for m in _alr(cycle)}
            ),
            5.0,
            "ALR 001 and 004 raised on the NMEA 0183 pty",
        )
        gnss.write(sentence("INACK,001").encode())
        cycle.wait(
            lambda: _alerts(cycle)["heading_lost"]["state"] == "active_acknowledged",
            10.0,
            "the ACK on the aiding port acknowledging heading_lost",
        )
        cycle.wait(
            lambda: ("001", "A", "A") in {(m["alarm_id"], m["condition"], m["ack"]) for m in _alr(cycle)},
            5.0,
            "ALR 001 acknowledged on the NMEA 0183 pty",
        )
        assert _alerts(cycle)["sensor_fault"]["acknowledged"] is False  # only the one named
    finally:
        code = cycle.stop()
        gnss.close()
    assert code == 0
    journal = cycle.stderr_path.read_text(errors="replace")
    assert "alert 001 heading_lost raised" in journal and "alert 004 sensor_fault raised" in journal
    assert "alert 001 heading_lost acknowledged by ACK" in journal
