"""candump -L writer/reader."""

from __future__ import annotations

import re

import can
import pytest

from gyroservice.file_rotation import SizeBudget
from gyroservice.output import candump as candump_files
from gyroservice.wire import candump
from gyroservice.wire import nmea2000 as n2k

LINE_RE = re.compile(r"^\(\d{10}\.\d{6}\) \S+ (?:[0-9A-F]{8}|[0-9A-F]{3})#(?:[0-9A-F]{2}){0,8}$")


def test_specific_line_exact():
    frame = n2k.encode_vessel_heading(1, 2.1547, 0x23)
    msg = n2k.to_can_message(frame)
    assert (
        candump.format_line(msg, "can0", 1700000000.0) == "(1700000000.000000) can0 09F11223#012B54FF7FFF7FFC"
    )


def test_format_rules():
    ext = can.Message(arbitration_id=0x1ABC, data=b"\xab\x01", is_extended_id=True)
    std = can.Message(arbitration_id=0x7F, data=b"", is_extended_id=False)
    l1 = candump.format_line(ext, "vcan0", 12.3456789)
    l2 = candump.format_line(std, "can1", 1700000000.010000)
    assert l1 == "(0000000012.345679) vcan0 00001ABC#AB01"
    assert l2 == "(1700000000.010000) can1 07F#"
    for line in (l1, l2):
        assert LINE_RE.match(line), line
        assert not line.endswith((" R", " T"))
    rtr = can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=0, is_extended_id=False)
    assert candump.format_frame(rtr) == "123#R"


def test_timestamp_rounding_carries_into_seconds():
    assert candump.format_timestamp(1.9999996) == "(0000000002.000000)"
    assert candump.format_timestamp(-5) == "(0000000000.000000)"


def test_writer_and_reader_round_trip(tmp_path):
    path = tmp_path / "out.log"
    frames = [n2k.encode_vessel_heading(i, 0.1 * i, 0x23) for i in range(5)]
    with candump_files.CandumpWriter(path, "can0") as w:
        for i, f in enumerate(frames):
            w.write(n2k.to_can_message(f), 1700000000.0 + i * 0.1)
    lines = path.read_text().splitlines()
    assert len(lines) == 5 and all(LINE_RE.match(x) for x in lines)
    assert lines[1] == "(1700000000.100000) can0 09F11223#01E803FF7FFF7FFC"
    reader = candump_files.CandumpReader(path)
    msgs = list(reader)
    assert reader.malformed == 0
    assert [(m.arbitration_id, bytes(m.data)) for m in msgs] == [tuple(f) for f in frames]
    assert all(m.is_extended_id and m.channel == "can0" for m in msgs)
    assert msgs[3].timestamp == pytest.approx(1700000000.3, abs=1e-6)


def test_write_data_is_the_same_line_as_write(tmp_path):
    """The publisher's Message-free path writes exactly what write(Message) writes."""
    frames = [
        n2k.encode_vessel_heading(7, 1.234, 0x23),
        n2k.encode_rate_of_turn(8, -0.01, 0x80),
        n2k.encode_attitude(9, 0.1, -0.2, 0.3, 0x01),
        n2k.encode_address_claim(n2k.IsoName(5), 0x23),
        n2k.CanFrame(0x1CFF0000, b""),
        n2k.CanFrame(0x00000001, b"\x00"),
    ]
    times = [0.0, 1.9999996, 1700000000.123456, 12.3456789, -3.0, 99.0000004]
    a, b = tmp_path / "a.log", tmp_path / "b.log"
    with (
        candump_files.CandumpWriter(a, "can0") as wa,
        candump_files.CandumpWriter(b, "can0", autoflush=False) as wb,
    ):
        for f, t in zip(frames, times, strict=True):
            assert wb.write_data(f.arbitration_id, f.data, t) == wa.write(n2k.to_can_message(f), t)
        assert b.read_text() == ""  # not flushed yet
        wb.flush()
        assert b.read_text() == a.read_text() and len(a.read_text().splitlines()) == len(frames)


def test_rotation_counts_bytes_of_an_existing_file(tmp_path):
    path = tmp_path / "out.log"
    path.write_text("x" * 90 + "\n")
    with candump_files.CandumpWriter(path, "can0", budget=SizeBudget(100, 2)) as w:
        w.write_data(0x09F11223, b"\x01" * 8, 1.0)  # 91 + 51 bytes > 100: rotates first
    assert (tmp_path / "out.log.1").read_text() == "x" * 90 + "\n"
    assert path.read_text().count("\n") == 1


def test_reader_skips_and_counts_garbage():
    lines = [
        "(1700000000.000000) can0 09F11223#012B54FF7FFF7FFC",
        "garbage",
        "(1700000000.000000) can0 09F11223#012B5",  # odd hex
        "(1700000000.000000) can0 9F11223#0A",  # 7-digit id
        "(1700000000.00) can0 09F11223#0A",  # 2 decimals
        "(1700000000.000000) can0 09F11223#0102030405060708090A",  # > 8 bytes
        "(1700000000.000000) can0 800#0A",  # standard id > 0x7FF
        "",
        "(1700000000.000000) can0 09F11223#012B54FF7FFF7FFC R",  # python-can style suffix
        "(1700000000.500000) can0 123#R",
        "(1700000000.600000) can0 123##1AABB",
    ]
    reader = candump_files.CandumpReader(lines)
    msgs = list(reader)
    assert reader.malformed == 7
    assert reader.lines == 10
    assert len(msgs) == 3
    assert msgs[1].is_remote_frame and not msgs[1].is_extended_id
    assert msgs[2].is_fd and msgs[2].bitrate_switch and bytes(msgs[2].data) == b"\xaa\xbb"


def test_parse_line_raises():
    with pytest.raises(ValueError):
        candump.parse_line("(1.000000) can0 XYZ#AB")


def test_rotation(tmp_path):
    path = tmp_path / "rot.log"
    msg = n2k.to_can_message(n2k.encode_vessel_heading(1, 1.0, 1))
    line_len = len(candump.format_line(msg, "can0", 0.0)) + 1
    with candump_files.CandumpWriter(path, "can0", budget=SizeBudget(3 * line_len, 3)) as w:
        for i in range(8):
            w.write(msg, float(i))
    assert len(path.read_text().splitlines()) == 2
    assert len((tmp_path / "rot.log.1").read_text().splitlines()) == 3
    assert (tmp_path / "rot.log.2").exists() and not (tmp_path / "rot.log.3").exists()
