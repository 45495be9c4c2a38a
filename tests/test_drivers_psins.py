"""PSINS ``.imu`` stream driver: the same samples as the file reader however the bytes are
cut, each bad row counted and dropped (its time slot kept), a bad header refused, never
raising; and the daemon's replay of a PSINS file of independent truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.io_psins import read_psins_blocks
from gyroservice.samples import ImuBlock
from gyroservice_drivers.psins_driver import PsinsDriver
from tests.helpers.psins_files import still_counts, write_psins


def _counts(n: int, seed: int = 0, dither: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = np.column_stack(
        [rng.integers(-30, 30, (n, 3)), rng.integers(-5, 5, (n, 2)), 80 + rng.integers(-3, 3, (n, 1))]
    )
    if dither:
        c = np.column_stack([c, rng.integers(-200, 200, n)])
    return c


@pytest.mark.parametrize("dither", [False, True])
def test_stream_gives_the_file_readers_samples_however_cut(tmp_path, dither):
    p = write_psins(tmp_path / "a.imu", _counts(700, dither=dither), t0=12.5)
    want = ImuBlock.concat(list(read_psins_blocks(p)))
    raw = np.frombuffer(p.read_bytes(), np.uint8)
    rng = np.random.default_rng(1)
    cuts = np.sort(rng.choice(len(raw), 300, replace=False))
    d = PsinsDriver(100.0)
    got = ImuBlock.concat([d.feed(part.tobytes()) for part in np.split(raw, cuts)])
    np.testing.assert_array_equal(got.t_s, want.t_s)
    np.testing.assert_array_equal(got.gyro_rad_s, want.gyro_rad_s)
    np.testing.assert_array_equal(got.accel_mps2, want.accel_mps2)
    assert d.stats.frames_ok == 700 and d.stats.frames_rejected == 0
    assert d.header is not None and d.header.heading_deg == pytest.approx(90.6)


def test_bad_rows_are_counted_and_dropped_keeping_their_time_slots(tmp_path):
    lines = write_psins(tmp_path / "a.imu", _counts(10)).read_text().splitlines()
    first = len(lines) - 10  # index of the first count row
    lines[first + 2] = "1 2 3 4 5"  # columns
    lines[first + 4] = "1 2 x 4 5 6"  # number
    lines[first + 6] = "1 2 nan 4 5 6"  # nonfinite
    lines[first + 7] = "999999999999 2 3 4 5 6"  # out_of_range: 5e6 rad/s
    d = PsinsDriver(100.0)
    got = d.feed(("\n".join(lines) + "\n").encode())
    assert dict(d.stats.rejects) == {"columns": 1, "number": 1, "nonfinite": 1, "out_of_range": 1}
    # every count row is a sample slot: the four dropped ones leave gaps in the times
    assert len(got) == 6
    np.testing.assert_allclose(got.t_s, 0.01 * np.array([1, 2, 4, 6, 9, 10]), atol=1e-12)


def test_dither_going_back_is_a_time_order_reject(tmp_path):
    c = _counts(5, dither=True)
    c[:, 6] = [0, 0, -20000, 0, 0]  # -20 ms: sample 3 before sample 2
    d = PsinsDriver(100.0)
    got = d.feed(write_psins(tmp_path / "a.imu", c).read_bytes())
    # times 0.01, 0.02, 0.01, 0.02, 0.03 s: the 3rd goes back, the 4th only returns to the 2nd's
    assert d.stats.rejects["time_order"] == 2
    np.testing.assert_allclose(got.t_s, [0.01, 0.02, 0.03], atol=1e-12)


def test_lines_before_the_format_line_and_a_bad_header(tmp_path):
    text = write_psins(tmp_path / "a.imu", _counts(20)).read_text()
    d = PsinsDriver(100.0)
    assert len(d.feed(b"garbage\n1 2 3 4 5 6\n" + text.encode())) == 20
    assert d.stats.rejects["not_psins"] == 2
    bad = text.replace("10.00000000", "-1.0")  # the interval: no sample time can be made
    d = PsinsDriver(100.0)
    assert len(d.feed(bad.encode())) == 0
    assert d.stats.rejects["header"] >= 1 and d.header is None


def test_reset_forgets_the_header(tmp_path):
    raw = write_psins(tmp_path / "a.imu", _counts(20)).read_bytes()
    d = PsinsDriver(100.0)
    assert len(d.feed(raw)) == 20
    d.reset()
    body = raw[raw.rindex(b"\n", 0, len(raw) - 1) + 1 :]  # the last count row alone
    assert len(d.feed(body)) == 0 and d.header is None
    assert len(d.feed(raw)) == 20  # a new stream from its start


def test_random_bytes_never_raise():
    rng = np.random.default_rng(5)
    alphabet = np.frombuffer(b"% PSINS SIMU 0123456789.-e\nnax\r\t", np.uint8)
    for _ in range(200):
        d = PsinsDriver(100.0)
        for _ in range(5):
            blk = d.feed(rng.choice(alphabet, rng.integers(0, 400)).tobytes())
            assert np.isfinite(blk.gyro_rad_s).all() and np.isfinite(blk.accel_mps2).all()
        assert not d.stats.flags["internal_error"]


def test_replay_of_a_psins_file_aligns(tmp_path):
    """The daemon pipeline over a PSINS file of a unit at rest (PyPI python-ins truth,
    heading 200 deg at 45 N), counts of 0.1 arcsec and 1 ug*s (a quantum under the motion
    gate's 1 mg, so this is the driver's test, not the gate's): ``replay`` with
    ``driver = "psins"`` aligns within 0.05 deg."""
    from gyroservice.config import load_config
    from gyroservice.daemon.commands import replay
    from tests.helpers.harness import write_config

    counts = still_counts(45.0, (0.2, -0.3, 200.0), 100.0, 40.0, ascale_ug_s=1.0)
    imu = write_psins(tmp_path / "still.imu", counts, lat=45.0, ascale=1.0)
    cfg = load_config(
        write_config(
            tmp_path,
            driver="psins",
            url=str(imu),
            transport="file",
            rate_hz=100.0,
            channel="unused",
            duration_s=30.0,
            level="WARNING",
            n2k_enabled=False,
        )
    )
    pipe, _ = replay(cfg, str(imu), publish=False)
    assert pipe.driver.stats.frames_ok == 4000 and pipe.driver.stats.frames_rejected == 0
    assert pipe.solution is not None
    err = (pipe.solution.heading_deg - 200.0 + 180.0) % 360.0 - 180.0
    assert abs(err) < 0.05 and math.isfinite(pipe.solution.heading_sigma_deg)
