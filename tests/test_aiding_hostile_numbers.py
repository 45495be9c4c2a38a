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
HOSTILE_DM = [
    "9000.000",
    "9000.001",
    "18000.000",
    "18000.001",
    "9959.999",
    "99999999999999999999.9",
    "0000.000",
    "0",
    "4807.038",
    "",
    "nan",
    "1e308",
    "-4807.038",
]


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
        still = nmea("GPRMC,123519,A,4500.000,N,01000.000,E,0.0,0.0,230394,,,A")
        lines.append(f"{t_s!r} (1700000000.000000) 0183 {still}")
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
        extra='[aiding]\nlost_after_s = 5.0\n[aiding.nmea0183]\nenabled = true\nurl = "/dev/null"\n',
    )
    cfg.write_text(
        cfg.read_text()
        .replace("longitude_deg = 7.0", "longitude_deg = 10.0")
        .replace("height_m = 100.0", "height_m = 0.0")
    )
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(
                [
                    "replay",
                    str(d / "cap.bin"),
                    "--config",
                    str(cfg),
                    "--no-publish",
                    "--aiding",
                    str(d / "aiding.log"),
                ]
            )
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


def test_the_configured_speed_limit_reaches_the_daemons_decoders(tmp_path):
    """``[aiding] max_speed_kn`` is what the daemon's decoders and replay's refuse above."""
    from gyroservice.aiding.inputs import ReplayedAiding
    from gyroservice.config import load_config
    from gyroservice.daemon.aiding import AidingReaders
    from tests.helpers.aiding import FakePipe
    from tests.helpers.harness import write_config

    cfg_path = write_config(
        tmp_path,
        driver="kvh1750",
        url=str(tmp_path / "cap.bin"),
        transport="file",
        rate_hz=100.0,
        channel="can0",
        duration_s=20.0,
        extra="[aiding]\nmax_speed_kn = 400\n[aiding.nmea2000]\nenabled = true\n"
        '[aiding.nmea0183]\nenabled = true\nurl = "/dev/null"\n',
    )
    cfg = load_config(cfg_path)
    assert cfg.aiding.max_speed_kn == 400
    inputs = AidingReaders(cfg, lambda: FakePipe(1.0))
    replayed = ReplayedAiding(FakePipe(1.0), iter(()), max_speed_mps=cfg.aiding.max_speed_mps)
    fast = nmea(HUGE_SPEEDS[4][0])  # 300 kn: refused by default, taken under a 400 kn limit
    for src in (inputs.sources["nmea0183"], replayed.sources["nmea0183"]):
        assert [type(r) for r in src.decoder.decode_line(fast, 1.0)] == [Position, SpeedCourse]
    assert inputs.sources["nmea2000"].decoder.max_speed_mps == pytest.approx(400 * KN_MPS)
    assert Nmea0183AidingDecoder().decode_line(fast, 1.0)[1:] == []


# ---------------------------------------------------------------- NMEA 0183 grid
def _rmc_cases():
    lons = itertools.cycle(HOSTILE_DM)
    modes = itertools.cycle(["A", "D", "", "R", "F"])
    for sog, cog, lat, ns in itertools.product(HOSTILE_TEXT, HOSTILE_TEXT, HOSTILE_DM, "NS"):
        ew = "E" if len(sog) % 2 else "W"
        yield f"GPRMC,123519,A,{lat},{ns},{next(lons)},{ew},{sog},{cog},230394,,,{next(modes)}"


def _vtg_cases():
    kmh_texts = ["", "10.2", "1e308", "nan", "-1", "4.9e-324", "-0", "1e200", "185.2"]
    for track, kts, kmh, mode in itertools.product(HOSTILE_TEXT, HOSTILE_TEXT, kmh_texts, ["A", ""]):
        yield f"GPVTG,{track},T,{track[::-1]},M,{kts},N,{kmh},K,{mode}"


def _gga_cases():
    lons = itertools.cycle(HOSTILE_DM)
    for alt, sep, lat, qual in itertools.product(HOSTILE_TEXT, HOSTILE_TEXT, HOSTILE_DM, ["1", "4"]):
        yield f"GPGGA,123519,{lat},N,{next(lons)},E,{qual},08,0.9,{alt},M,{sep},M,,"


