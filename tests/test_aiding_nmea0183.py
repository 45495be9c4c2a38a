"""NMEA 0183 aiding decoder (gyroservice.aiding.nmea0183): RMC, VTG, GGA, VHW.

The first sentences are the classic examples of the NMEA 0183 references (gpsd's "NMEA
0183 revealed" and the widely copied 4807.038 N / 01131.000 E set) with their published
checksums; the others are built with the output module's checksum (a different code
path from pynmea2, which the decoder uses)."""

from __future__ import annotations

import math

import pytest

from gyroservice.aiding.nmea0183 import MAX_LINE_BYTES, MPS_PER_KNOT, Nmea0183AidingDecoder
from gyroservice.aiding.records import Position, SpeedCourse, WaterSpeed
from gyroservice.wire.nmea0183 import sentence

RMC = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A"
GGA = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
VTG = "$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48"
LAT_DEG, LON_DEG = 48 + 7.038 / 60, 11 + 31.0 / 60


def s(body: str) -> str:
    return sentence(body).strip()


def test_rmc_position_and_speed_course():
    d = Nmea0183AidingDecoder()
    pos, sc = d.decode_line(RMC, 4.25)
    assert isinstance(pos, Position) and isinstance(sc, SpeedCourse)
    assert math.degrees(pos.latitude_rad) == pytest.approx(LAT_DEG, abs=1e-9)
    assert math.degrees(pos.longitude_rad) == pytest.approx(LON_DEG, abs=1e-9)
    assert pos.height_m is None and pos.t_s == 4.25 and pos.source == "0183:RMC"
    assert sc.sog_mps == pytest.approx(22.4 * 1852 / 3600)
    assert sc.cog_rad == pytest.approx(math.radians(84.4))


def test_gga_ellipsoidal_height():
    d = Nmea0183AidingDecoder()
    [pos] = d.decode_line(GGA, 1.0)
    assert pos.height_m == pytest.approx(545.4 + 46.9)
    assert math.degrees(pos.latitude_rad) == pytest.approx(LAT_DEG, abs=1e-9)
    # no geoidal separation: the MSL altitude is not an ellipsoidal height
    [pos] = d.decode_line(s("GPGGA,123519,4807.038,S,01131.000,W,2,08,0.9,545.4,M,,M,,"), 1.0)
    assert pos.height_m is None
    assert pos.latitude_rad < 0 and pos.longitude_rad < 0


def test_vtg_true_track():
    d = Nmea0183AidingDecoder()
    [sc] = d.decode_line(VTG, 2.0)
    assert sc.cog_rad == pytest.approx(math.radians(54.7))
    assert sc.sog_mps == pytest.approx(5.5 * MPS_PER_KNOT)
    # speed in km/h only
    [sc] = d.decode_line(s("GPVTG,0.0,T,,M,,N,36.0,K,A"), 2.0)
    assert sc.sog_mps == pytest.approx(10.0) and sc.cog_rad == 0.0


def test_vhw_water_speed():
    d = Nmea0183AidingDecoder()
    [ws] = d.decode_line(s("VWVHW,,T,,M,5.5,N,10.2,K"), 3.0)
    assert ws == WaterSpeed(3.0, pytest.approx(5.5 * MPS_PER_KNOT), "0183:VHW")
    [ws] = d.decode_line(s("IIVHW,,T,,M,,N,18.0,K"), 3.0)
    assert ws.stw_mps == pytest.approx(5.0)


@pytest.mark.parametrize(
    "line, reasons",
    [
        (s("GPRMC,123519,V,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"), {"RMC:status_void": 1}),
        (s("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,N"), {"RMC:mode_not_valid": 1}),
        (s("GNRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,E"), {"RMC:mode_estimated": 1}),
        (s("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,,230394,,,A"), {"RMC:cog_not_available": 1}),
        (s("GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,N"), {"VTG:mode_not_valid": 1}),
        (s("GPVTG,,T,034.4,M,005.5,N,010.2,K,A"), {"VTG:cog_magnetic": 1}),
        (s("GPVTG,,T,,M,0.1,N,0.2,K,A"), {"VTG:cog_not_available": 1}),
        (s("GPGGA,123519,4807.038,N,01131.000,E,0,00,,,M,,M,,"), {"GGA:no_fix": 1}),
        (s("GPGGA,123519,4807.038,N,01131.000,E,6,08,0.9,545.4,M,46.9,M,,"), {"GGA:mode_estimated": 1}),
        (s("GPGGA,123519,,,,,1,08,0.9,545.4,M,46.9,M,,"), {"GGA:position_not_available": 1}),
        (
            s("GPGGA,123519,9107.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
            {"GGA:out_of_range_latitude": 1},
        ),
        (s("VWVHW,,T,,M,,N,,K"), {"VHW:stw_not_available": 1}),
        (RMC[:-2] + "6B", {"bad_checksum": 1}),
        (RMC[:-3], {"no_checksum": 1}),
        ("garbage", {"malformed": 1}),
        (s("GPRMC,123519,A,48x7.038,N,01131.000,E,022.4,084.4,230394,003.1,W"), {"RMC:malformed": 1}),
    ],
)
def test_refused_sentences_counted(line, reasons):
    d = Nmea0183AidingDecoder()
    recs = d.decode_line(line, 0.0)
    assert dict(d.rejects) == reasons
    if "RMC:cog_not_available" in reasons:  # the position of that RMC still counts
        assert [type(r) for r in recs] == [Position]
    else:
        assert recs == []


def test_other_sentences_ignored_not_rejected():
    d = Nmea0183AidingDecoder()
    assert d.decode_line(s("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1"), 0.0) == []
    assert d.ignored == 1 and not d.rejects


def test_framing_split_reads_and_overlong_lines():
    d = Nmea0183AidingDecoder()
    data = (RMC + "\r\n" + GGA + "\r\n").encode()
    recs = []
    for i in range(0, len(data), 7):  # arrives in pieces
        recs += d.feed(data[i : i + 7], 1.0)
    assert [r.source for r in recs] == ["0183:RMC", "0183:RMC", "0183:GGA"]
    junk = b"$" + b"X" * (3 * MAX_LINE_BYTES)
    assert d.feed(junk[: MAX_LINE_BYTES + 10], 1.0) == []
    assert d.feed(junk[MAX_LINE_BYTES + 10 :] + b"\r\n" + VTG.encode() + b"\r\n", 1.0)[0].source == "0183:VTG"
    assert d.rejects == {"too_long": 1}
    assert d.feed(b"\xff\xfe$GP\r\n", 1.0) == [] and d.rejects["malformed"] == 1
    assert len(d._buf) == 0
