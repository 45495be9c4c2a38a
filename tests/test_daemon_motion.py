"""Motion during alignment restarts it; no heading before a full stationary window
after the motion. Runs the daemon pipeline through ``replay`` (data-clock driven
publisher, NMEA 2000 to a candump file) and decodes 127250 with ``nmea2000``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

from gyroservice.config import load_config
from gyroservice.daemon.commands import replay
from gyroservice.drivers import make_driver
from gyroservice.earth import Site
from gyroservice.output.candump import CandumpReader
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.wire.candump import format_line
from tests.helpers.harness import angle_diff_deg, write_config

RATE = 200.0
DURATION = 20.0
T_MOTION = 10.5  # s: start of a 3 deg/s turn about the down axis ...
TURN_S = 2.0  # ... lasting 2 s: 6 deg
TURN_DPS = 3.0
T_END = 40.0
YAW0 = 30.0


def _capture(path: Path, cfg, with_motion: bool) -> None:
    site = Site.from_deg(45.0, 7.0, 100.0)
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    enc = make_driver("kvh1750", RATE, {})
    n_total = int(T_END * RATE)
    t = np.arange(n_total) / RATE
    i0, i1 = int(T_MOTION * RATE), int((T_MOTION + TURN_S) * RATE)
    yaw_after = YAW0 + (TURN_DPS * TURN_S if with_motion else 0.0)
    a = ImuBlock.concat(list(simulate_static(Pose(site, 0, 0, math.radians(YAW0)), err, RATE, T_END, seed=1)))
    b = ImuBlock.concat(
        list(simulate_static(Pose(site, 0, 0, math.radians(yaw_after)), err, RATE, T_END, seed=2))
    )
    g = np.where((t < T_MOTION)[:, None], a.gyro_rad_s, b.gyro_rad_s)
    f = np.where((t < T_MOTION)[:, None], a.accel_mps2, b.accel_mps2)
    if with_motion:
        g[i0:i1, 2] += math.radians(TURN_DPS)  # level unit: body z = down, gravity unchanged
    path.write_bytes(enc.encode(ImuBlock.from_arrays(t, g, f)))


def _headings(log: Path):
    dec = nmea2000_decoder.NMEA2000Decoder()
    out = []
    for msg in CandumpReader(log):
        if (msg.arbitration_id >> 8) & 0x3FFFF != 127250:
            continue
        fields = {x.id: x.value for x in dec.decode(format_line(msg, "can0")).fields}
        out.append((msg.timestamp, fields["heading"]))
    return out


@pytest.fixture
def setup(low_noise_dir):
    d = low_noise_dir
    cfg = load_config(
        write_config(
            d,
            driver="kvh1750",
            url=str(d / "cap.bin"),
            transport="file",
            rate_hz=RATE,
            channel="unused",
            duration_s=DURATION,
            sensor="lownoise.toml",
            level="WARNING",
        )
    )
    return d, cfg


def test_motion_restarts_alignment(setup):
    d, cfg = setup
    _capture(d / "cap.bin", cfg, with_motion=True)
    pipe, _pub = replay(cfg, str(d / "cap.bin"), out=str(d / "n2k.log"))
    assert pipe.motion_events >= 1
    assert pipe.last_motion_reason.startswith("rotation")
    assert pipe.state == "ALIGNED"
    hs = _headings(d / "n2k.log")
    assert hs, "no 127250 sent"
    valid = [(t, h) for t, h in hs if h is not None]
    assert valid, "never aligned"
    t_first = valid[0][0]
    # not before a full stationary window after the motion ended ...
    assert t_first >= T_MOTION + TURN_S + DURATION
    # ... but as soon as the monitor's next full window allows (1 s windows)
    assert t_first <= T_MOTION + TURN_S + DURATION + 1.0 + 0.25
    assert sum(1 for t, h in hs if h is None and t < t_first) > 100  # n/a (0xFFFF) was sent before
    assert all(h is not None for t, h in hs if t >= t_first)
    # the heading is the one after the turn: nothing of the first position leaked in
    sigma = pipe.solution.heading_sigma_deg
    expect = YAW0 + TURN_DPS * TURN_S
    assert angle_diff_deg(math.degrees(valid[-1][1]), expect) == pytest.approx(0, abs=3 * sigma + 0.006)
    assert angle_diff_deg(pipe.solution.heading_deg, expect) == pytest.approx(0, abs=3 * sigma)


def test_without_motion_heading_after_one_window(setup):
    d, cfg = setup
    _capture(d / "cap.bin", cfg, with_motion=False)
    pipe, _pub = replay(cfg, str(d / "cap.bin"), out=str(d / "n2k.log"))
    assert pipe.motion_events == 0
    valid = [(t, h) for t, h in _headings(d / "n2k.log") if h is not None]
    assert valid and DURATION <= valid[0][0] <= DURATION + 0.25
    assert angle_diff_deg(math.degrees(valid[-1][1]), YAW0) == pytest.approx(
        0, abs=3 * pipe.solution.heading_sigma_deg + 0.006
    )


def test_status_counts_the_blocks_a_glitch_was_dropped_from(setup):
    """A CRC-valid one-sample glitch (1 deg/s) is dropped by the robust means, not averaged
    in: the status says how many blocks went (and the gate's noise floor it used)."""
    import asyncio

    from gyroservice.daemon.service import GyroService

    d, cfg = setup
    _capture(d / "cap.bin", cfg, with_motion=False)
    enc = make_driver("kvh1750", RATE, {})
    clean = enc.feed((d / "cap.bin").read_bytes())
    g = clean.gyro_rad_s.copy()
    g[int(5.0 * RATE), 0] += math.radians(1.0)
    (d / "cap.bin").write_bytes(
        make_driver("kvh1750", RATE, {}).encode(ImuBlock.from_arrays(clean.t_s, g, clean.accel_mps2))
    )
    service = GyroService(cfg, stop_on_eof=True)
    assert asyncio.run(service.run()) == 0
    st = service.status_dict()
    assert st["state"] == "ALIGNED" and st["motion_events"] == 0
    assert st["rejected_blocks"] >= 1 and 0 < st["rejected_s"] <= 0.5
    assert st["noise_floor"]["source"] == "profile" and st["vibration_windows"] == 0
