"""NMEA 2000 aiding decoder (gyroservice.aiding.n2k), byte level.

Two independent sources of truth: canboat's own test frames (canboatjs test/pgns/*.js,
decoded there by canboat; the expected values are copied below with their frames), and
the PyPI ``nmea2000`` package's encoder (canboat's field tables, not ours) for round trips
through values we choose."""

from __future__ import annotations

import math

import can
import pytest

from gyroservice.aiding.n2k import N2kAidingDecoder
from gyroservice.aiding.records import Position, SpeedCourse, WaterSpeed
from gyroservice.wire.nmea2000_aiding import FAST_PACKET_TIMEOUT_S, can_filters


def msg(can_id: int, hexdata: str, t: float = 0.0) -> can.Message:
    return can.Message(
        arbitration_id=can_id,
        data=bytes.fromhex(hexdata.replace(",", "").replace(" ", "")),
        is_extended_id=True,
        timestamp=t,
    )


def canboat_actisense(line: str) -> can.Message:
    """A canboat 'actisense' text line (time,prio,pgn,src,dst,len,bytes...) as one frame."""
    f = line.split(",")
    prio, pgn, src = int(f[1]), int(f[2]), int(f[3])
    return msg(prio << 26 | pgn << 8 | src, "".join(f[6:]))


# canboatjs test/pgns/129029.js: the 7 frames of one fast packet (candump "format 0")
GNSS_FRAMES = [
    "C0 2B 7E 9A 47 70 F8 2F",
    "C1 26 00 0C D1 EF 45 98",
    "C2 E5 05 00 7E C2 94 03",
    "C3 A8 29 F6 C0 B6 77 02",
    "C4 00 00 00 00 23 FC 0A",
    "C5 5A 00 A0 00 EE F3 FF",
    "C6 FF 00 FF FF FF FF FF",
]
GNSS_ID = 0x0DF80523


def test_canboat_cog_sog():
    # canboatjs 129026.js: COG 2.0961 rad, SOG 2.46 m/s, reference True
    d = N2kAidingDecoder()
    [r] = d.decode(
        canboat_actisense("2017-04-15T14:57:58.468Z,2,129026,3,255,8,ff,fc,e1,51,f6,00,ff,ff"), 12.5
    )
    assert isinstance(r, SpeedCourse)
    assert r == SpeedCourse(12.5, pytest.approx(2.46), pytest.approx(2.0961), "n2k:129026")


def test_canboat_position_rapid_and_not_available():
    d = N2kAidingDecoder()
    [r] = d.decode(
        canboat_actisense("2017-04-15T14:57:58.468Z,2,129025,3,255,8,82,9f,49,17,43,83,6c,d2"), 1.0
    )
    assert isinstance(r, Position) and r.height_m is None
    assert math.degrees(r.latitude_rad) == pytest.approx(39.070093, abs=1e-7)
    assert math.degrees(r.longitude_rad) == pytest.approx(-76.4640445, abs=1e-7)
    # the second sample: canboat decodes both as null (0x7FFFFFFE: "error")
    assert (
        d.decode(canboat_actisense("2023-07-22T15:58:03.514Z,2,129025,5,255,8,fe,ff,ff,7f,fe,ff,ff,7f"), 2.0)
        == []
    )
    assert d.rejects == {"129025:position_not_available": 1}


def test_canboat_speed_through_water():
    d = N2kAidingDecoder()
    [r] = d.decode(
        canboat_actisense("2017-04-15T14:57:58.469Z,2,128259,35,255,8,14,00,00,ff,ff,00,ff,ff"), 3.0
    )
    assert r == WaterSpeed(3.0, 0.0, "n2k:128259")


def test_canboat_gnss_fast_packet():
    # canboatjs: lat 42.4913166, lon -70.8850733, altitude 41.4 m, DGNSS fix
    d = N2kAidingDecoder()
    out = [d.decode(msg(GNSS_ID, f), 7.0) for f in GNSS_FRAMES]
    assert out[:-1] == [[]] * 6
    [r] = out[-1]
    assert r.source == "n2k:129029" and r.t_s == 7.0
    assert math.degrees(r.latitude_rad) == pytest.approx(42.4913166, abs=1e-7)
    assert math.degrees(r.longitude_rad) == pytest.approx(-70.8850733, abs=1e-7)
    assert r.height_m == pytest.approx(41.4, abs=1e-6)
    assert not d.rejects


