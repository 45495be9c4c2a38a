"""KVH 1750/1775 driver: hand-built frames, round trips, sequence/time handling, CRC."""

from __future__ import annotations

import itertools
import math
import struct

import numpy as np
import pytest
from crccheck.crc import Crc16CcittFalse, Crc32Mpeg2

from gyroservice.drivers import available_drivers, load_driver, make_driver
from gyroservice.samples import ImuBlock
from gyroservice_drivers.can_imu import CanImuDriver
from gyroservice_drivers.crc import CRC16_CCITT_FALSE, CRC32_MPEG2
from gyroservice_drivers.csv_driver import CsvDriver
from gyroservice_drivers.fog100 import Fog100Driver
from gyroservice_drivers.kvh1750 import Kvh1750Driver
from gyroservice_drivers.lexer import FrameLexer, python_scan

G0 = 9.80665


def frame_a(gyro, accel, status=0x77, seq=0, temp=25) -> bytes:
    body = struct.pack(">4B3f3fBBh", 0xFE, 0x81, 0xFF, 0x55, *gyro, *accel, status, seq, temp)
    return body + struct.pack(">I", Crc32Mpeg2.calc(body))


def frame_b(gyro, accel, time_us, status=0x77, seq=0, temp=25) -> bytes:
    body = struct.pack(">4B3f3fIBBh", 0xFE, 0x81, 0xFF, 0x56, *gyro, *accel, time_us, status, seq, temp)
    return body + struct.pack(">I", Crc32Mpeg2.calc(body))


def f32(x):
    return np.float32(x).astype(np.float64)


def random_block(n, rate_hz, seed=0, t0=0.0) -> ImuBlock:
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate_hz
    return ImuBlock.from_arrays(t, rng.normal(0, 0.3, (n, 3)), rng.normal(0, 3, (n, 3)) + [0, 0, -G0])


# --- CRC -------------------------------------------------------------------------
def test_crc32_mpeg2_check_value():
    assert CRC32_MPEG2.calc(b"123456789") == 0x0376E6E7
    assert CRC32_MPEG2.fast(b"123456789") == 0x0376E6E7
    rows = np.frombuffer(b"123456789" * 40, dtype=np.uint8).reshape(40, 9)
    assert (CRC32_MPEG2.rows(rows) == 0x0376E6E7).all()


def test_crc16_ccitt_false_check_value():
    assert CRC16_CCITT_FALSE.calc(b"123456789") == 0x29B1
    assert CRC16_CCITT_FALSE.fast(b"123456789") == 0x29B1


@pytest.mark.parametrize("k", [1, 5, 100, 1000])  # both sides of the scalar/vectorised switch
def test_vectorised_crc_matches_crccheck(k):
    rows = np.random.default_rng(k).integers(0, 256, (k, 32), dtype=np.uint8)
    got32, got16 = CRC32_MPEG2.rows(rows), CRC16_CCITT_FALSE.rows(rows)
    for i in range(k):
        assert int(got32[i]) == Crc32Mpeg2.calc(rows[i].tobytes())
        assert int(got16[i]) == Crc16CcittFalse.calc(rows[i].tobytes())


# --- hand-built frames -------------------------------------------------------------
def test_known_format_a_frame_decodes():
    gyro, accel = (1e-3, -2e-3, 7.292115e-5), (0.01, -0.02, -1.0)
    frame = frame_a(gyro, accel, seq=5, temp=-12)
    assert len(frame) == 36
    d = Kvh1750Driver(rate_hz=100.0)
    blk = d.feed(frame)
    assert len(blk) == 1
    np.testing.assert_array_equal(blk.gyro_rad_s[0], f32(gyro))
    np.testing.assert_array_equal(blk.accel_mps2[0], f32(accel) * G0)
    assert blk.t_s[0] == pytest.approx(0.05)
    assert blk.valid[0]
    assert d.temperature_c == -12
    assert d.stats.frames_ok == 1 and d.stats.frames_rejected == 0


def test_known_format_b_frame_decodes():
    frame = frame_b((0.5, 0.0, -0.5), (0, 0, -1), time_us=123_456_789, seq=3)
    assert len(frame) == 40
    d = Kvh1750Driver(200.0, {"format": "B"})
    blk = d.feed(frame)
    assert len(blk) == 1
    assert blk.t_s[0] == pytest.approx(123.456789, abs=1e-9)
    np.testing.assert_array_equal(blk.gyro_rad_s[0], [0.5, 0.0, -0.5])
    np.testing.assert_allclose(blk.accel_mps2[0], [0, 0, -G0])


def test_delta_deg_options_scale():
    frame = frame_a((0.01, -0.02, 0.0), (0, 0, -1))
    d = Kvh1750Driver(100.0, {"gyro_output": "delta", "gyro_unit": "deg"})
    blk = d.feed(frame)
    np.testing.assert_allclose(blk.gyro_rad_s[0], f32([0.01, -0.02, 0.0]) * 100 * math.pi / 180)


