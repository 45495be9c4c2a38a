"""`gyroservice replay` of a candump log of can-imu frames: the publisher clock follows the
log, so the NMEA 2000 output has a live run's rates (127250 at 10 Hz)."""

import numpy as np
import pytest

from gyroservice.config import load_config
from gyroservice.daemon.commands import replay
from gyroservice.drivers import make_driver
from gyroservice.earth import Site
from gyroservice.output.candump import CandumpWriter
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.wire.candump import parse_line
from tests.helpers.harness import write_config

RATE = 100.0
SECONDS = 30.0


def test_can_log_replay_publishes_heading_at_10_hz(tmp_path):
    log = tmp_path / "imu.log"
    drv = make_driver("can-imu", RATE, {})
    pose = Pose(Site.from_deg(45.0, 7.0, 100.0), 0.01, -0.02, np.radians(123.4))
    with CandumpWriter(log, "can0") as w:
        for block in simulate_static(pose, ImuErrors(), RATE, SECONDS, block_s=1.0):
            for msg in drv.encode_can(block):
                w.write(msg, 1.7e9 + msg.timestamp)
    cfg = load_config(
        write_config(
            tmp_path,
            driver="can-imu",
            url=str(log),
            rate_hz=RATE,
            channel="x",
            duration_s=10.0,
            sensor="fog100",
            transport="can",
            level="WARNING",
            extra='[input.can]\ninterface = "virtual"\nchannel = "imu-unused"\n',
        )
    )
    out = tmp_path / "n2k.log"
    pipe, _pub = replay(cfg, str(log), out=str(out))
    assert pipe.state == "ALIGNED"
    pgn = lambda m: (m.arbitration_id >> 8) & 0x3FFFF  # noqa: E731
    heading = [m for m in map(parse_line, out.read_text().splitlines()) if pgn(m) == 127250]
    t = np.array([m.timestamp for m in heading])
    # one frame per 100 ms of log time, over the whole log
    assert len(heading) == pytest.approx(SECONDS * 10, abs=3)
    assert np.median(np.diff(t)) == pytest.approx(0.1, abs=1e-6)
