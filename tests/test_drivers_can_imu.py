"""CAN IMU driver: default DBC, quantisation, pairing by counter, custom DBCs."""

from __future__ import annotations

import itertools

import can
import cantools
import numpy as np
import pytest

from gyroservice.drivers import make_driver
from gyroservice.samples import ImuBlock
from gyroservice_drivers.can_imu import DEFAULT_DBC, CanImuDriver


def random_block(n, rate_hz, seed=0) -> ImuBlock:
    rng = np.random.default_rng(seed)
    accel = rng.normal(0, 3, (n, 3)) + [0, 0, -9.81]
    return ImuBlock.from_arrays(np.arange(n) / rate_hz, rng.normal(0, 0.3, (n, 3)), accel)


def test_default_dbc_is_shipped_and_loaded():
    assert DEFAULT_DBC.is_file() and DEFAULT_DBC.name == "can-imu.dbc"
    d = make_driver("can-imu", 100.0, {})
    assert [m.name for m in d.messages] == ["IMU_X", "IMU_Y", "IMU_Z"] and d.counter_bits == 8


def test_known_frames_decode():
    db = cantools.database.load_file(str(DEFAULT_DBC))
    msgs = []
    for ax, (g, a) in zip("XYZ", [(1e-3, 0.5), (-7.292e-5, -0.25), (2.0, -9.80665)], strict=False):
        m = db.get_message_by_name(f"IMU_{ax}")
        msgs.append(
            can.Message(
                arbitration_id=m.frame_id,
                is_extended_id=False,
                data=m.encode({"Counter": 9, f"Gyro{ax}": g, f"Accel{ax}": a}),
            )
        )
    assert msgs[0].arbitration_id == 0x310 and len(msgs[0].data) == 8
    d = CanImuDriver(100.0)
    blk = d.feed_can(msgs)
    np.testing.assert_allclose(blk.gyro_rad_s[0], [1e-3, -7.292e-5, 2.0], atol=5e-10)
    np.testing.assert_allclose(blk.accel_mps2[0], [0.5, -0.25, -9.80665], atol=5e-6)
    assert blk.t_s[0] == pytest.approx(0.09) and d.stats.frames_ok == 3


def test_round_trip_quantisation():
    blk = random_block(600, 200.0)
    msgs = CanImuDriver(200.0).encode_can(blk)
    assert len(msgs) == 1800 and all(isinstance(m, can.Message) and m.dlc == 8 for m in msgs)
    d = CanImuDriver(200.0)
    got = d.feed_can(msgs)
    assert len(got) == 600 and d.stats.gaps == 0  # counter wrapped twice
    np.testing.assert_allclose(got.gyro_rad_s, blk.gyro_rad_s, rtol=0, atol=0.5e-9 + 1e-15)
    np.testing.assert_allclose(got.accel_mps2, blk.accel_mps2, rtol=0, atol=0.5e-5 + 1e-12)
    np.testing.assert_allclose(got.t_s, blk.t_s, atol=1e-12)


def test_split_anywhere():
    msgs = CanImuDriver(100.0).encode_can(random_block(50, 100.0))
    d = CanImuDriver(100.0)
    cuts = [0, 1, 2, 7, 8, 50, 51, 52, 149, 150]
    got = ImuBlock.concat([d.feed_can(msgs[a:b]) for a, b in itertools.pairwise(cuts)])
    assert len(got) == 50 and d.stats.frames_rejected == 0


def test_lost_frame_makes_sample_unpaired_and_counts_gap():
    msgs = CanImuDriver(100.0).encode_can(random_block(10, 100.0))
    del msgs[3 * 4 + 1]  # sample 4 loses its Y frame
    d = CanImuDriver(100.0)
    got = d.feed_can(msgs)
    assert len(got) == 9 and d.stats.rejects == {"unpaired": 2} and d.stats.gaps == 1
    assert d.stats.frames_ok == 27
    np.testing.assert_allclose(got.t_s, np.delete(np.arange(10) / 100, 4))


def test_foreign_short_and_duplicate_frames():
    msgs = CanImuDriver(100.0).encode_can(random_block(3, 100.0))
    foreign = can.Message(arbitration_id=0x7FF, data=b"\x00" * 8, is_extended_id=False)
    ext_same_id = can.Message(arbitration_id=0x310, data=b"\x00" * 8, is_extended_id=True)
    short = can.Message(arbitration_id=0x310, data=b"\x01\x02", is_extended_id=False)
    stream = [foreign, ext_same_id, short] + msgs[:3] + msgs[:3] + msgs[3:]
    d = CanImuDriver(100.0)
    got = d.feed_can(stream)
    assert len(got) == 3
    assert d.stats.flags["foreign_id"] == 2
    assert d.stats.rejects == {"undecodable": 1, "duplicate": 3}
    assert d.stats.frames_ok + d.stats.frames_rejected == len(stream) - 2


