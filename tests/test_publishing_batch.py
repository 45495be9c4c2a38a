"""The replay's publishing shortcuts give the bytes of the plain path: candump lines written
in one batch per poll as one by one, a publisher without a bus as one on a bus, and
``process_stepped`` handing over only the steps asked for, each as it would have been."""

from __future__ import annotations

import math

import pytest

from gyroservice.config import load_config
from gyroservice.earth import Site
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.file_rotation import SizeBudget
from gyroservice.integrity import IntegrityRule
from gyroservice.output.candump import CandumpWriter
from gyroservice.output.publisher import Nmea2000Publisher
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire.nmea2000 import IsoName
from tests.helpers.harness import write_config

#: (id, payload, time): repeated and new times (one rounding up into the next second), ids
#: repeated, standard-range and over the writer's cache of 256 ids, empty and full payloads
FRAMES = [
    (0x09F11223, bytes(range(8)), 1.7e9),
    (0x09F11323, b"\xff" * 8, 1.7e9),
    (0x09F11223, b"", 1.7e9 + 0.1),
    (0x1ABC, b"\xab\x01", 12.9999996),
    (0x3FFFFFFF, b"\x00", 12.9999996),  # id beyond 29 bits: masked as format_data_line does
] + [(0x18EA0000 | i, bytes([i % 256]) * (i % 9), 1.7e9 + i * 0.05) for i in range(300)]


def _one_by_one(path, channel="can0", budget=None):
    with CandumpWriter(path, channel, budget=budget, autoflush=False) as w:
        lines = [w.write_data(i, d, t) for i, d, t in FRAMES]
    return lines


@pytest.mark.parametrize("channel", ["can0", "vcan1"])
def test_a_batch_of_lines_is_the_lines_one_by_one(tmp_path, channel):
    lines = _one_by_one(tmp_path / "single.log", channel)
    with CandumpWriter(tmp_path / "batch.log", channel, autoflush=False) as w:
        assert w.write_data_frames(FRAMES[:3]) == 3
        assert w.write_data_frames([]) == 0
        assert w.write_data_frames(iter(FRAMES[3:])) == len(FRAMES) - 3
        assert w.lines_written == len(FRAMES)
    single, batch = (tmp_path / "single.log").read_bytes(), (tmp_path / "batch.log").read_bytes()
    assert batch == single
    assert single.decode("ascii") == "".join(lines)
    assert lines[3] == f"(0000000013.000000) {channel} 00001ABC#AB01\n"


def test_a_batch_rotates_where_single_lines_would(tmp_path):
    budget = SizeBudget(max_file_bytes=2000, max_files=4)
    _one_by_one(tmp_path / "single.log", budget=budget)
    (tmp_path / "b").mkdir()
    with CandumpWriter(tmp_path / "b" / "single.log", "can0", budget=budget, autoflush=False) as w:
        for k in range(0, len(FRAMES), 7):
            w.write_data_frames(FRAMES[k : k + 7])
    names = sorted(p.name for p in tmp_path.glob("single.log*"))
    assert len(names) > 1  # it did rotate
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == names
    for name in names:
        assert (tmp_path / "b" / name).read_bytes() == (tmp_path / name).read_bytes()


def _publish(tmp_path, interface):
    """Two minutes of 20 Hz steps, the solution appearing after 30 s; its log."""
    clock = [0.0]
    name = f"{interface}.log"
    pub = Nmea2000Publisher(
        "vpub0",
        interface,
        name=IsoName(unique_number=7),
        log=tmp_path / name,
        wall_clock=lambda: clock[0],
    )
    rule = IntegrityRule(math.radians(1.0), None)
    for k in range(2400):
        clock[0] = now = 1.7e9 + k * 0.05
        if k < 600:
            snap = Snapshot(DaemonState.ALIGNING, progress_pct=k / 6.0)
        else:
            h = 0.3 + 1e-4 * k
            snap = Snapshot(DaemonState.ALIGNED, h, 1e-5 * math.sin(k), 0.01, -0.02, h, 100.0, 2e-3)
        pub.update(snap.published(), rule.judge(snap.state, snap.heading_rad, snap.sigma_rad))
        pub.poll(now)
    pub.close()
    return pub.frames_sent, (tmp_path / name).read_bytes()


def test_a_publisher_without_a_bus_logs_what_one_on_a_bus_sends(tmp_path):
    sent_file, log_file = _publish(tmp_path, None)
    sent_bus, log_bus = _publish(tmp_path, "virtual")
    assert sent_file == sent_bus > 2400
    assert log_file == log_bus


def test_process_stepped_hands_over_only_the_wanted_steps_each_as_without(tmp_path):
    cfg = load_config(
        write_config(
            tmp_path, driver="kvh1750", url="/dev/null", rate_hz=200.0, channel="can0", duration_s=20.0
        )
    )
    site = Site.from_deg(45.0, 7.0, 100.0)
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    block = ImuBlock.concat(list(simulate_static(Pose(site, 0.01, -0.02, 0.5), err, 200.0, 50.0, seed=3)))
    every: list[tuple[float, Snapshot]] = []
    some: list[tuple[float, Snapshot]] = []
    pipes = [Pipeline(EngineOptions.from_config(cfg)) for _ in range(2)]
    for k in range(0, len(block), 3001):  # blocks not on the step grid
        piece = block.select(slice(k, k + 3001))
        pipes[0].process_stepped(piece, 10, lambda t, s: every.append((t, s)))
        pipes[1].process_stepped(
            piece, 10, lambda t, s: some.append((t, s)), wanted=lambda t: round(t * 200.0) % 3 == 0
        )
    assert len(every) == 1000 + 3  # 50 s in 50 ms steps, and three blocks ending between steps
    assert some == [(t, s) for t, s in every if round(t * 200.0) % 3 == 0]
    assert any(s.heading_rad is not None and s.rate_rad_s is not None for _, s in some)
    assert pipes[1].snapshot == pipes[0].snapshot  # the last step's rate of turn too
    assert pipes[1].snapshot.rate_rad_s is not None