def test_canboat_gnss_single_payload_altitude_na():
    # canboatjs' first 129029 sample (reassembled payload, altitude n/a): re-fragmented
    payload = bytes.fromhex(
        "9b7743 36f61c20 002ecf33600c6c05 ff49105dae7363f5 ffffffffffffff7f23fc124100ff7fffffff7f00".replace(
            " ", ""
        )
    )
    assert len(payload) == 43
    d = N2kAidingDecoder()
    frames = fragment(payload, seq=2)
    recs = [r for f in frames for r in d.decode(msg(0x0DF80503, f.hex()), 0.0)]
    [r] = recs
    assert math.degrees(r.latitude_rad) == pytest.approx(39.0700875, abs=1e-7)
    assert math.degrees(r.longitude_rad) == pytest.approx(-76.4640319, abs=1e-7)
    assert r.height_m is None


def fragment(payload: bytes, seq: int) -> list[bytes]:
    out = [bytes([seq << 5, len(payload)]) + payload[:6]]
    rest = payload[6:]
    for i in range(0, len(rest), 7):
        chunk = rest[i : i + 7]
        out.append(bytes([seq << 5 | (1 + i // 7)]) + chunk + b"\xff" * (7 - len(chunk)))
    return out


def test_fast_packet_out_of_order_interleaved_sources():
    d = N2kAidingDecoder()
    a = [msg(GNSS_ID, f) for f in GNSS_FRAMES]
    b = [msg(GNSS_ID - 0x23 + 0x10, f) for f in GNSS_FRAMES]  # the same message from source 0x10
    order = [a[0], b[0], a[2], a[1], b[1], b[2], b[3], a[3], a[4], a[6], b[4], a[5], b[5], b[6]]
    recs = [r for m in order for r in d.decode(m, 0.0)]
    assert len(recs) == 2 and recs[0] == recs[1]
    assert not d.rejects


def test_fast_packet_lost_frame_and_orphans_counted():
    d = N2kAidingDecoder()
    frames = [msg(GNSS_ID, f) for f in GNSS_FRAMES]
    for m in frames[:3] + frames[4:]:  # frame 3 lost
        assert d.decode(m, 0.0) == []
    # the next message (sequence 7) abandons the incomplete one
    nxt = [msg(GNSS_ID, "E" + f[1:]) for f in GNSS_FRAMES]
    recs = [r for m in nxt for r in d.decode(m, 0.0)]
    assert len(recs) == 1
    assert d.rejects == {"129029:fast_packet_incomplete": 1}
    assert d.decode(frames[2], 0.0) == []  # a continuation without its frame 0
    assert d.rejects["129029:fast_packet_orphan"] == 1


def test_fast_packet_timeout():
    d = N2kAidingDecoder()
    frames = [msg(GNSS_ID, f, t=100.0) for f in GNSS_FRAMES]
    late = msg(GNSS_ID, GNSS_FRAMES[-1], t=100.0 + FAST_PACKET_TIMEOUT_S + 0.1)
    for m in frames[:-1]:
        d.decode(m, 0.0)
    assert d.decode(late, 0.0) == []
    assert d.rejects == {"129029:fast_packet_incomplete": 1, "129029:fast_packet_orphan": 1}


@pytest.mark.parametrize(
    "ref, reason",
    [(1, "129026:cog_magnetic"), (2, "129026:cog_reference_unknown"), (3, "129026:cog_reference_unknown")],
)
def test_cog_not_true_refused(ref, reason):
    d = N2kAidingDecoder()
    data = (
        bytes([0x01, 0xFC | ref]) + (12000).to_bytes(2, "little") + (300).to_bytes(2, "little") + b"\xff\xff"
    )
    assert d.decode(msg(0x09F80203, data.hex()), 0.0) == []
    assert d.rejects == {reason: 1}


@pytest.mark.parametrize(
    "cog, sog, reason",
    [
        (0xFFFF, 300, "cog_not_available"),
        (0xFFFE, 300, "cog_not_available"),
        (12000, 0xFFFF, "sog_not_available"),
        (63000, 10, "out_of_range_cog"),
        (12000, 5145, "out_of_range_sog"),  # 51.45 m/s: over 100 kn
    ],
)
def test_cog_sog_unusable(cog, sog, reason):
    d = N2kAidingDecoder()
    data = b"\x01\xfc" + cog.to_bytes(2, "little") + sog.to_bytes(2, "little") + b"\xff\xff"
    assert d.decode(msg(0x09F80203, data.hex()), 0.0) == []
    assert d.rejects == {f"129026:{reason}": 1}


def test_bad_frames_counted_never_raised():
    d = N2kAidingDecoder()
    std = can.Message(arbitration_id=0x123, data=b"\x00" * 8, is_extended_id=False)
    err = can.Message(arbitration_id=0x09F80203, is_error_frame=True, is_extended_id=True)
    short = msg(0x09F80203, "01fc10")
    other = msg(0x09F11223, "012B54FF7FFF7FFC")  # 127250
    bad_len = msg(GNSS_ID, "C0 FF 00 00 00 00 00 00")  # 255 bytes: over the fast-packet maximum
    empty = msg(GNSS_ID, "")
    for m in (std, err, short, other, bad_len, empty):
        assert d.decode(m, 0.0) == []
    assert d.rejects == {
        "not_n2k": 2,
        "129026:short_frame": 1,
        "other_pgn": 1,
        "129029:fast_packet_bad_length": 1,
        "129029:short_frame": 1,
    }
    assert d.frames == 6 and d.records == 0


def test_gnss_method_no_fix_and_dead_reckoning_refused():
    d = N2kAidingDecoder()
    base = bytearray(bytes.fromhex("".join(f.replace(" ", "")[2:] for f in GNSS_FRAMES))[1:44])
    for method, reason in ((0, "no_fix"), (6, "not_gnss_fix"), (8, "not_gnss_fix")):
        p = bytearray(base)
        p[31] = (p[31] & 0x0F) | method << 4
        for f in fragment(bytes(p), seq=1):
            assert d.decode(msg(GNSS_ID, f.hex()), 0.0) == []
        assert d.rejects[f"129029:{reason}"] >= 1


def test_can_filters_pass_only_aiding_pgns():
    bus = can.Bus(
        interface="virtual", channel="aid-filter-test", receive_own_messages=True, can_filters=can_filters()
    )
    try:
        bus.send(msg(0x09F11223, "012B54FF7FFF7FFC"))  # 127250: filtered out
        bus.send(msg(0x09F80203, "fffce151f600ffff"))  # 129026
        bus.send(msg(0x1DF50311, "140000ffff00ffff"))  # 128259, priority 7
        got = []
        while (m := bus.recv(timeout=0.05)) is not None:
            got.append(m.arbitration_id)
    finally:
        bus.shutdown()
    assert got == [0x09F80203, 0x1DF50311]


# ---------------------------------------------------------------- the independent encoder
nmea2000 = pytest.importorskip("nmea2000")


def _encode(template_line, values: dict) -> list[can.Message]:
    from nmea2000 import NMEA2000Decoder
    from nmea2000.encoder import create_encoder

    dec = NMEA2000Decoder()
    m = None
    for line in template_line:
        m = dec.decode(line) or m
    for f in m.fields:
        if f.id in values:
            f.value = values[f.id]
            f.raw_value = values[f.id]
    return create_encoder("python_can").encode(m)


@pytest.mark.parametrize("cog, sog", [(0.0, 0.0), (1.2345, 5.12), (6.2831, 20.57), (3.1416, 0.01)])
def test_encoder_round_trip_cog_sog(cog, sog):
    frames = _encode(["(1700000000.000000) can0 09F80203#FFFCE151F600FFFF"], {"cog": cog, "sog": sog})
    [r] = N2kAidingDecoder().decode(frames[0], 0.0)
    assert r.sog_mps == pytest.approx(sog, abs=0.005)
    assert r.cog_rad == pytest.approx(cog % (2 * math.pi), abs=5e-5)


@pytest.mark.parametrize(
    "lat, lon, alt",
    [
        (42.4913166, -70.8850733, 41.4),
        (-33.8688197, 151.2092955, -12.25),
        (0.0, 179.9999999, 0.0),
        (78.2232, 15.6267, 1234.5),
    ],
)
def test_encoder_round_trip_gnss(lat, lon, alt):
    template = [f"can0  0DF80523   [8]  {f}" for f in GNSS_FRAMES]
    frames = _encode(template, {"latitude": lat, "longitude": lon, "altitude": alt})
    assert len(frames) > 1  # a fast packet
    d = N2kAidingDecoder()
    recs = [r for f in frames for r in d.decode(f, 0.0)]
    [r] = recs
    assert math.degrees(r.latitude_rad) == pytest.approx(lat, abs=1e-9)
    assert math.degrees(r.longitude_rad) == pytest.approx(lon, abs=1e-9)
    assert r.height_m == pytest.approx(alt, abs=1e-5)


@pytest.mark.parametrize("stw", [0.0, 3.21, 12.5])
def test_encoder_round_trip_speed(stw):
    frames = _encode(["(1700000000.000000) can0 09F50323#140000FFFF00FFFF"], {"speedWaterReferenced": stw})
    [r] = N2kAidingDecoder().decode(frames[0], 0.0)
    assert r.stw_mps == pytest.approx(stw, abs=0.005)
