"""A reader of the NMEA 0183 alert sentences written here from their public field layouts
(IEC 61162-1 ALR; the bridge-alert-management ALF, ALC, ARC, HBT as equipment manuals list
them), independent of gyroservice.wire.nmea0183_alerts: the checksum recomputed, the length
limit checked, each field named."""

from __future__ import annotations

import re
from functools import reduce

SENTENCE_RE = re.compile(r"^\$(?P<body>[A-Z]{2}[A-Z]{3},[^*$!]*)\*(?P<cs>[0-9A-F]{2})\r\n$")
LAYOUT = {  # the fields after the address, as the public descriptions list them
    "ALR": ["time", "alarm_id", "condition", "ack", "text"],
    "ALF": [
        "total",
        "number",
        "message_id",
        "time",
        "category",
        "priority",
        "state",
        "manufacturer",
        "alert_id",
        "instance",
        "revision",
        "escalation",
        "text",
    ],
    "ARC": ["time", "manufacturer", "alert_id", "instance", "command"],
    "HBT": ["interval_s", "status", "sequence"],
}


def read(line: str) -> dict[str, str]:
    """One sentence to its named fields; the checksum recomputed here."""
    m = SENTENCE_RE.match(line)
    assert m, repr(line)
    body = m.group("body")
    assert int(m.group("cs"), 16) == reduce(lambda a, b: a ^ b, body.encode("ascii"), 0)
    assert len(line) <= 82
    fields = body.split(",")
    kind = fields[0][2:]
    out = {"talker": fields[0][:2], "type": kind}
    if kind == "ALC":  # total, number, message id, count, then 4 fields an entry
        total, number, mid, count = fields[1:5]
        entries = fields[5:]
        assert len(entries) == 4 * int(count)
        out.update(total=total, number=number, message_id=mid, count=count)
        out["entries"] = [tuple(entries[i : i + 4]) for i in range(0, len(entries), 4)]  # type: ignore[assignment]
        return out
    names = LAYOUT[kind]
    assert len(fields) - 1 == len(names), (kind, fields)
    out.update(zip(names, fields[1:], strict=True))
    return out


def lines(text: str) -> list[dict[str, str]]:
    return [read(s + "\r\n") for s in text.split("\r\n") if s]