def test_status_invalid_is_emitted_flagged_and_counted():
    d = Kvh1750Driver(100.0)
    blk = d.feed(frame_a((0, 0, 0), (0, 0, -1), status=0x73, seq=0) + frame_a((0, 0, 0), (0, 0, -1), seq=1))
    assert blk.valid.tolist() == [False, True]
    assert d.stats.flags["status_invalid"] == 1
    assert d.stats.frames_ok == 2 and d.stats.frames_rejected == 0


@pytest.mark.parametrize(
    "gyro,accel,reason",
    [
        ((math.nan, 0, 0), (0, 0, -1), "nonfinite"),
        ((0, 0, 0), (0, math.inf, -1), "nonfinite"),
        ((60.0, 0, 0), (0, 0, -1), "out_of_range"),
        ((0, 0, 0), (0, 0, -51.0), "out_of_range"),
    ],
)
def test_absurd_values_reject_frame(gyro, accel, reason):
    d = Kvh1750Driver(100.0)
    blk = d.feed(frame_a(gyro, accel, seq=0) + frame_a((0, 0, 0), (0, 0, -1), seq=1))
    assert len(blk) == 1 and blk.t_s[0] == pytest.approx(0.01)
    assert d.stats.rejects == {reason: 1}
    assert np.isfinite(blk.gyro_rad_s).all()


# --- round trips -------------------------------------------------------------------
@pytest.mark.parametrize("fmt,out,unit", list(itertools.product("AB", ["rate", "delta"], ["rad", "deg"])))
def test_round_trip_all_options(fmt, out, unit):
    opts = {"format": fmt, "gyro_output": out, "gyro_unit": unit}
    blk = random_block(500, 400.0, seed=1)
    raw = Kvh1750Driver(400.0, opts).encode(blk)
    assert len(raw) == 500 * (36 if fmt == "A" else 40)
    d = make_driver("kvh1750", 400.0, opts)
    got = d.feed(raw)
    assert len(got) == 500 and d.stats.frames_ok == 500 and d.stats.gaps == 0
    np.testing.assert_allclose(got.t_s, blk.t_s, atol=1e-6)
    np.testing.assert_allclose(got.gyro_rad_s, blk.gyro_rad_s, rtol=2e-7, atol=1e-12)
    np.testing.assert_allclose(got.accel_mps2, blk.accel_mps2, rtol=2e-7, atol=1e-9)
    assert got.valid.all()


def test_encode_writes_status_and_crc_like_the_unit():
    blk = random_block(3, 100.0)
    raw = Kvh1750Driver(100.0).encode(
        ImuBlock(blk.t_s, blk.gyro_rad_s, blk.accel_mps2, np.array([1, 0, 1], bool))
    )
    frames = [raw[i : i + 36] for i in range(0, len(raw), 36)]
    assert [f[:4] for f in frames] == [bytes.fromhex("FE81FF55")] * 3
    assert [f[28] for f in frames] == [0x77, 0x00, 0x77]
    assert [f[29] for f in frames] == [0, 1, 2]
    for f in frames:
        assert struct.unpack(">I", f[32:])[0] == Crc32Mpeg2.calc(f[:32])


@pytest.mark.parametrize("fmt", "AB")
def test_split_anywhere_equals_one_shot(fmt):
    blk = random_block(300, 100.0, seed=2)
    raw = Kvh1750Driver(100.0, {"format": fmt}).encode(blk)
    cut = 20 * (36 if fmt == "A" else 40)  # a frame boundary
    raw = b"\x00\xfe\x81" + raw[:cut] + b"garbage\xfe\x81\xff" + raw[cut:]
    whole = Kvh1750Driver(100.0, {"format": fmt})
    ref = whole.feed(raw)
    rng = np.random.default_rng(3)
    cuts = np.sort(rng.choice(len(raw), 120, replace=False))
    parts = np.split(np.frombuffer(raw, np.uint8), cuts)
    split = Kvh1750Driver(100.0, {"format": fmt})
    got = ImuBlock.concat([split.feed(p.tobytes()) for p in parts] + [split.feed(b"")])
    np.testing.assert_array_equal(got.t_s, ref.t_s)
    np.testing.assert_array_equal(got.gyro_rad_s, ref.gyro_rad_s)
    assert split.stats.as_dict() == whole.stats.as_dict()
    assert len(ref) == 300


def test_byte_at_a_time():
    raw = Kvh1750Driver(100.0).encode(random_block(20, 100.0))
    d = Kvh1750Driver(100.0)
    got = ImuBlock.concat([d.feed(raw[i : i + 1]) for i in range(len(raw))])
    assert len(got) == 20 and d.stats.bytes_skipped == 0


