"""CAN input transport: simulator -> emit(can-imu, python-can virtual) -> daemon."""

from __future__ import annotations

import math
import tempfile
import threading
import time
import uuid
from pathlib import Path

from gyroservice.config import load_config
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from tests.helpers.harness import DaemonThread, write_config

RATE = 100.0


def _virtual_can_config(prefix: str, duration_s: float):
    """(config, channel): the can-imu driver reading a python-can virtual bus of its own."""
    d = Path(tempfile.mkdtemp(prefix=f"gs{prefix}-", dir="/tmp"))
    chan = f"{prefix}-{uuid.uuid4().hex[:6]}"
    cfg_path = write_config(
        d,
        driver="can-imu",
        transport="can",
        url="",
        rate_hz=RATE,
        channel=f"n2k-{chan}",
        duration_s=duration_s,
        sensor="fog100",
        level="WARNING",
    )
    # [input.can] must sit inside [input]: insert it after the [input] table's keys
    src = (
        cfg_path.read_text()
        .replace('url = ""\n', "")
        .replace(
            "[alignment]",
            f'[input.can]\ninterface = "virtual"\nchannel = "{chan}"\nbitrate = 500000\n\n[alignment]',
        )
    )
    cfg_path.write_text(src)
    return load_config(cfg_path), chan


def test_can_imu_over_virtual_bus():
    cfg, chan = _virtual_can_config("imu", 20.0)
    daemon = DaemonThread(cfg, status_socket=False)
    stop = threading.Event()
    yaw = 300.0
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, math.radians(0.7), math.radians(yaw))
    blocks = simulate_static(pose, ImuErrors.from_profile(cfg.sensor_profile, None), RATE, 3600, block_s=0.1)
    try:
        end = time.monotonic() + 10
        while not daemon.service.connected and time.monotonic() < end:
            time.sleep(0.02)
        assert daemon.service.connected
        sender = threading.Thread(
            target=lambda: emit(blocks, "can-imu", RATE, can_spec=f"virtual:{chan}", speed=20.0, stop=stop),
            daemon=True,
        )
        sender.start()
        end = time.monotonic() + 25
        while daemon.service.status_dict()["state"] != "ALIGNED" and time.monotonic() < end:
            time.sleep(0.05)
        st = daemon.service.status_dict()
        assert st["state"] == "ALIGNED", st
        assert st["rejects"] == {}
        assert abs((st["heading_deg"] - yaw + 180) % 360 - 180) < 3 * st["heading_sigma_deg"] + 0.01
    finally:
        stop.set()
        assert daemon.stop() == 0


def test_can_input_reads_only_the_drivers_ids():
    """Other traffic on the IMU's bus (here NMEA 2000 and an 11-bit ID) never reaches the
    driver: the bus is opened with the driver's can_filters (the kernel's filters on SocketCAN,
    python-can's software filter on the virtual interface)."""
    import can

    cfg, chan = _virtual_can_config("imuf", 5.0)
    daemon = DaemonThread(cfg, status_socket=False)
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, math.radians(40.0))
    blocks = simulate_static(pose, ImuErrors(), RATE, 30, block_s=0.1)
    foreign = [
        can.Message(arbitration_id=0x09F11201, data=bytes(8), is_extended_id=True),  # 127250 from src 1
        can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),
    ]
    stop = threading.Event()

    def chatter() -> None:
        with can.Bus(interface="virtual", channel=chan) as bus:
            while not stop.is_set():
                for m in foreign:
                    bus.send(m)
                time.sleep(0.005)

    try:
        end = time.monotonic() + 10
        while not daemon.service.connected and time.monotonic() < end:
            time.sleep(0.02)
        assert daemon.service.connected
        threads = [
            threading.Thread(target=chatter, daemon=True),
            threading.Thread(
                target=lambda: emit(
                    blocks, "can-imu", RATE, can_spec=f"virtual:{chan}", speed=10.0, stop=stop
                ),
                daemon=True,
            ),
        ]
        for t in threads:
            t.start()
        end = time.monotonic() + 20
        while daemon.service.status_dict()["state"] != "ALIGNED" and time.monotonic() < end:
            time.sleep(0.05)
        assert daemon.service.status_dict()["state"] == "ALIGNED"
        stats = daemon.service.pipeline.driver.stats
        assert stats.frames_ok > 0
        assert stats.flags.get("foreign_id", 0) == 0, dict(stats.flags)
    finally:
        stop.set()
        assert daemon.stop() == 0
