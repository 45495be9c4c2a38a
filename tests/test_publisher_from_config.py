"""The NMEA 2000 publisher built from a config, one function for the daemon and replay."""

from __future__ import annotations

from gyroservice.config import load_config
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.publisher import publisher_from_config
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from tests.helpers.harness import write_config


def test_publisher_from_config_carries_the_product_and_writes_the_file(tmp_path):
    cfg = load_config(
        write_config(
            tmp_path,
            driver="fog100",
            url="/dev/null",
            rate_hz=100.0,
            channel="vcan9",
            duration_s=1.0,
            sensor="fog100",
        )
    )
    out = tmp_path / "out.log"
    pub = publisher_from_config(cfg, to_file=out, wall_clock=lambda: 0.0)
    try:
        assert pub.interface is None and pub.channel == "vcan9"
        assert (
            pub._responder.product.model_version
            == f"{cfg.sensor_profile.name} (fog100)"
            == "GEM FOG100 (fog100)"
        )
        pub.update(
            Snapshot(DaemonState.ALIGNED, 1.0, 0.0, 0.0, 0.0, 1.0, 100.0, 1e-3), Integrity(Verdict.VALID)
        )
        for k in range(40):
            pub.poll(k * 0.05)
    finally:
        pub.close()
    lines = out.read_text().splitlines()
    assert lines and all(" vcan9 " in line for line in lines)
