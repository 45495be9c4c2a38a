"""NMEA 0183 THS/HDT/ROT formatting; checksums recomputed independently here."""

from __future__ import annotations

import math
import re
from functools import reduce

import pytest

from gyroservice.wire import nmea0183

SENTENCE_RE = re.compile(r"^\$(?P<body>[^*$]+)\*(?P<cs>[0-9A-F]{2})\r\n$")


def independent_check(sentence: str) -> list[str]:
    m = SENTENCE_RE.match(sentence)
    assert m, repr(sentence)
    cs = reduce(lambda a, b: a ^ b, m.group("body").encode("ascii"), 0)
    assert int(m.group("cs"), 16) == cs
    assert "nan" not in sentence.lower() and "inf" not in sentence.lower()
    return m.group("body").split(",")


def test_known_checksum():
    # "GPGLL,5057.970,N,00146.110,E,142451,A" has the well-known checksum 27
    assert nmea0183.checksum("GPGLL,5057.970,N,00146.110,E,142451,A") == "27"


def test_ths_valid():
    s = nmea0183.ths(math.radians(123.44))
    assert s.startswith("$HETHS,123.4,A*")
    assert independent_check(s) == ["HETHS", "123.4", "A"]


@pytest.mark.parametrize("bad", [None, math.nan, math.inf])
def test_invalid_heading_never_prints_nan(bad):
    assert independent_check(nmea0183.ths(bad)) == ["HETHS", "", "V"]
    assert independent_check(nmea0183.hdt(bad)) == ["HEHDT", "", "T"]
    assert independent_check(nmea0183.rot(bad)) == ["HEROT", "", "V"]


@pytest.mark.parametrize(
    "deg, text",
    [(359.96, "0.0"), (-0.04, "0.0"), (-0.06, "359.9"), (720.25, "0.2"), (0.0, "0.0"), (180.05, "180.1")],
)
def test_heading_wrap_and_rounding(deg, text):
    fields = independent_check(nmea0183.hdt(math.radians(deg)))
    assert fields == ["HEHDT", text, "T"]


def test_two_decimals():
    assert independent_check(nmea0183.ths(math.radians(12.345678), decimals=2))[1] == "12.35"


def test_rot_sign_and_units():
    # -4.3634e-4 rad/s = -1.5 deg/min (bow to port)
    assert independent_check(nmea0183.rot(-4.3634e-4)) == ["HEROT", "-1.5", "A"]
    assert independent_check(nmea0183.rot(math.radians(1.0))) == ["HEROT", "60.0", "A"]
    assert independent_check(nmea0183.rot(-1e-9))[1] == "0.0"


def test_crlf_and_parse_back():
    s = nmea0183.ths(1.0)
    assert s.endswith("\r\n") and s.count("\r\n") == 1
    assert nmea0183.parse_sentence(s)[0] == "HETHS"
    broken = s.replace("A*", "V*")
    with pytest.raises(ValueError):
        nmea0183.parse_sentence(broken)
