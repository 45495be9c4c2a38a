"""FOG100 driver (assumed frame layout): hand-built frame, option round trips, counters."""

from __future__ import annotations

import itertools
import struct

import numpy as np
import pytest
from crccheck.crc import Crc16CcittFalse, Crc32Mpeg2

from gyroservice.drivers import make_driver
from gyroservice.samples import ImuBlock
from gyroservice_drivers.fog100 import Fog100Driver


def random_block(n, rate_hz, seed=0, t0=0.0) -> ImuBlock:
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate_hz
    return ImuBlock.from_arrays(t, rng.normal(0, 0.3, (n, 3)), rng.normal(0, 3, (n, 3)) + [0, 0, -9.81])


def fog_frame(seq, time_us, gyro_counts, accel_counts, status=0x77) -> bytes:
    body = struct.pack(">2BHI3i3iB", 0xAA, 0x55, seq, time_us, *gyro_counts, *accel_counts, status)
    return body + struct.pack(">H", Crc16CcittFalse.calc(body))


def test_known_default_frame_decodes():
    frame = fog_frame(7, 2_000_000, (72_921, -1_000_000_000, 5), (0, 1_000_000, -9_806_650))
    assert len(frame) == 35 == Fog100Driver(100.0).frame_length
    d = Fog100Driver(100.0)
    blk = d.feed(frame)
    assert len(blk) == 1
    np.testing.assert_allclose(blk.gyro_rad_s[0], [7.2921e-5, -1.0, 5e-9], rtol=1e-12)
    np.testing.assert_allclose(blk.accel_mps2[0], [0.0, 1.0, -9.80665], rtol=1e-12)
    assert blk.t_s[0] == pytest.approx(2.0) and blk.valid[0]


def test_known_little_endian_float_crc32_frame():
    opts = {"byteorder": "little", "value_type": "float32", "crc": "crc32", "sync": "A5 5A 01"}
    body = struct.pack("<3BHI3f3fB", 0xA5, 0x5A, 0x01, 1, 10, 0.25, -0.5, 1e-4, 0.0, 0.0, -9.75, 0x77)
    frame = body + struct.pack("<I", Crc32Mpeg2.calc(body))
    d = Fog100Driver(100.0, opts)
    assert d.frame_length == len(frame) == 38
    blk = d.feed(frame)
    np.testing.assert_allclose(blk.gyro_rad_s[0], np.float32([0.25, -0.5, 1e-4]))
    np.testing.assert_allclose(blk.accel_mps2[0], [0, 0, -9.75])
    assert blk.t_s[0] == pytest.approx(1e-5)


OPTION_SETS = [
    {"byteorder": bo, "value_type": vt, "crc": crc}
    for bo, vt, crc in itertools.product(["big", "little"], ["int32", "float32"], ["crc16", "crc32"])
] + [{"sync": [0xEB, 0x90], "gyro_lsb": 2e-9, "accel_lsb": 5e-6}, {"sync": "5AA5C3", "status_ok_mask": 0x07}]


@pytest.mark.parametrize("opts", OPTION_SETS)
def test_round_trip_option_sets(opts):
    blk = random_block(400, 200.0, seed=4)
    blk = ImuBlock(blk.t_s, blk.gyro_rad_s, blk.accel_mps2, np.arange(400) % 7 != 3)
    raw = Fog100Driver(200.0, opts).encode(blk)
    d = make_driver("fog100", 200.0, opts)
    got = d.feed(raw)
    assert len(got) == 400 and d.stats.frames_ok == 400 and d.stats.frames_rejected == 0
    if opts.get("value_type") == "float32":
        tol = dict(rtol=1e-7, atol=0)
    else:
        tol = dict(rtol=0, atol=0.51 * float(opts.get("gyro_lsb", 1e-9)))
    np.testing.assert_allclose(got.gyro_rad_s, blk.gyro_rad_s, **tol)
    atol_a = 0 if opts.get("value_type") == "float32" else 0.51 * float(opts.get("accel_lsb", 1e-6))
    np.testing.assert_allclose(got.accel_mps2, blk.accel_mps2, rtol=1e-7, atol=atol_a)
    np.testing.assert_allclose(got.t_s, blk.t_s, atol=1e-6)
    np.testing.assert_array_equal(got.valid, blk.valid)
    assert d.stats.flags["status_invalid"] == (~blk.valid).sum()