def _vhw_cases():
    headings = HOSTILE_TEXT[:20]
    for kts, kmh, hdg in itertools.product(HOSTILE_TEXT, HOSTILE_TEXT, headings):
        yield f"VWVHW,{hdg},T,,M,{kts},N,{kmh},K"


def test_nmea0183_extreme_value_grid():
    """RMC, VTG, GGA, VHW with every combination of hostile numeric fields, each sentence
    correctly checksummed: no exception, every record finite and in bounds, every sentence
    accounted for (a record, or a counted reason)."""
    d = Nmea0183AidingDecoder()
    n = 0
    kinds: dict[str, int] = {}
    for cases in (_rmc_cases(), _vtg_cases(), _gga_cases(), _vhw_cases()):
        for body in cases:
            n += 1
            kinds[body[2:5]] = kinds.get(body[2:5], 0) + 1
            t_s = float(n)
            for r in d.decode_line(nmea(body), t_s):
                assert_physical(r, t_s)
    assert n >= GRID_CASES_PER_DECODER
    assert all(k >= 20_000 for k in kinds.values()), kinds
    assert d.lines_seen == n and d.ignored == 0
    # RMC gives up to two records, the others one: a sentence with neither a record nor a
    # counted reason would be a silent drop
    assert d.records + sum(d.rejects.values()) >= n
    # the hostile fields were refused for the right reasons, not swallowed as "malformed"
    for reason in (
        "RMC:out_of_range_sog",
        "VTG:out_of_range_sog",
        "VHW:out_of_range_stw",
        "RMC:out_of_range_cog",
        "GGA:out_of_range_height",
        "RMC:out_of_range_latitude",
    ):
        assert d.rejects[reason] > 0, reason


@pytest.mark.parametrize("t_s", [math.nan, math.inf, -math.inf])
def test_a_non_finite_data_clock_stamp_gives_no_record(t_s):
    d0183, dn2k = Nmea0183AidingDecoder(), N2kAidingDecoder()
    assert d0183.decode_line(nmea("GPRMC,123519,A,4807.038,N,01131.000,E,5.0,84.4,230394,,,A"), t_s) == []
    frame = can.Message(
        arbitration_id=(2 << 26) | (129026 << 8) | 0x23,
        data=bytes([1, 0xFC, 0, 0, 100, 0, 255, 255]),
        is_extended_id=True,
    )
    assert dn2k.decode(frame, t_s) == []
    assert d0183.rejects == {"bad_time": 1} and dn2k.rejects == {"bad_time": 1}


def test_nmea0183_random_bytes():
    """200 kB of random bytes with dollars, commas, stars and newlines sprinkled in, fed in
    random-sized chunks: no exception, every record in bounds."""
    rng = np.random.default_rng(20)
    raw = rng.integers(0, 256, 200_000, dtype=np.uint8)
    marks = rng.choice(np.frombuffer(b"$,*\n\r.-0123456789", dtype=np.uint8), 40_000)
    raw[rng.integers(0, len(raw), len(marks))] = marks
    data = raw.tobytes()
    d = Nmea0183AidingDecoder()
    i = 0
    while i < len(data):
        n = int(rng.integers(1, 600))
        for r in d.feed(data[i : i + n], 1.5):
            assert_physical(r, 1.5)
        i += n
    assert d.lines_seen > 0


# ---------------------------------------------------------------- NMEA 2000 grid
def _boundaries(bits: int, signed: bool, *physical: int) -> list[int]:
    """Raw codes around the edges of a field: zero, one, the top codes (not available,
    error, reserved and the one below), the extremes, and the raw values at the given
    physical limits and one either side."""
    top = (1 << (bits - 1)) - 1 if signed else (1 << bits) - 1
    low = -(1 << (bits - 1)) if signed else 0
    vals = {0, 1, top, top - 1, top - 2, top - 3, low, low + 1}
    if signed:
        vals |= {-1, -2}
    for p in physical:
        vals |= {p - 1, p, p + 1, -p - 1, -p, -p + 1} if signed else {p - 1, p, p + 1}
    return sorted(v for v in vals if low <= v <= top)


def _id(pgn: int, source: int = 0x23, prio: int = 2) -> int:
    return (prio << 26) | (pgn << 8) | source


