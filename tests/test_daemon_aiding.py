"""The daemon's aiding inputs end to end: NMEA 2000 aiding frames on the daemon's (virtual)
CAN channel and NMEA 0183 sentences on a pty reach ``Pipeline.aid`` stamped on the IMU
data clock, the status counts them (received / rejected by reason), the recorder logs
them beside the raw IMU bytes, and ``replay`` of that recording hands the same records
with the same ``t_s`` to ``Pipeline.aid``."""

from __future__ import annotations

import tempfile
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from gyroservice.config import load_config
from gyroservice.daemon.commands import replay
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.aiding import CANBOAT_GNSS_FRAMES, frame
from tests.helpers.daemon_proc import wait_status
from tests.helpers.harness import DaemonThread, PortAdapter, PtyLink, write_config

RATE = 100.0


def _spy(pipe, out: list) -> None:
    """Record what reaches pipe.aid with the pipeline's data time at that moment."""
    orig = pipe.aid

    def aid(record):
        out.append((record, pipe.last_t_s))
        orig(record)

    pipe.aid = aid


@pytest.fixture
def run_dir():
    d = Path(tempfile.mkdtemp(prefix="gsaid-", dir="/tmp"))
    yield d


def test_aiding_live_status_record_and_replay(run_dir):
    d = run_dir
    imu = PtyLink(str(d / "imu"))
    gnss = PtyLink(str(d / "gnss"))
    channel = f"aid-{uuid.uuid4().hex[:6]}"
    rec_dir = d / "rec"
    extra = f"""
[aiding]
lost_after_s = 600
[aiding.nmea2000]
enabled = true
[aiding.nmea0183]
enabled = true
url = "{gnss.path}"
baudrate = 4800

[recorder]
enabled = true
directory = "{rec_dir}"
"""
    cfg_path = write_config(
        d,
        driver="fog100",
        url=imu.path,
        rate_hz=RATE,
        channel=channel,
        duration_s=30.0,
        extra=extra,
        level="WARNING",
    )
    cfg = load_config(cfg_path)
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
    blocks = simulate_static(pose, ImuErrors.from_profile(cfg.sensor_profile, None), RATE, 60, block_s=0.1)
    stop = threading.Event()
    daemon = DaemonThread(cfg, status_socket=str(d / "status.sock"))
    live: list = []
    _spy(daemon.service.pipeline, live)
    sender = threading.Thread(
        target=lambda: emit(blocks, "fog100", RATE, port=PortAdapter(imu), speed=4.0, stop=stop), daemon=True
    )
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        # before any IMU sample: no data clock, counted and dropped
        wait_status(
            d / "status.sock",
            lambda s: s["aiding"]["nmea2000"]["connected"] and s["aiding"]["nmea0183"]["connected"],
        )
        bus.send(frame(0x09F80203, "FFFCE151F600FFFF"))
        wait_status(d / "status.sock", lambda s: s["aiding"]["nmea2000"]["rejected"].get("no_imu_time") == 1)
        sender.start()
        wait_status(d / "status.sock", lambda s: s["samples"] > 100)
        for _k in range(5):
            bus.send(frame(0x09F80203, "FFFCE151F600FFFF"))  # 129026, true COG
            bus.send(frame(0x09F11223, "012B54FF7FFF7FFC"))  # 127250: not for us (filtered)
            gnss.write(sentence("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W").encode())
            time.sleep(0.15)
        bus.send(frame(0x09F80203, "FFFDE151F600FFFF"))  # magnetic COG: refused
        for f in CANBOAT_GNSS_FRAMES:  # 129029 fast packet
            bus.send(frame(0x0DF80523, f))
        gnss.write(
            b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6B\r\n"
        )  # bad checksum
        gnss.write(sentence("GPVTG,,T,034.4,M,005.5,N,010.2,K,A").encode())  # magnetic only
        st = wait_status(
            d / "status.sock",
            lambda s: (
                s["aiding"]["nmea0183"]["rejected"].get("VTG:cog_magnetic")
                and s["aiding"]["nmea2000"]["received"].get("n2k:129029") == 1
            ),
        )
        time.sleep(0.3)  # a few IMU reads after the last aid
    finally:
        stop.set()
        bus.shutdown()
        code = daemon.stop()
        sender.join(2.0)
        imu.close()
        gnss.close()
    assert code == 0
    a = st["aiding"]
    assert a["enabled"] and not a["lost"]
    assert a["nmea2000"]["received"] == {"n2k:129026": 5, "n2k:129029": 1}
    assert a["nmea2000"]["rejected"] == {"129026:cog_magnetic": 1, "no_imu_time": 1}
    assert a["nmea0183"]["received"] == {"0183:RMC": 10}
    assert a["nmea0183"]["rejected"] == {"bad_checksum": 1, "VTG:cog_magnetic": 1}
    assert a["pipeline_received"] == {"0183:RMC": 10, "n2k:129026": 5, "n2k:129029": 1}
    # every record is stamped with the data time of the latest sample at its arrival
    assert len(live) == 16 and all(r.t_s == t for r, t in live)
    assert [r.t_s for r, _ in live] == sorted(r.t_s for r, _ in live) and live[0][0].t_s > 0

    raw = sorted(rec_dir.glob("raw-*.bin"))
    aid_logs = sorted(rec_dir.glob("aiding-*.log"))
    assert len(raw) == 1 and len(aid_logs) == 1
    lines = aid_logs[0].read_text().splitlines()
    assert (
        len(lines) == 5 + 5 + 1 + 7 + 2
    )  # every frame / sentence that arrived with a data clock (not 127250)
    assert all(" 0183 $" in x or f" {channel} " in x for x in lines)

    # replay: the same records, the same t_s, each at the sample it arrived at
    replayed: list = []
    from gyroservice.engine import pipeline as pipeline_mod

    orig_init = pipeline_mod.Pipeline.__init__

    def init(self, *args, **kwargs):
        orig_init(self, *args, **kwargs)
        _spy(self, replayed)

    pipeline_mod.Pipeline.__init__ = init
    try:
        skipped: dict = {}
        pipe, _ = replay(cfg, str(raw[0]), publish=False, aiding=str(aid_logs[0]), aiding_skipped=skipped)
    finally:
        pipeline_mod.Pipeline.__init__ = orig_init
    assert skipped == {"malformed": 0, "too_long": 0}
    assert [r for r, _ in replayed] == [r for r, _ in live]
    assert [t for _, t in replayed] == [t for _, t in live]
    st = pipe.replayed_aiding.status()
    assert st["nmea2000"]["rejected"] == {"129026:cog_magnetic": 1}
    assert st["nmea0183"]["rejected"] == {"bad_checksum": 1, "VTG:cog_magnetic": 1}

    # the CLI: gyroservice replay RAW --aiding AIDLOG reports the aiding counters
    import contextlib
    import io
    import json

    from gyroservice.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        main(["replay", str(raw[0]), "--config", str(cfg_path), "--no-publish", "--aiding", str(aid_logs[0])])
    result = json.loads(out.getvalue())
    assert result["aiding"]["pipeline_received"] == {"0183:RMC": 10, "n2k:129026": 5, "n2k:129029": 1}
    assert result["aiding"]["nmea2000"]["received"] == {"n2k:129026": 5, "n2k:129029": 1}
    assert result["aiding_log_lines_skipped"] == {"malformed": 0, "too_long": 0}
