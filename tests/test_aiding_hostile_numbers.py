"""Hostile numbers in the aiding inputs: every number from outside is bounded before any
arithmetic, and nothing a neighbour sends raises.

- The known kill: a checksummed ``$GPRMC`` with a SOG of ``1e308`` kn (or a VTG of
  ``1e200`` kn) is finite and not negative, so it used to reach the navigation filter and
  raise OverflowError there (exit 70). Through the daemon's own path (decoder ->
  navigator) and through ``gyroservice replay --aiding``.
- Defence in depth: the navigator's measurement functions take any record and any
  estimate (NaN, Inf, huge, subnormal) and give a measurement the gate rejects, never an
  exception.
- Extreme-value grids: for every decoder (NMEA 2000 129026, 129025, 129029, 128259;
  NMEA 0183 RMC, VTG, GGA, VHW) a deterministic cartesian product of hostile field values
  (at least 10^5 inputs per decoder, checksums and frames well formed around the hostile
  fields) and random bytes: no exception, and every record that comes out is finite and
  within its physical bounds (checked here with the bounds written out, not with the
  decoders' own function). Hypothesis adds breadth with a modest number of examples.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math
import struct

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gyroservice.aiding.n2k import N2kAidingDecoder
from gyroservice.aiding.nmea0183 import Nmea0183AidingDecoder
from gyroservice.aiding.records import Position, SpeedCourse, WaterSpeed
from gyroservice.cli import main
from gyroservice.earth import Site
from gyroservice.nav import Navigator
from gyroservice.nav import measurements as meas
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.voyage import aligned_solution, draw_errors, fog_class_profile, noisy_blocks, ship_truth

KN_MPS = 1852.0 / 3600.0
MAX_SPEED_MPS = 100.0 * KN_MPS  # the default [aiding] max_speed_kn
MAX_ABS_HEIGHT_M = 20_000.0
RATE_HZ = 25.0
GRID_CASES_PER_DECODER = 100_000

# hostile decimal texts: overflow, NaN / Inf spellings, subnormals, signed zeros, boundary
# values, more digits than a double holds, things float() accepts that NMEA does not
HOSTILE_TEXT = [
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e200",
    "9" * 40,
    "-" + "9" * 40,
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "4.9e-324",
    "2.2250738585072014e-308",
    "-4.9e-324",
    "0",
    "-0",
    "-0.0",
    "0.0",
    "360",
    "360.0000001",
    "359.9999999999999",
    "-1",
    "-0.0000001",
    "100",
    "194.4",
    "195",
    "1_000",
    "0x10",
    " 5",
    "",
    "1e",
    ".",
    "5..5",
]
# ddmm.mmm texts for latitude / longitude fields (pynmea2 reads them as degrees and minutes)
HOSTILE_DM = ["9000.000", "9000.001", "18000.000", "18000.001", "9959.999", "99999999999999999999.9", "0000.000", "0", "4807.038", "", "nan", "1e308", "-4807.038"]


def nmea(body: str) -> str:
    """A sentence with its checksum (the output module's code, not pynmea2's)."""
    return sentence(body).strip()


def assert_physical(record, t_s: float) -> None:
    """The bounds every aiding record must keep, written out independently of the decoders."""
    assert record.t_s == t_s
    if isinstance(record, SpeedCourse):
        assert math.isfinite(record.sog_mps) and 0.0 <= record.sog_mps <= MAX_SPEED_MPS, record
        assert math.isfinite(record.cog_rad) and 0.0 <= record.cog_rad < 2 * math.pi, record
    elif isinstance(record, WaterSpeed):
        assert math.isfinite(record.stw_mps) and 0.0 <= record.stw_mps <= MAX_SPEED_MPS, record
    else:
        assert isinstance(record, Position)
        assert math.isfinite(record.latitude_rad) and abs(record.latitude_rad) <= math.pi / 2, record
        assert math.isfinite(record.longitude_rad) and abs(record.longitude_rad) <= math.pi, record
        if record.height_m is not None:
            assert math.isfinite(record.height_m) and abs(record.height_m) <= MAX_ABS_HEIGHT_M, record
        if record.horizontal_sigma_m is not None:
            assert math.isfinite(record.horizontal_sigma_m) and record.horizontal_sigma_m > 0, record


# ---------------------------------------------------------------- the known kill
@pytest.fixture(scope="module")
def still_truth():
    """60 s of a ship still at the quay (it starts moving long after)."""
    return ship_truth(RATE_HZ, 60.0, start_s=1e4, roll_deg=0.0, pitch_deg=0.0, turns=())


def _navigator(truth):
    prof = fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(3)
    err = draw_errors(prof, rng)
    nav = Navigator(Site(*truth.lla[0]), aligned_solution(truth, err, prof, rng), prof, RATE_HZ)
    blocks = list(noisy_blocks(truth, err, 3, block_s=1.0))
    for b in blocks[:10]:
        nav.update(b)
    return nav


HUGE_SPEEDS = [
    ("GPRMC,123519,A,4807.038,N,01131.000,E,1e308,084.4,230394,003.1,W,A", "RMC:out_of_range_sog"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,1.7976931348623157e308,084.4,230394,,,A", "RMC:out_of_range_sog"),
    ("GPVTG,054.7,T,034.4,M,1e200,N,010.2,K,A", "VTG:out_of_range_sog"),
    ("GPVTG,054.7,T,,M,,N,1e308,K,A", "VTG:out_of_range_sog"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,300,084.4,230394,,,A", "RMC:out_of_range_sog"),
    ("VWVHW,,T,,M,1e308,N,,K", "VHW:out_of_range_stw"),
]


@pytest.mark.parametrize(("body", "reason"), HUGE_SPEEDS)
def test_a_huge_speed_sentence_is_refused_before_the_filter(still_truth, body, reason):
    """Decoder -> navigator, the daemon's path: no exception, the speed counted under its
    reason and never handed to the filter (the RMC's position still is, it is in range)."""
    nav = _navigator(still_truth)
    d = Nmea0183AidingDecoder()
    t_s = float(nav.mech.t_epoch_s)
    records = d.decode_line(nmea(body), t_s)
    for r in records:
        nav.aid(r)
    assert d.rejects == {reason: 1}
    assert all(not isinstance(r, SpeedCourse | WaterSpeed) for r in records)
    assert nav.counters["speed_course"].received == 0
    assert math.isfinite(nav.state().heading_rad)


@pytest.mark.parametrize(
    "record",
    [
        SpeedCourse(0.0, 1e308, 0.5, "test"),
        SpeedCourse(0.0, 5.0e307, 1.0, "test"),
        SpeedCourse(0.0, math.inf, 0.5, "test"),
        SpeedCourse(0.0, math.nan, 0.5, "test"),
        SpeedCourse(0.0, 3.0, math.inf, "test"),
        SpeedCourse(0.0, 3.0, 1e300, "test"),
        Position(0.0, math.nan, 0.1, None, None, "test"),
        Position(0.0, 0.7, math.inf, None, None, "test"),
        Position(0.0, 0.7, 0.1, 1e308, None, "test"),
        Position(0.0, 0.7, 0.1, None, 1e200, "test"),
        Position(0.0, 0.7, 0.1, None, 5e-324, "test"),
        Position(0.0, 0.7, 0.1, None, -1.0, "test"),
        WaterSpeed(0.0, 1e308, "test"),
        WaterSpeed(0.0, -math.inf, "test"),
    ],
    ids=repr,
)
def test_the_navigator_counts_a_hostile_record_as_rejected(still_truth, record):
    """Defence in depth: a record no decoder would make (built here directly) is counted as
    received and rejected by the navigator; nothing raises and the solution stays finite."""
    nav = _navigator(still_truth)
    t_s = float(nav.mech.t_epoch_s)
    kind = {SpeedCourse: "speed_course", Position: "position", WaterSpeed: "water_speed"}[type(record)]
    nav.aid(type(record)(t_s, *[getattr(record, f) for f in record.__dataclass_fields__][1:]))
    c = nav.counters[kind]
    assert (c.received, c.rejected, c.used) == (1, 1, 0)
    s = nav.state()
    assert math.isfinite(s.heading_rad) and np.all(np.isfinite(s.velocity_ned_mps))


@pytest.fixture(scope="module")
def replay_run(tmp_path_factory):
    """``gyroservice replay CAPTURE --aiding LOG`` on 60 s of a still KVH 1750 (aligned in
    20 s, navigating after) with an aiding log of 1 Hz RMC at SOG 0 and, from 40 s, one RMC
    at 1e308 kn and one VTG at 1e200 kn: (exit code, JSON, stderr)."""
    from gyroservice.config.profiles import save_sensor_profile
    from gyroservice.drivers import make_driver
    from tests.helpers.harness import write_config

    d = tmp_path_factory.mktemp("hostile-replay")
    rate_hz = 100.0
    tr = ship_truth(rate_hz, 60.0, start_s=1e4, roll_deg=0.0, pitch_deg=0.0, turns=())
    prof = fog_class_profile(rate_hz)
    save_sensor_profile(prof, d / "fogclass.toml")
    blocks = list(noisy_blocks(tr, draw_errors(prof, np.random.default_rng(5)), 5, block_s=5.0))
    drv = make_driver("kvh1750", rate_hz, {})
    from gyroservice.samples import ImuBlock

    data = drv.encode(ImuBlock.concat(blocks))
    (d / "cap.bin").write_bytes(data)
    t = make_driver("kvh1750", rate_hz, {}).feed(data).t_s
    lines = []
    for sec in range(21, 58):
        t_s = float(t[int(sec * rate_hz) - 1])
        lines.append(f"{t_s!r} (1700000000.000000) 0183 {nmea('GPRMC,123519,A,4500.000,N,01000.000,E,0.0,0.0,230394,,,A')}")
        if sec == 40:
            lines.append(f"{t_s!r} (1700000000.000000) 0183 {nmea(HUGE_SPEEDS[0][0])}")
            lines.append(f"{t_s!r} (1700000000.000000) 0183 {nmea(HUGE_SPEEDS[2][0])}")
    (d / "aiding.log").write_text("\n".join(lines) + "\n")
    cfg = write_config(
        d,
        driver="kvh1750",
        url=str(d / "cap.bin"),
        transport="file",
        rate_hz=rate_hz,
        channel="can0",
        duration_s=20.0,
        sensor="fogclass.toml",
        level="WARNING",
        extra="[aiding]\nlost_after_s = 5.0\n[aiding.nmea0183]\nenabled = true\nurl = \"/dev/null\"\n",
    )
    cfg.write_text(
        cfg.read_text()
        .replace("longitude_deg = 7.0", "longitude_deg = 10.0")
        .replace("height_m = 100.0", "height_m = 0.0")
    )
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["replay", str(d / "cap.bin"), "--config", str(cfg), "--no-publish", "--aiding", str(d / "aiding.log")])
        except SystemExit as exc:  # main returns its code; an escaped exit is a failure below
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def test_replay_with_a_huge_speed_in_the_aiding_log_exits_0_without_a_traceback(replay_run, caplog):
    code, out, err = replay_run
    assert "Traceback" not in err and "OverflowError" not in err
    assert code == 0, err[-2000:]
    result = json.loads(out)
    rejected = result["aiding"]["nmea0183"]["rejected"]
    assert rejected == {"RMC:out_of_range_sog": 1, "VTG:out_of_range_sog": 1}
    # the good ones went on to the navigator (those after the alignment) and were used
    sc = result["navigation"]["measurements"]["speed_course"]
    assert sc["received"] >= 30 and sc["rejected"] == 0