def _n2k_cases():
    """(can.Message) frames of the four PGNs with hostile raw fields."""
    sog_raw = _boundaries(16, False, 5144, 5145, 31416, 62832, 62833)  # 100 kn, pi, 2 pi (0.01 m/s, 1e-4 rad)
    for ref, cog, sog, length in itertools.product(
        [0xFC, 0xFD, 0xFE, 0xFF, 0x00, 0x03], sog_raw, sog_raw, range(9)
    ):
        data = bytes([7, ref]) + struct.pack("<HH", cog, sog) + b"\xff\xff"
        yield can.Message(arbitration_id=_id(129026), data=data[:length], is_extended_id=True)
    deg7 = _boundaries(32, True, 900_000_000, 1_800_000_000)
    for lat, lon, length in itertools.product(deg7, deg7, (8, 7, 4)):
        yield can.Message(
            arbitration_id=_id(129025), data=struct.pack("<ii", lat, lon)[:length], is_extended_id=True
        )
    for stw, length in itertools.product(_boundaries(16, False, 5144, 5145), range(9)):
        data = bytes([1]) + struct.pack("<HH", stw, 0xFFFF) + b"\x00\xff\xff"
        yield can.Message(arbitration_id=_id(128259), data=data[:length], is_extended_id=True)
    deg16 = _boundaries(64, True, 90 * 10**16, 180 * 10**16)
    alt = _boundaries(64, True, 20_000 * 10**6)[::2]
    seq = 0
    for lat, lon, h, method in itertools.product(deg16, deg16, alt, (0x10, 0x20, 0x40, 0x60, 0xF0)):
        payload = (
            bytes([9])
            + struct.pack("<HI", 19000, 36000 * 10_000)
            + struct.pack("<qqq", lat, lon, h)
            + bytes([method | 0x01, 0xFC, 12])
            + struct.pack("<hhi", 90, 150, 4690)
            + bytes([0])
        )
        assert len(payload) == 43
        seq = (seq + 1) % 8
        yield from _fast_packet(129029, payload, seq)


def _fast_packet(pgn: int, payload: bytes, seq: int):
    frames = [bytes([seq << 5, len(payload)]) + payload[:6]]
    for i, k in enumerate(range(6, len(payload), 7), start=1):
        frames.append(bytes([seq << 5 | i]) + payload[k : k + 7].ljust(7, b"\xff"))
    for f in frames:
        yield can.Message(arbitration_id=_id(pgn), data=f, is_extended_id=True, timestamp=1.0)


def test_nmea2000_extreme_value_grid():
    """129026, 129025, 128259 and 129029 (fast packet) with raw fields at every edge and
    short frames: no exception, every record finite and in bounds."""
    d = N2kAidingDecoder()
    n = 0
    made: dict[str, int] = {}
    for msg in _n2k_cases():
        n += 1
        for r in d.decode(msg, 2.5):
            assert_physical(r, 2.5)
            made[r.source] = made.get(r.source, 0) + 1
    assert n >= GRID_CASES_PER_DECODER
    assert d.frames == n
    assert set(made) == {"n2k:129026", "n2k:129025", "n2k:129029", "n2k:128259"}, (
        made
    )  # some in range got through
    for reason in (
        "129026:out_of_range_sog",
        "129026:out_of_range_cog",
        "128259:out_of_range_stw",
        "129025:out_of_range_latitude",
        "129029:out_of_range_height",
        "129029:out_of_range_longitude",
    ):
        assert d.rejects[reason] > 0, reason


def test_nmea2000_random_frames():
    """Random ids among the aiding PGNs (and any other), random lengths, random bytes,
    random and hostile timestamps (fast packets time out on them): no exception, records in bounds."""
    rng = np.random.default_rng(21)
    pgns = np.array([129026, 129025, 129029, 128259, 127250, 59904])
    d = N2kAidingDecoder()
    stamps = [0.0, 1.0, 1e308, -1e308, math.inf, math.nan, 5e-324]
    n = 30_000
    ids = (rng.integers(0, 8, n) << 26) | (rng.choice(pgns, n) << 8) | rng.integers(0, 256, n)
    lengths = rng.integers(0, 9, n)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    data[rng.random(n) < 0.5, 0] &= 0xE3  # many low frame indices: fast packets get assembled
    for i in range(n):
        msg = can.Message(
            arbitration_id=int(ids[i]),
            data=data[i, : lengths[i]].tobytes(),
            is_extended_id=True,
            timestamp=stamps[i % len(stamps)] if i % 3 == 0 else i * 1e-3,
        )
        for r in d.decode(msg, 3.0):
            assert_physical(r, 3.0)
    assert d.frames == n