def test_out_of_range_signal_rejects_frame():
    d = CanImuDriver(100.0, {"max_gyro_rad_s": 1.0})
    blk = ImuBlock.from_arrays([0.0, 0.01], [[1.5, 0, 0], [0, 0, 0]], np.zeros((2, 3)))
    got = d.feed_can(CanImuDriver(100.0).encode_can(blk))
    assert len(got) == 1 and d.stats.rejects == {"out_of_range": 1, "unpaired": 2}


FLOAT_DBC = """VERSION ""

NS_ :

BS_:

BU_: FOG

BO_ 2566914304 FOG_Gyro: 16 FOG
 SG_ Seq : 7|16@0+ (1,0) [0|65535] "" Vector__XXX
 SG_ Wx : 23|32@0- (1,0) [0|0] "rad/s" Vector__XXX
 SG_ Wy : 55|32@0- (1,0) [0|0] "rad/s" Vector__XXX
 SG_ Wz : 87|32@0- (1,0) [0|0] "rad/s" Vector__XXX

BO_ 2566914305 FOG_Accel: 16 FOG
 SG_ Seq : 7|16@0+ (1,0) [0|65535] "" Vector__XXX
 SG_ Fx : 23|32@0- (1,0) [0|0] "m/s^2" Vector__XXX
 SG_ Fy : 55|32@0- (1,0) [0|0] "m/s^2" Vector__XXX
 SG_ Fz : 87|32@0- (1,0) [0|0] "m/s^2" Vector__XXX

SIG_VALTYPE_ 2566914304 Wx : 1;
SIG_VALTYPE_ 2566914304 Wy : 1;
SIG_VALTYPE_ 2566914304 Wz : 1;
SIG_VALTYPE_ 2566914305 Fx : 1;
SIG_VALTYPE_ 2566914305 Fy : 1;
SIG_VALTYPE_ 2566914305 Fz : 1;
"""


@pytest.fixture
def float_opts(tmp_path):
    p = tmp_path / "fog.dbc"
    p.write_text(FLOAT_DBC)
    return {
        "dbc": str(p),
        "counter_signal": "Seq",
        "gyro_signals": ["Wx", "Wy", "Wz"],
        "accel_signals": ["Fx", "Fy", "Fz"],
    }


def test_custom_float_big_endian_fd_dbc(float_opts):
    blk = random_block(300, 100.0, seed=3)
    msgs = CanImuDriver(100.0, float_opts).encode_can(blk)
    assert len(msgs) == 600 and msgs[0].is_extended_id and msgs[0].is_fd and len(msgs[0].data) == 16
    d = CanImuDriver(100.0, float_opts)
    assert all(dec.__name__ == "<lambda>" for dec in d._decoders.values())  # cantools path
    got = d.feed_can(msgs)
    assert len(got) == 300
    np.testing.assert_array_equal(got.gyro_rad_s, blk.gyro_rad_s.astype(np.float32))
    nan_blk = ImuBlock.from_arrays([0.0, 0.01], [[np.nan, 0, 0], [0, 0, 0]], np.zeros((2, 3)))
    d2 = CanImuDriver(100.0, float_opts)
    assert len(d2.feed_can(CanImuDriver(100.0, float_opts).encode_can(nan_blk))) == 1
    assert d2.stats.rejects == {"nonfinite": 1, "unpaired": 1}


def test_fast_decoder_matches_cantools():
    d = CanImuDriver(100.0)
    rng = np.random.default_rng(7)
    for m in d.messages:
        for _ in range(200):
            data = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
            fast, ref = d._decoders[m.name](data), m.decode(data, decode_choices=False)
            assert fast.keys() == ref.keys()
            for k in ref:
                assert fast[k] == pytest.approx(ref[k], rel=1e-12, abs=1e-15)


def test_bad_options_raise(tmp_path):
    with pytest.raises(ValueError):
        CanImuDriver(100.0, {"gyro_signals": ["GyroX", "GyroY"]})
    with pytest.raises(ValueError):
        CanImuDriver(100.0, {"accel_signals": ["AccelX", "AccelY", "Nope"]})
    with pytest.raises(OSError):  # the file is not there
        CanImuDriver(100.0, {"dbc": str(tmp_path / "missing.dbc")})