# --- sequence counter and time -----------------------------------------------------
def test_sequence_wrap_and_gap_counting_across_calls():
    rate = 50.0
    blk = random_block(400, rate)  # counter wraps 3 times
    keep = np.ones(400, bool)
    keep[130:135] = False  # 5 lost
    keep[300] = False  # 1 lost
    raw = Kvh1750Driver(rate).encode(blk.select(keep))
    d = Kvh1750Driver(rate)
    got = ImuBlock.concat([d.feed(raw[:5000]), d.feed(raw[5000:])])
    assert d.stats.gaps == 6
    np.testing.assert_allclose(got.t_s, blk.t_s[keep], atol=1e-9)
    assert np.all(np.diff(got.t_s) > 0)


def test_format_b_timestamp_rollover_unwrapped():
    t0 = 4294.9  # just before the uint32 µs counter wraps at 4294.967296 s
    blk = random_block(200, 1000.0, t0=t0)
    d = Kvh1750Driver(1000.0, {"format": "B"})
    got = d.feed(Kvh1750Driver(1000.0, {"format": "B"}).encode(blk))
    np.testing.assert_allclose(got.t_s, blk.t_s, atol=1e-6)
    assert np.all(np.diff(got.t_s) > 0)


def test_duplicate_frame_rejected():
    f0, f1 = frame_a((0, 0, 0), (0, 0, -1), seq=7), frame_a((0, 0, 0), (0, 0, -1), seq=8)
    d = Kvh1750Driver(100.0)
    blk = d.feed(f0 + f0 + f1)
    assert len(blk) == 2 and d.stats.rejects == {"duplicate": 1} and d.stats.gaps == 0


def test_format_b_reset_backwards_costs_one_frame():
    d = Kvh1750Driver(100.0, {"format": "B"})
    frames = [
        frame_b((0, 0, 0), (0, 0, -1), us, seq=i) for i, us in enumerate([5_000_000, 5_010_000, 10, 10_010])
    ]
    blk = d.feed(b"".join(frames))
    assert d.stats.rejects == {"time_order": 1}
    np.testing.assert_allclose(blk.t_s, [5.0, 5.01, 5.02])


# --- resync ------------------------------------------------------------------------
def test_bit_flip_rejected_by_crc_and_neighbours_kept():
    raw = bytearray(Kvh1750Driver(100.0).encode(random_block(10, 100.0)))
    raw[5 * 36 + 10] ^= 0x10
    d = Kvh1750Driver(100.0)
    blk = d.feed(bytes(raw))
    assert len(blk) == 9 and d.stats.rejects == {"crc": 1} and d.stats.gaps == 1
    assert d.stats.bytes_skipped == 36


def test_valid_frame_overlapping_false_header_is_found():
    good = frame_a((0.1, 0.2, 0.3), (0, 0, -1), seq=1)
    d = Kvh1750Driver(100.0)
    blk = d.feed(bytes.fromhex("FE81FF55") + good)  # false header 4 bytes before the real one
    assert len(blk) == 1 and d.stats.rejects == {"crc": 1} and d.stats.bytes_skipped == 4


def test_header_inside_accepted_frame_ignored():
    # a payload holding the header bytes must not produce a crc reject
    lex = FrameLexer(b"\xab\xcd", 12, CRC16_CCITT_FALSE)
    body = b"\xab\xcd\x01\xab\xcd\x02\x03\x04\x05\x06"
    frame = body + CRC16_CCITT_FALSE.calc(body).to_bytes(2, "big")
    scan = lex.push(frame * 40)
    assert scan.frames.shape == (40, 12) and scan.crc_rejects == 0 and scan.bytes_skipped == 0
    assert python_scan(frame * 3, b"\xab\xcd", 12, CRC16_CCITT_FALSE.calc, 2)[:2] == ([frame] * 3, 0)


def test_feed_never_raises_on_wrong_type():
    d = Kvh1750Driver(100.0)
    assert len(d.feed("not bytes")) == 0  # type: ignore[arg-type]
    assert len(d.feed(frame_a((0, 0, 0), (0, 0, -1)))) == 1


# --- options and registry ----------------------------------------------------------
@pytest.mark.parametrize("opts", [{"format": "C"}, {"gyro_output": "angle"}, {"gyro_unit": "grad"}])
def test_bad_options_raise_at_construction(opts):
    with pytest.raises(ValueError):
        Kvh1750Driver(100.0, opts)


def test_entry_points_load_every_driver():
    assert {"kvh1750", "fog100", "can-imu", "csv"} <= set(available_drivers())
    expected = {"kvh1750": Kvh1750Driver, "fog100": Fog100Driver, "can-imu": CanImuDriver, "csv": CsvDriver}
    for name, cls in expected.items():
        assert load_driver(name) is cls
        d = make_driver(name, 100.0, {})
        assert isinstance(d, cls) and d.rate_hz == 100.0 and d.name == name
    d = make_driver("kvh1750", 250.0, {"format": "b", "port": "/dev/ttyUSB0"})  # unknown keys ignored
    assert d.format == "B"