# ---------------------------------------------------------------- measurement functions
HOSTILE_FLOATS = [
    0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1.0, -1.0, 3.0, 2 * math.pi,
    math.nextafter(2 * math.pi, 0.0), 100 * KN_MPS, 1e150, 1e200, 1e308, 1.7976931348623157e308,
    -1e308, float(2**63), math.inf, -math.inf, math.nan,
]  # fmt: skip
SIGMAS = [0.05, 0.0, -1.0, 5e-324, 1e200, math.inf, math.nan]


def _assert_measurement(z, kf) -> None:
    """An aiding measurement either finite (R symmetric, positive diagonal) or refused (NaN
    innovation); the filter's gate computes its chi-square without raising, finite only for
    the former."""
    finite = bool(np.all(np.isfinite(z.y)))
    assert np.all(np.isfinite(z.R)) and np.all(np.isfinite(z.H))
    if finite:
        assert np.allclose(z.R, z.R.T) and np.all(np.diag(z.R) > 0)
    else:
        assert np.all(np.isnan(z.y))
    _, d2 = kf.innovation(z.y, z.H, z.R)
    assert math.isfinite(d2) == finite


def _assert_pseudo(z, kf) -> None:
    """A pseudo-measurement of the navigator's own estimate (zupt, sway displacement, height
    hold): R finite and positive whatever the sigma; a non-finite estimate may overflow the
    chi-square, but nothing raises and a finite chi-square means a finite innovation."""
    assert np.all(np.isfinite(z.R)) and np.all(np.diag(z.R) > 0)
    with np.errstate(all="ignore"):
        _, d2 = kf.innovation(z.y, z.H, z.R)
    assert not math.isfinite(d2) or np.all(np.isfinite(z.y))


@pytest.fixture(scope="module")
def kf(still_truth):
    return _navigator(still_truth).kf


def test_measurement_functions_extreme_value_grid(kf):
    """Every measurement function over a grid of hostile records, estimates and sigmas."""
    n = 0
    v_ests = [np.zeros(3), np.array([5.0, -1.0, 0.0]), np.array([1e308, -1e308, 0.0]), np.full(3, np.nan)]
    for sog, cog, v, sig in itertools.product(HOSTILE_FLOATS, HOSTILE_FLOATS, v_ests, SIGMAS[:4]):
        _assert_measurement(meas.speed_course(v, SpeedCourse(1.0, sog, cog, "t"), sig, 0.01), kf)
        n += 1
    for cs in SIGMAS:
        _assert_measurement(meas.speed_course(np.zeros(3), SpeedCourse(1.0, 50.0, 1.0, "t"), 0.05, cs), kf)
    llas = [
        np.array([0.7, 0.1, 0.0]),
        np.array([1e308, 0.1, 0.0]),
        np.array([0.7, 0.1, 1e308]),
        np.full(3, np.inf),
    ]
    for lat, lon, h, sig, lla in itertools.product(
        HOSTILE_FLOATS, HOSTILE_FLOATS[::2], [None, 0.0, 1e308, math.nan], [None, *SIGMAS], llas[:2]
    ):
        _assert_measurement(meas.position(lla, Position(1.0, lat, lon, h, sig, "t"), 5.0), kf)
        n += 1
    for lla, dflt in itertools.product(llas, SIGMAS):
        _assert_measurement(meas.position(lla, Position(1.0, 0.7, 0.1, None, None, "t"), dflt), kf)
    C = np.eye(3)
    for stw, v, cur, sig in itertools.product(
        HOSTILE_FLOATS, v_ests, [np.zeros(2), np.full(2, 1e308), np.array([np.nan, 0.0])], SIGMAS
    ):
        _assert_measurement(meas.water_speed(C, v, cur, WaterSpeed(1.0, stw, "t"), sig), kf)
        n += 1
    for x, sig in itertools.product(HOSTILE_FLOATS, SIGMAS):
        with np.errstate(all="ignore"):  # the estimate's own NaN / Inf: numpy's warnings only
            pseudo = [
                meas.zupt(np.array([x, 0.0, -x]), sig),
                meas.sway_displacement(np.array([x, 1.0]), sig),
                meas.height_hold(x, 0.0, sig),
                meas.height_hold(0.0, x, sig),
            ]
        for z in pseudo:
            _assert_pseudo(z, kf)
        _assert_measurement(
            meas.water_speed(np.full((3, 3), x), np.zeros(3), np.zeros(2), WaterSpeed(1.0, 1.0, "t"), sig), kf
        )
        n += 5
    assert n > 20_000