def test_default_round_trip_is_exact_at_lsb_multiples():
    k = np.arange(-50, 50)
    blk = ImuBlock.from_arrays(
        np.arange(100) / 100.0, np.c_[k, -k, 3 * k] * 1e-9 * 1e6, np.c_[k, k, -k] * 1e-3
    )
    got = Fog100Driver(100.0).feed(Fog100Driver(100.0).encode(blk))
    np.testing.assert_allclose(got.gyro_rad_s, blk.gyro_rad_s, rtol=1e-12)
    np.testing.assert_allclose(got.accel_mps2, blk.accel_mps2, rtol=1e-12)


def test_int32_encode_saturates_and_nan_cannot_pass():
    blk = ImuBlock.from_arrays([0.0, 0.01], [[5.0, np.nan, -5.0], [0, 0, 0]], [[0, 0, -9.8]] * 2)
    got = Fog100Driver(100.0).feed(Fog100Driver(100.0).encode(blk))
    np.testing.assert_allclose(got.gyro_rad_s[0], [2.147483647, 0.0, -2.147483648])


def test_float32_nan_and_huge_rejected():
    opts = {"value_type": "float32"}
    gyro = [[np.nan, 0, 0], [0, 0, 0], [99.0, 0, 0], [0, 0, 0]]
    blk = ImuBlock.from_arrays(np.arange(4) / 100, gyro, np.zeros((4, 3)))
    d = Fog100Driver(100.0, opts)
    got = d.feed(Fog100Driver(100.0, opts).encode(blk))
    assert len(got) == 2 and d.stats.rejects == {"nonfinite": 1, "out_of_range": 1}


def test_counter_wrap_gaps_and_split_feeding():
    rate = 1000.0
    blk = random_block(70_000, rate, seed=5)  # 16-bit counter wraps once
    keep = np.ones(len(blk), bool)
    keep[[10, 11, 65_535, 65_536, 69_000]] = False
    raw = Fog100Driver(rate).encode(blk.select(keep))
    d = Fog100Driver(rate)
    step = 35 * 997 + 13  # not a frame multiple
    got = ImuBlock.concat([d.feed(raw[i : i + step]) for i in range(0, len(raw), step)])
    assert d.stats.gaps == 5 and len(got) == keep.sum()
    np.testing.assert_allclose(got.t_s, blk.t_s[keep], atol=1e-6)


def test_timestamp_rollover_and_reset():
    blk = random_block(100, 100.0, t0=4294.5)
    d = Fog100Driver(100.0)
    got = d.feed(Fog100Driver(100.0).encode(blk))
    assert np.all(np.diff(got.t_s) > 0) and got.t_s[-1] == pytest.approx(4294.5 + 0.99, abs=1e-6)
    d2 = Fog100Driver(100.0)
    back = fog_frame(2, 1_000, (0, 0, 0), (0, 0, 0))
    d2.feed(
        fog_frame(0, 9_000_000, (0, 0, 0), (0, 0, 0)) + fog_frame(1, 9_010_000, (0, 0, 0), (0, 0, 0)) + back
    )
    assert d2.stats.rejects == {"time_order": 1}


def test_crc16_bit_flip_and_resync():
    raw = bytearray(Fog100Driver(100.0).encode(random_block(20, 100.0)))
    raw[35 * 3 + 20] ^= 0x01
    d = Fog100Driver(100.0)
    got = d.feed(b"\xaa\x55\x00" + bytes(raw))
    assert len(got) == 19 and d.stats.rejects["crc"] >= 2 and d.stats.gaps == 1


@pytest.mark.parametrize(
    "opts", [{"byteorder": "middle"}, {"value_type": "int16"}, {"crc": "md5"}, {"sync": ""}, {"gyro_lsb": 0}]
)
def test_bad_options_raise(opts):
    with pytest.raises(ValueError):
        Fog100Driver(100.0, opts)


def test_option_aliases():
    d = Fog100Driver(100.0, {"endianness": "little", "gyro_lsb_rad_s": 2e-9, "accel_lsb_mps2": 3e-6})
    assert (d.byteorder, d.gyro_lsb, d.accel_lsb) == ("little", 2e-9, 3e-6)
    with pytest.raises(ValueError):
        Fog100Driver(100.0, {"endianness": "little", "byteorder": "big"})
