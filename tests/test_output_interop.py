"""Interop (R-INTEROP): known-answer frames per PGN, the +-pi / 2pi edges after
rounding, the configurable NAME and its defaults, and the 100 ms send grid.

Known answers come in two kinds, written as canboat's database/pgns/*.yaml samples are
(a frame and the values it must decode to):
* canboat's own samples (recorded from real devices, ``merrimac-2022.raw``): our encoder
  must produce the same bytes for the values canboat decodes from them;
* our frames at the edges, decoded by the independent PyPI ``nmea2000`` (canboat-based)
  decoder and checked against canboat's field ranges (canboat docs/canboat.json:
  127250 Heading 0..6.28318530717959, 127257 Yaw/Pitch/Roll +-3.14159265358979). The
  PyPI decoder does not range-check itself, canboatjs does (it reads null outside).
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from gyroservice.config import Nmea2000Config
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.publisher import (
    Nmea0183Writer,
    Nmea2000Publisher,
    default_unique_number,
    name_from_config,
    poll_delay_s,
)
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire import candump
from gyroservice.wire import nmea2000 as n2k

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

CANBOAT_HEADING_MAX_RAD = 6.28318530717959
CANBOAT_ANGLE_MAX_RAD = 3.14159265358979


def decode(frame: n2k.CanFrame) -> dict:
    line = candump.format_data_line(frame.arbitration_id, bytes(frame.data), "can0", 1700000000.0)
    msg = nmea2000_decoder.NMEA2000Decoder().decode(line)
    assert msg is not None, line
    return {f.id: f.value for f in msg.fields}


def canboat_payload(raw: str) -> bytes:
    """The data bytes of a canboat sample line ``date,prio,pgn,src,dst,len,b0,...``."""
    parts = raw.split(",")
    return bytes(int(b, 16) for b in parts[6 : 6 + int(parts[5])])


# --- canboat's samples: our encoder reproduces their bytes ------------------------------
CANBOAT_SAMPLES = [  # (raw sample, encoder call for the values canboat expects)
    (
        "2023-01-01-00:00:00.000,2,127250,14,255,8,ff,fe,79,ff,7f,76,01,fc",
        lambda: n2k.encode_vessel_heading(0xFF, 3.1230, 14, variation_rad=0.0374),
    ),
    (
        "2023-01-01-00:00:00.000,2,127250,14,255,8,ff,59,7a,ff,7f,76,01,fc",
        lambda: n2k.encode_vessel_heading(0xFF, 3.1321, 14, variation_rad=0.0374),
    ),
    (
        "2023-01-01-00:00:00.000,3,127251,20,255,8,00,8e,2b,00,00,ff,7f,fd",
        lambda: n2k.encode_rate_of_turn(0, 0.00034844, 20),
    ),
    (
        "2023-01-01-00:00:00.000,3,127257,14,255,8,ff,59,7a,51,00,9f,ff,ff",
        lambda: n2k.encode_attitude(0xFF, 3.1321, 0.0081, -0.0097, 14),
    ),
    (
        "2023-01-01-00:00:00.000,3,127257,14,255,8,ff,fe,79,59,00,a8,ff,ff",
        lambda: n2k.encode_attitude(0xFF, 3.1230, 0.0089, -0.0088, 14),
    ),
    (
        "2023-01-01-00:00:00.000,6,60928,29,255,8,58,87,b0,2f,00,82,aa,c0",
        lambda: n2k.encode_address_claim(
            n2k.IsoName(
                unique_number=1083224, manufacturer_code=381, device_function=130, device_class=85, spare=0
            ),
            29,
        ),
    ),
]


@pytest.mark.parametrize(
    "raw, encode", CANBOAT_SAMPLES, ids=lambda v: v.split(",")[2] if isinstance(v, str) else ""
)
def test_canboat_samples_byte_exact(raw, encode):
    frame = encode()
    parts = raw.split(",")
    expected = canboat_payload(raw)
    if parts[2] == "127251":  # canboat's sample carries vendor bytes in the reserved tail
        assert frame.data[:5] == expected[:5]
    else:
        assert frame.data == expected
    hdr = frame.header  # (priorities are the sender's choice: not compared)
    assert (hdr.pgn, hdr.source) == (int(parts[2]), int(parts[3]))


# --- our frames at the edges, with the values they must decode to -----------------------
EDGE_FRAMES = [  # (frame, field, value it must decode to)
    (n2k.encode_attitude(1, math.radians(179.9971), 0.0, 0.0, 35), "yaw", 3.1415),
    (n2k.encode_attitude(1, math.radians(179.9972), 0.0, 0.0, 35), "yaw", 3.1415),  # rounds to 31416
    (n2k.encode_attitude(1, math.radians(179.99999), 0.0, 0.0, 35), "yaw", 3.1415),
    (n2k.encode_attitude(1, math.pi, 0.0, 0.0, 35), "yaw", -3.1415),
    (n2k.encode_attitude(1, -math.pi, 0.0, 0.0, 35), "yaw", -3.1415),
    (n2k.encode_attitude(1, math.radians(-179.9971), 0.0, 0.0, 35), "yaw", -3.1415),
    (n2k.encode_attitude(1, math.radians(180.0029), 0.0, 0.0, 35), "yaw", -3.1415),
    (n2k.encode_attitude(1, math.radians(359.9971), 0.0, 0.0, 35), "yaw", -0.0001),
    (n2k.encode_attitude(1, 0.0, math.pi - 1e-6, -math.pi + 1e-6, 35), "pitch", 3.1415),
    (n2k.encode_attitude(1, 0.0, math.pi - 1e-6, -math.pi + 1e-6, 35), "roll", -3.1415),
    (n2k.encode_vessel_heading(1, math.radians(359.9971), 35), "heading", 6.2831),
    (n2k.encode_vessel_heading(1, 2 * math.pi - 1e-6, 35), "heading", 0.0),
    (n2k.encode_vessel_heading(1, math.radians(179.9971), 35), "heading", 3.1415),
    (n2k.encode_vessel_heading(1, math.radians(180.0029), 35), "heading", 3.1416),
    (n2k.encode_vessel_heading(1, -1e-6, 35), "heading", 0.0),
    (n2k.encode_vessel_heading(1, 0.0, 35, variation_rad=math.pi), "variation", -3.1415),
]


@pytest.mark.parametrize("frame, field, value", EDGE_FRAMES)
def test_edge_frames_decode_independently(frame, field, value):
    got = decode(frame)[field]
    assert got == pytest.approx(value, abs=1e-9)
    lo, hi = (
        (0.0, CANBOAT_HEADING_MAX_RAD)
        if field == "heading"
        else (-CANBOAT_ANGLE_MAX_RAD, CANBOAT_ANGLE_MAX_RAD)
    )
    assert lo <= got <= hi


@settings(max_examples=300)
@given(st.floats(-20.0, 20.0, allow_nan=False))
@example(math.pi - 4e-5)
@example(-math.pi)
@example(3 * math.pi - 1e-5)
def test_any_yaw_stays_in_canboat_range_within_one_lsb(yaw_rad):
    raw = n2k.encode_angle16_raw(yaw_rad)
    assert -CANBOAT_ANGLE_MAX_RAD <= raw * 1e-4 <= CANBOAT_ANGLE_MAX_RAD
    # the same direction: within one LSB (half an LSB of rounding, at +-pi one more)
    assert abs(math.remainder(raw * 1e-4 - yaw_rad, 2 * math.pi)) <= 1e-4 + 1e-9


@settings(max_examples=300)
@given(st.floats(-20.0, 20.0, allow_nan=False))
def test_any_heading_stays_in_canboat_range(heading_rad):
    raw = n2k.encode_heading_raw(heading_rad)
    assert 0.0 <= raw * 1e-4 <= CANBOAT_HEADING_MAX_RAD
    assert abs(math.remainder(raw * 1e-4 - heading_rad, 2 * math.pi)) <= 0.5e-4 + 1e-9


# --- NAME from the config ---------------------------------------------------------------
def n2k_cfg(**fields) -> Nmea2000Config:
    return Nmea2000Config.model_validate(fields)


def test_name_fields_from_config_decode_independently():
    cfg = n2k_cfg(
        device_instance_lower=5,
        device_instance_upper=17,
        system_instance=9,
        unique_number=0x1ABCD,
        manufacturer_code=273,
    )
    frame = n2k.encode_address_claim(name_from_config(cfg), 35)
    line = candump.format_data_line(frame.arbitration_id, frame.data, "can0", 1.0)
    msg = nmea2000_decoder.NMEA2000Decoder().decode(line)
    raw = {f.id: f.raw_value for f in msg.fields}
    assert (raw["deviceInstanceLower"], raw["deviceInstanceUpper"], raw["systemInstance"]) == (5, 17, 9)
    assert raw["uniqueNumber"] == 0x1ABCD and raw["manufacturerCode"] == 273
    assert {f.id: f.value for f in msg.fields}["deviceFunction"] == "Ownship Attitude"


def test_default_name_claims_no_registered_manufacturers_code():
    """The default manufacturer code is in no one's name in canboat's table (we have no
    NMEA-assigned code); a code the table names decodes to that name, so the check can fail."""
    cfg = n2k_cfg()
    assert cfg.manufacturer_code == n2k.DEFAULT_MANUFACTURER_CODE
    fields = decode(n2k.encode_address_claim(name_from_config(cfg), 35))
    assert fields["manufacturerCode"] is None, fields["manufacturerCode"]
    assert fields["uniqueNumber"] == default_unique_number()
    named = decode(n2k.encode_address_claim(name_from_config(n2k_cfg(manufacturer_code=999)), 35))
    assert named["manufacturerCode"] == "Signal K"


def test_two_instances_on_one_machine_claim_different_names():
    a = name_from_config(n2k_cfg())
    b = name_from_config(n2k_cfg(device_instance_lower=1))
    assert a.unique_number == b.unique_number and a.to_int() != b.to_int()


@pytest.mark.parametrize(
    "key, value, limit",
    [
        ("device_instance_lower", 8, "7"),
        ("device_instance_upper", 32, "31"),
        ("system_instance", 16, "15"),
        ("unique_number", 2**21, "2097151"),
        ("manufacturer_code", 2047, "2046"),
        ("device_instance_lower", -1, "7"),
    ],
)
def test_name_field_ranges_refused_with_key(key, value, limit):
    with pytest.raises(ValidationError) as err:
        n2k_cfg(**{key: value})
    assert key in str(err.value) and limit in str(err.value)


def test_unique_number_from_machine_id(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text("0123456789abcdef0123456789abcdef\n")
    b.write_text("fedcba9876543210fedcba9876543210\n")
    ua, ub = default_unique_number((str(a),)), default_unique_number((str(b),))
    assert 0 <= ua < 2**21 and 0 <= ub < 2**21 and ua != ub
    assert default_unique_number((str(a),)) == ua  # stable
    # the machine id itself never goes on the bus: not its low bits
    assert ua != int("0123456789abcdef0123456789abcdef", 16) & 0x1FFFFF
    import uuid

    assert default_unique_number((str(tmp_path / "missing"),)) == uuid.getnode() & 0x1FFFFF


# --- the 100 ms grid --------------------------------------------------------------------
def _publisher(channel: str) -> Nmea2000Publisher:
    return Nmea2000Publisher(
        channel=channel, interface="virtual", name=n2k.IsoName(unique_number=7), source_address=40
    )


def test_poll_delay_sleeps_to_the_grid_not_a_fixed_period():
    """A poll loop that costs 3 ms per iteration and sleeps ``poll_delay_s``: every
    127250 is sent exactly on t0 + k * 100 ms (a fixed 50 ms sleep drifts by 3 ms a poll)."""
    import uuid

    import can

    channel = f"grid-{uuid.uuid4().hex[:8]}"
    pub = _publisher(channel)
    rx = can.Bus(interface="virtual", channel=channel)
    sent_at: list[float] = []
    now = 1000.0
    try:
        for _ in range(400):
            before = pub.frames_sent
            pub.update(
                Snapshot(DaemonState.ALIGNED, 1.0, 0.0, 0.0, 0.0, 1.0, 100.0, 1e-3), Integrity(Verdict.VALID)
            )
            pub.poll(now)
            while (msg := rx.recv(timeout=0.0)) is not None:
                if n2k.parse_can_id(msg.arbitration_id).pgn == n2k.PGN_VESSEL_HEADING:
                    sent_at.append(now)
            assert pub.frames_sent >= before
            now += 0.003  # the loop's own run time
            now += poll_delay_s((pub, None), now, 0.05)
    finally:
        rx.shutdown()
        pub.close()
    assert len(sent_at) > 10
    t0 = sent_at[0]
    offsets = [(t - t0) - round((t - t0) / 0.1) * 0.1 for t in sent_at]
    assert max(abs(o) for o in offsets) < 1e-6
    intervals = [b - a for a, b in itertools.pairwise(sent_at)]
    assert max(abs(i - 0.1) for i in intervals) < 1e-6


def test_poll_delay_bounds():
    w = Nmea0183Writer("loop://", rate_hz=5.0)
    try:
        assert poll_delay_s((None, w), 0.0, 0.05) == 0.0  # never polled: poll at once
        assert poll_delay_s((None, None), 0.0, 0.05) == 0.05  # no outputs: the poll period
        w.poll(10.0)
        assert poll_delay_s((None, w), 10.1, 0.05) == pytest.approx(0.05)
        assert poll_delay_s((None, w), 10.17, 0.05) == pytest.approx(0.03)
        assert poll_delay_s((None, w), 10.3, 0.05) == 0.0  # late: poll at once
    finally:
        w.close()


def test_send_fix_now_asks_for_an_immediate_poll():
    import uuid

    pub = _publisher(f"kick-{uuid.uuid4().hex[:8]}")
    try:
        pub.poll(100.0)
        pub.poll(100.3)  # claimed (250 ms settle): the schedules run
        assert 0.0 < poll_delay_s((pub,), 100.31, 0.05) <= 0.05
        pub.send_fix_now()
        assert poll_delay_s((pub,), 100.31, 0.05) == 0.0
    finally:
        pub.close()