def test_in_range_measurements_are_the_same_numbers():
    """The bounds change nothing for an ordinary record: the SOG/COG measurement is the
    textbook one (z = SOG (cos COG, sin COG), R along/across the track)."""
    v = np.array([3.0, 4.0, 0.1])
    z = meas.speed_course(v, SpeedCourse(0.0, 5.0, math.radians(30.0), "t"), 0.1, math.radians(2.0))
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    np.testing.assert_allclose(z.y, [3.0 - 5.0 * c, 4.0 - 5.0 * s], rtol=1e-14)
    across = 5.0 * math.radians(2.0)
    rot = np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(z.R, rot @ np.diag([0.01, across**2]) @ rot.T, rtol=1e-12)


# ---------------------------------------------------------------- hypothesis: breadth
_field = st.one_of(
    st.sampled_from(HOSTILE_TEXT),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.text(alphabet="0123456789.-+eEnaifNAIF ", max_size=30),
)
_hsettings = settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@_hsettings
@given(
    kind=st.sampled_from(["RMC", "VTG", "GGA", "VHW"]),
    fields=st.lists(_field, min_size=12, max_size=12),
    t_s=st.floats(),
)
def test_nmea0183_any_fields(kind, fields, t_s):
    f = fields
    body = {
        "RMC": f"GPRMC,123519,A,{f[0]},N,{f[1]},E,{f[2]},{f[3]},230394,{f[4]},W,A",
        "VTG": f"GPVTG,{f[0]},T,{f[1]},M,{f[2]},N,{f[3]},K,A",
        "GGA": f"GPGGA,123519,{f[0]},S,{f[1]},W,1,08,{f[2]},{f[3]},M,{f[4]},M,{f[5]},",
        "VHW": f"VWVHW,{f[0]},T,{f[1]},M,{f[2]},N,{f[3]},K",
    }[kind]
    for r in Nmea0183AidingDecoder().decode_line(nmea(body), t_s):
        assert_physical(r, t_s)


@_hsettings
@given(
    pgn=st.sampled_from([129026, 129025, 129029, 128259]),
    source=st.integers(0, 255),
    frames=st.lists(st.binary(max_size=8), min_size=1, max_size=8),
    t_s=st.floats(),
    stamp=st.floats(),
)
def test_nmea2000_any_bytes(pgn, source, frames, t_s, stamp):
    d = N2kAidingDecoder()
    for data in frames:
        msg = can.Message(arbitration_id=_id(pgn, source), data=data, is_extended_id=True, timestamp=stamp)
        for r in d.decode(msg, t_s):
            assert_physical(r, t_s)


@_hsettings
@given(
    values=st.lists(st.floats(), min_size=6, max_size=6),
    sigma=st.floats(),
    est=st.lists(st.floats(), min_size=3, max_size=3),
)
def test_measurement_functions_any_floats(kf, values, sigma, est):
    a, b, c, d, e, f = values
    v = np.array(est)
    _assert_measurement(meas.speed_course(v, SpeedCourse(a, b, c, "t"), sigma, d), kf)
    _assert_measurement(meas.position(v, Position(a, b, c, d, e, "t"), sigma), kf)
    C = np.zeros((3, 3))
    np.fill_diagonal(C, f)
    _assert_measurement(meas.water_speed(C, v, np.array([d, e]), WaterSpeed(a, b, "t"), sigma), kf)
    with np.errstate(all="ignore"):
        pseudo = [meas.zupt(v, sigma), meas.height_hold(a, b, sigma), meas.sway_displacement(v[:2], sigma)]
    for z in pseudo:
        _assert_pseudo(z, kf)
