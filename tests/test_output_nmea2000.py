"""NMEA 2000 encoders: protocols.md test vectors, cross-check with the independent
``nmea2000`` package (canboat's database), edge cases, NAME packing."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gyroservice.state import DaemonState
from gyroservice.wire import candump
from gyroservice.wire import nmea2000 as n2k

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

# (candump line, encoder call, decoded values) from /work/shared/reference/protocols.md
VECTORS = [
    (
        "(1700000000.000000) can0 09F11223#012B54FF7FFF7FFC",
        lambda: n2k.encode_vessel_heading(1, 2.1547, 0x23),
        {"heading": 2.1547, "deviation": None, "variation": None, "reference": 0.0},
    ),
    (
        "(1700000000.010000) can0 09F11323#0175C9FFFFFFFFFF",
        lambda: n2k.encode_rate_of_turn(1, -4.3634e-4, 0x23),
        {"rate": -4.3634e-4},
    ),
    (
        "(1700000000.020000) can0 0DF11923#012FF9B401C9FDFF",
        lambda: n2k.encode_attitude(1, math.radians(-10), math.radians(2.5), math.radians(-3.25), 0x23),
        {"yaw": math.radians(-10), "pitch": math.radians(2.5), "roll": math.radians(-3.25)},
    ),
]
LSB = {
    "heading": 1e-4,
    "deviation": 1e-4,
    "variation": 1e-4,
    "reference": 0,
    "rate": 3.125e-8,
    "yaw": 1e-4,
    "pitch": 1e-4,
    "roll": 1e-4,
}


def line_of(frame: n2k.CanFrame, ts: float = 1700000000.0) -> str:
    return candump.format_line(n2k.to_can_message(frame), "can0", ts)


def external_decode(frame: n2k.CanFrame):
    """Decode with a fresh independent decoder; returns (message, {field id: value})."""
    msg = nmea2000_decoder.NMEA2000Decoder().decode(line_of(frame))
    assert msg is not None, f"independent decoder rejected {line_of(frame)}"
    return msg, {f.id: f.value for f in msg.fields}


# --- test vectors ---------------------------------------------------------------------
@pytest.mark.parametrize("line, encode, values", VECTORS)
def test_vector_encode_byte_exact(line, encode, values):
    frame = encode()
    ident, data = line.split()[2].split("#")
    assert f"{frame.arbitration_id:08X}" == ident
    assert frame.data.hex().upper() == data
    assert line_of(frame, float(line[1:18])) == line


@pytest.mark.parametrize("line, encode, values", VECTORS)
def test_vector_decode(line, encode, values):
    msg = candump.parse_line(line)
    hdr = n2k.parse_can_id(msg.arbitration_id)
    assert hdr.source == 0x23 and hdr.destination == 255
    assert hdr.pgn == encode().pgn
    fix = n2k.decode_fix(msg.arbitration_id, bytes(msg.data))
    assert fix is not None and fix.sid == 1
    for key, expected in values.items():
        got = fix.values[key]
        if expected is None:
            assert got is None
        else:
            assert got == pytest.approx(expected, abs=LSB[key] / 2 + 1e-12)


@pytest.mark.parametrize("line, encode, values", VECTORS)
def test_vector_independent_decoder(line, encode, values):
    msg = nmea2000_decoder.NMEA2000Decoder().decode(line)
    fields = {f.id: f.value for f in msg.fields}
    assert msg.PGN == encode().pgn and msg.source == 0x23 and msg.priority == encode().header.priority
    for key, expected in values.items():
        if key == "reference":
            assert fields[key] == "True"
        elif expected is None:
            assert fields[key] is None
        else:
            assert fields[key] == pytest.approx(expected, abs=LSB[key])


# --- identifiers ----------------------------------------------------------------------
def test_can_id_pdu2_and_pdu1():
    assert n2k.can_id(2, 127250, 0x23) == 0x09F11223
    assert n2k.can_id(2, 127250, 0x23, destination=7) == 0x09F11223  # PDU2 ignores destination
    # PDU1: ISO Request to address 0x42 from 0x23, and global address claim
    assert n2k.can_id(6, 59904, 0x23, 0x42) == 0x18EA4223
    assert n2k.can_id(6, 60928, 0x23, 255) == 0x18EEFF23
    assert n2k.parse_can_id(0x18EA4223) == n2k.CanId(6, 59904, 0x23, 0x42)
    assert n2k.parse_can_id(0x09F11223) == n2k.CanId(2, 127250, 0x23, 255)
    with pytest.raises(ValueError):
        n2k.can_id(8, 127250, 1)
    with pytest.raises(ValueError):
        n2k.can_id(6, 59905, 1)  # PDU1 PGN with a non-zero low byte


@given(st.integers(0, 7), st.integers(0, 0x3FFFF), st.integers(0, 255), st.integers(0, 255))
def test_can_id_round_trip(priority, pgn, source, dest):
    if (pgn >> 8) & 0xFF < 240:
        pgn &= 0x3FF00
    hdr = n2k.parse_can_id(n2k.can_id(priority, pgn, source, dest))
    assert (hdr.priority, hdr.pgn, hdr.source) == (priority, pgn, source)
    assert hdr.destination == (dest if (pgn >> 8) & 0xFF < 240 else 255)


def test_to_can_message_is_extended():
    msg = n2k.to_can_message(n2k.encode_vessel_heading(3, 1.0, 9))
    assert isinstance(msg, can.Message) and msg.is_extended_id
    assert msg.arbitration_id == 0x09F11209 and msg.dlc == 8


# --- edge cases against the independent decoder ---------------------------------------
@pytest.mark.parametrize(
    "heading", [0.0, 1e-5, 3.14159, 6.2831, 2 * math.pi - 1e-5, 2 * math.pi, -0.5, 7.0, 100.0]
)
def test_heading_values_decoded_independently(heading):
    frame = n2k.encode_vessel_heading(7, heading, 0x10)
    _, fields = external_decode(frame)
    got = fields["heading"]
    assert 0.0 <= got < 2 * math.pi
    diff = math.remainder(got - heading, 2 * math.pi)
    assert abs(diff) <= 1e-4


def test_heading_never_rounds_up_to_two_pi():
    raw = n2k.encode_heading_raw(2 * math.pi - 1e-6)
    assert raw == 0
    assert n2k.encode_heading_raw(2 * math.pi - 0.6e-4) == 62831
    assert max(n2k.encode_heading_raw(2 * math.pi - k * 1e-7) for k in range(1, 2000)) <= 62831


@pytest.mark.parametrize("value", [None, math.nan, math.inf, -math.inf])
def test_non_finite_is_not_available(value):
    assert n2k.encode_vessel_heading(0, value, 1).data[1:3] == b"\xff\xff"
    assert n2k.encode_rate_of_turn(0, value, 1).data[1:5] == b"\xff\xff\xff\x7f"
    assert n2k.encode_attitude(0, value, value, value, 1).data[1:7] == b"\xff\x7f" * 3
    _, fields = external_decode(n2k.encode_vessel_heading(0, value, 1))
    assert fields["heading"] is None
    _, fields = external_decode(n2k.encode_rate_of_turn(0, value, 1))
    assert fields["rate"] is None
    _, fields = external_decode(n2k.encode_attitude(0, value, value, value, 1))
    assert fields["yaw"] is None and fields["pitch"] is None and fields["roll"] is None


@pytest.mark.parametrize("rate", [-4.3634e-4, -1.0, 1e-7, 0.5, -3.125e-8, 0.0])
def test_rate_decoded_independently(rate):
    _, fields = external_decode(n2k.encode_rate_of_turn(4, rate, 0x10))
    assert fields["rate"] == pytest.approx(rate, abs=3.125e-8)
    assert math.copysign(1, fields["rate"]) == math.copysign(1, rate) or rate == 0.0 or abs(rate) < 3.125e-8


def test_rate_clamped_out_of_band():
    assert n2k.encode_rate_raw(1e6) == n2k.INT32_MAX_VALID
    assert n2k.encode_rate_raw(-1e6) == n2k.INT32_MIN_VALID
    big = n2k.encode_rate_of_turn(0, 1e6, 1).data[1:5]
    assert big == n2k.INT32_MAX_VALID.to_bytes(4, "little")
    assert big != b"\xff\xff\xff\x7f"


@pytest.mark.parametrize("pitch_deg", [85.0, -85.0, 0.0])
@pytest.mark.parametrize("roll_deg", [-179.9, 45.0, 179.9])
def test_attitude_decoded_independently(pitch_deg, roll_deg):
    yaw = math.radians(-170.0)
    frame = n2k.encode_attitude(9, yaw, math.radians(pitch_deg), math.radians(roll_deg), 0x10)
    _, fields = external_decode(frame)
    assert fields["yaw"] == pytest.approx(yaw, abs=1e-4)
    assert fields["pitch"] == pytest.approx(math.radians(pitch_deg), abs=1e-4)
    assert fields["roll"] == pytest.approx(math.radians(roll_deg), abs=1e-4)


def test_attitude_wraps_instead_of_clamping():
    # yaw given as a 0..2pi heading must be wrapped to -pi..pi, not clamped at 3.2764
    frame = n2k.encode_attitude(0, math.radians(350.0), 0.0, 0.0, 1)
    got = n2k.decode_fix(frame.arbitration_id, frame.data).values["yaw"]
    assert got == pytest.approx(math.radians(-10.0), abs=1e-4)
    assert n2k.encode_angle16_raw(1e9, wrap=False) == n2k.INT16_MAX_VALID


@settings(max_examples=200)
@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_heading_any_input_stays_in_valid_band(heading):
    raw = n2k.encode_heading_raw(heading)
    assert 0 <= raw <= 62831
    assert abs(math.remainder(raw * 1e-4 - heading, 2 * math.pi)) <= 0.5e-4 + 1e-9


def test_sid_cycles_0_to_252():
    sid, seen = n2k.SID_MAX, []
    for _ in range(600):
        sid = n2k.next_sid(sid)
        seen.append(sid)
    assert seen[0] == 0 and max(seen) == 252 and seen[253] == 0
    with pytest.raises(ValueError):
        n2k.encode_vessel_heading(256, 1.0, 1)


# --- NAME / address claim / request ---------------------------------------------------
def test_name_known_value():
    name = n2k.IsoName(
        unique_number=1,
        manufacturer_code=2046,
        device_function=140,
        device_class=60,
        industry_group=4,
        arbitrary_address_capable=True,
    )
    assert name.to_int() == 1 | 2046 << 21 | 140 << 40 | 60 << 49 | 4 << 60 | 1 << 63
    assert name.to_bytes().hex().upper() == "0100C0FF008C78C0"
    frame = n2k.encode_address_claim(name, 0x23)
    assert f"{frame.arbitration_id:08X}" == "18EEFF23"
    msg, fields = external_decode(frame)
    assert msg.PGN == 60928
    assert fields["uniqueNumber"] == 1
    assert fields["deviceFunction"] == "Ownship Attitude"
    assert fields["deviceClass"] == "Navigation"
    assert fields["industryGroup"] == "Marine Industry"
    assert fields["arbitraryAddressCapable"] == "Yes"


@given(
    st.integers(0, 2**21 - 1),
    st.integers(0, 2**11 - 1),
    st.integers(0, 7),
    st.integers(0, 31),
    st.integers(0, 255),
    st.integers(0, 127),
    st.integers(0, 15),
    st.integers(0, 7),
    st.booleans(),
)
def test_name_round_trip(un, mfr, dil, diu, func, cls, sysi, ind, aac):
    name = n2k.IsoName(un, mfr, dil, diu, func, cls, sysi, ind, aac)
    assert n2k.IsoName.from_bytes(name.to_bytes()) == name
    assert n2k.IsoName.from_int(name.to_int()) == name
    assert 0 <= name.to_int() < 2**64


def test_name_rejects_overflow():
    with pytest.raises(ValueError):
        n2k.IsoName(unique_number=2**21)
    with pytest.raises(ValueError):
        n2k.IsoName(unique_number=0, device_class=128)


def test_name_fields_match_independent_decoder():
    name = n2k.IsoName(
        unique_number=0x12345,
        manufacturer_code=273,
        device_instance_lower=5,
        device_instance_upper=17,
        system_instance=9,
    )
    msg = nmea2000_decoder.NMEA2000Decoder().decode(line_of(n2k.encode_address_claim(name, 0x42)))
    fields = {f.id: f.raw_value for f in msg.fields}
    assert fields["uniqueNumber"] == 0x12345
    assert fields["manufacturerCode"] == 273
    assert fields["deviceInstanceLower"] == 5 and fields["deviceInstanceUpper"] == 17
    assert fields["systemInstance"] == 9 and fields["deviceClass"] == 60


def test_decode_address_claim():
    name = n2k.IsoName(unique_number=77)
    frame = n2k.encode_address_claim(name, 12)
    assert n2k.decode_address_claim(*frame) == (12, name)
    assert n2k.decode_address_claim(*n2k.encode_vessel_heading(0, 1.0, 12)) is None


def test_iso_request_round_trip_and_independent_decode():
    frame = n2k.encode_iso_request(60928, source=0x42, destination=0x23)
    assert f"{frame.arbitration_id:08X}" == "18EA2342" and frame.data == bytes([0x00, 0xEE, 0x00])
    req = n2k.decode_iso_request(*frame)
    assert req == n2k.IsoRequest(60928, 0x42, 0x23)
    _, fields = external_decode(frame)
    assert fields["pgn"] == 60928
    assert n2k.decode_iso_request(0x18EA2342, b"\x00\xee") is None  # too short
    assert n2k.decode_iso_request(*n2k.encode_vessel_heading(0, 1.0, 1)) is None


def test_heartbeat_layout_and_independent_decode():
    frame = n2k.encode_heartbeat(15, 0x23, interval_s=60.0, equipment_status=n2k.EQUIPMENT_FAULT)
    assert f"{frame.arbitration_id:08X}" == "1DF01123"
    assert frame.data.hex().upper() == "60EA0FDCFFFFFFFF"
    _, fields = external_decode(frame)
    assert fields["dataTransmitOffset"] == pytest.approx(60.0)
    assert fields["sequenceCounter"] == 15
    assert fields["controller1State"] == "Error Active"
    assert fields["equipmentStatus"] == "Fault"


# --- proprietary status ---------------------------------------------------------------
def test_status_layout():
    frame = n2k.encode_gyro_status(DaemonState.ALIGNING, 42.4, 0.0123, 0x23, sid=7)
    hdr = n2k.parse_can_id(frame.arbitration_id)
    assert hdr.pgn == n2k.PGN_GYRO_STATUS and 65280 <= hdr.pgn <= 65535 and hdr.priority == 6
    # manufacturer code 2046 (0x7FE) | reserved 0b11 << 11 | industry 4 << 13 = 0x9FFE
    assert frame.data.hex().upper() == "FE9F" + "01" + "2A" + "7B00" + "07" + "FF"
    status = n2k.decode_gyro_status(*frame)
    assert status == n2k.GyroStatus(2046, 4, n2k.AlignmentState.ALIGNING, 42, pytest.approx(0.0123), 7)


def test_status_na_and_clamps():
    frame = n2k.encode_gyro_status(None, math.nan, None, 1)
    assert frame.data[2:7] == b"\xff\xff\xff\xff\xff"
    frame = n2k.encode_gyro_status(n2k.AlignmentState.FAULT, 250, 1e3, 1)
    assert frame.data[2] == 4 and frame.data[3] == 100
    assert int.from_bytes(frame.data[4:6], "little") == n2k.UINT16_MAX_VALID
    with pytest.raises(ValueError):
        n2k.encode_gyro_status(DaemonState.ALIGNED, 0, 0, 1, pgn=65279)


def test_status_header_independent_decoder():
    msg, fields = external_decode(n2k.encode_gyro_status(DaemonState.ALIGNED, 100, 0.001, 0x23))
    raw = {f.id: f.raw_value for f in msg.fields}
    assert msg.PGN == n2k.PGN_GYRO_STATUS
    assert raw["manufacturerCode"] == 2046 and fields["manufacturerCode"] is None  # no one's name
    assert raw["industryCode"] == 4
    assert fields["data"][:4] == bytes([2, 100, 10, 0])


def test_alignment_state_of_the_daemon_state():
    codes = {s: n2k.AlignmentState.of(s) for s in DaemonState}
    assert len(set(codes.values())) == len(DaemonState)  # every state has its own code
    assert codes[DaemonState.MOTION] == 3 and codes[DaemonState.DEGRADED] == 6
    assert n2k.AlignmentState.of(None) is None
    assert n2k.AlignmentState.of(n2k.AlignmentState.FAULT) is n2k.AlignmentState.FAULT
    for bad in ("aligned", 3, object()):  # names and numbers are not guessed at
        with pytest.raises(TypeError, match="DaemonState"):
            n2k.AlignmentState.of(bad)
    # an unknown code read back is "not available", not an error
    frame = n2k.encode_gyro_status(None, 0, None, 1)
    data = bytearray(frame.data)
    data[2] = 9
    assert n2k.decode_gyro_status(frame.arbitration_id, bytes(data)).state is None
