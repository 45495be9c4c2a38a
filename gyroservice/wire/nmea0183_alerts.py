"""NMEA 0183 / IEC 61162-1 alert sentences: ALR, and the bridge-alert-management family ALF,
ALC, ARC, HBT out; ACK and ACN in.

Field layouts (as equipment manuals that implement IEC 61162-1 Ed. 4/5 publish them, e.g. the
Furuno GP-170 and FMD-3300 and the JRC JFE-400 interface appendices):

* ``$--ALR,hhmmss.ss,xxx,A,A,c--c*hh``: time of the alarm condition's change (UTC); local
  alarm number 000..999; condition A threshold exceeded / V not exceeded; acknowledge state
  A acknowledged / V unacknowledged; description text.
* ``$--ALF,x,x,x,hhmmss.ss,a,a,a,aaa,x.x,x.x,x.x,x,c--c*hh``: total ALF sentences of the
  message (1..2); sentence number; sequential message identifier 0..9; time of last change;
  category A/B/C; priority E/A/W/C; state A acknowledged, S silenced, O responsibility
  transferred, U rectified-unacknowledged, V active-unacknowledged, N normal; manufacturer
  mnemonic (null: a standard alert identifier); alert identifier; alert instance (null or
  1..999999); revision counter 1..99; escalation counter 0..9; alert text (16 characters).
* ``$--ALC,xx,xx,xx,x.x,aaa,x.x,x.x,x.x,...*hh``: total sentences 01..99; sentence number;
  sequential message identifier 00..99; number of alert entries in this sentence; then per
  entry manufacturer mnemonic, alert identifier, alert instance, revision counter (an entry
  never split between sentences).
* ``$--ARC,hhmmss.ss,aaa,x.x,x.x,c*hh``: time; manufacturer mnemonic; alert identifier;
  alert instance; the refused command (A, Q, O or S).
* ``$--HBT,x.x,A,x*hh``: repetition interval (s); equipment status A normal / V not;
  sequential sequence identifier 0..9.
* ``$--ACK,xxx*hh``: acknowledge alarm number ``xxx`` (the ALR's).
* ``$--ACN,hhmmss.ss,aaa,x.x,x.x,c,a*hh``: time; manufacturer mnemonic; alert identifier;
  alert instance; command A acknowledge, Q request / repeat information, O responsibility
  transfer, S silence; sentence status flag (always C, a command).

Every encoder returns one or more complete sentences (``$...*hh\\r\\n``); a sentence is at
most 82 characters with its CR LF.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from .nmea0183 import parse_sentence, sentence

MAX_SENTENCE_CHARS = 82  # IEC 61162-1, with the "$" and the CR LF
#: the ALF states of IEC 62923-1's alert states
ALF_ACTIVE_UNACKNOWLEDGED, ALF_ACTIVE_ACKNOWLEDGED = "V", "A"
ALF_RECTIFIED_UNACKNOWLEDGED, ALF_NORMAL = "U", "N"
#: the ACN commands
ACN_ACKNOWLEDGE, ACN_REQUEST, ACN_RESPONSIBILITY, ACN_SILENCE = "A", "Q", "O", "S"


def utc_field(wall_s: float | None) -> str:
    """``hhmmss.ss`` of ``wall_s`` (UTC epoch s); '' (null) when unknown."""
    if wall_s is None or not math.isfinite(wall_s):
        return ""
    whole = math.floor(wall_s)
    t = time.gmtime(whole)
    hundredths = min(99, int(round((wall_s - whole) * 100.0)))
    return f"{t.tm_hour:02d}{t.tm_min:02d}{t.tm_sec:02d}.{hundredths:02d}"


def _check_text(text: str) -> str:
    if not text.isascii() or any(c in text for c in "$*,!\\^~\r\n"):
        raise ValueError(f"alert text must be plain ASCII without NMEA delimiters (got {text!r})")
    return text


def _fit(body: str) -> str:
    out = sentence(body)
    if len(out) > MAX_SENTENCE_CHARS:
        raise ValueError(f"sentence longer than {MAX_SENTENCE_CHARS} characters: {out!r}")
    return out


def alr(talker: str, wall_s: float | None, alarm_id: int, active: bool, acknowledged: bool, text: str) -> str:
    """ALR of alarm ``alarm_id`` (0..999): condition A while ``active``, acknowledge state A
    when ``acknowledged``, the time of its last change ``wall_s`` (UTC epoch s)."""
    if not 0 <= alarm_id <= 999:
        raise ValueError(f"ALR alarm number must be 0..999 (got {alarm_id})")
    cond, ack = ("A" if active else "V"), ("A" if acknowledged else "V")
    return _fit(f"{talker}ALR,{utc_field(wall_s)},{alarm_id:03d},{cond},{ack},{_check_text(text)}")


def alf(
    talker: str,
    wall_s: float | None,
    *,
    category: str,
    priority: str,
    state: str,
    alert_id: int,
    revision: int,
    text: str,
    manufacturer: str = "",
    instance: int | None = None,
    escalation: int = 0,
    message_id: int = 0,
) -> str:
    """One ALF sentence (a one-sentence message: the text fits, 16 characters)."""
    if category not in ("A", "B", "C") or priority not in ("E", "A", "W", "C"):
        raise ValueError(f"ALF category A/B/C and priority E/A/W/C (got {category!r}, {priority!r})")
    if state not in ("A", "S", "O", "U", "V", "N"):
        raise ValueError(f"ALF state must be one of A S O U V N (got {state!r})")
    if not 1 <= revision <= 99 or not 0 <= escalation <= 9 or not 0 <= message_id <= 9:
        raise ValueError("ALF revision 1..99, escalation 0..9, message identifier 0..9")
    if len(text) > 16:
        raise ValueError(f"ALF alert text is at most 16 characters (got {text!r})")
    inst = "" if instance is None else str(instance)
    return _fit(
        f"{talker}ALF,1,1,{message_id},{utc_field(wall_s)},{category},{priority},{state},"
        f"{manufacturer},{alert_id},{inst},{revision},{escalation},{_check_text(text)}"
    )


@dataclass(frozen=True)
class AlcEntry:
    """One ALC entry: an alert and the revision it is at."""

    alert_id: int
    revision: int
    manufacturer: str = ""
    instance: int | None = None

    def fields(self) -> str:
        inst = "" if self.instance is None else str(self.instance)
        return f"{self.manufacturer},{self.alert_id},{inst},{self.revision}"


def alc(talker: str, entries: Sequence[AlcEntry], message_id: int = 0, per_sentence: int = 3) -> list[str]:
    """The ALC message listing ``entries`` (none: one sentence with 0 entries), at most
    ``per_sentence`` entries a sentence."""
    if not 0 <= message_id <= 99:
        raise ValueError(f"ALC message identifier must be 0..99 (got {message_id})")
    groups = [list(entries[i : i + per_sentence]) for i in range(0, len(entries), per_sentence)] or [[]]
    if len(groups) > 99:
        raise ValueError("ALC: more than 99 sentences")
    out = []
    for n, group in enumerate(groups, start=1):
        fields = "".join("," + e.fields() for e in group)
        out.append(_fit(f"{talker}ALC,{len(groups):02d},{n:02d},{message_id:02d},{len(group)}{fields}"))
    return out


def arc(
    talker: str,
    wall_s: float | None,
    alert_id: int,
    command: str,
    manufacturer: str = "",
    instance: int | None = None,
) -> str:
    """ARC: ``command`` for alert ``alert_id`` refused."""
    inst = "" if instance is None else str(instance)
    return _fit(f"{talker}ARC,{utc_field(wall_s)},{manufacturer},{alert_id},{inst},{command}")


def hbt(talker: str, interval_s: float, normal: bool, sequence: int) -> str:
    """HBT: repeated every ``interval_s``; equipment status A when ``normal``; ``sequence``
    0..9 (taken modulo 10)."""
    return _fit(f"{talker}HBT,{interval_s:g},{'A' if normal else 'V'},{sequence % 10}")


@dataclass(frozen=True)
class AlertCommand:
    """An acknowledgement or request received: ``alert_id``, ``command`` (A, Q, O, S),
    ``manufacturer`` and ``instance`` as sent, ``sentence`` the type (ACK or ACN)."""

    sentence: str
    alert_id: int
    command: str
    manufacturer: str = ""
    instance: int | None = None


def parse_alert_command(line: str) -> AlertCommand | None:
    """The ACK or ACN in ``line``; None when the line is another sentence. Raises ValueError
    for an ACK / ACN that is malformed (checksum, fields)."""
    text = line.strip()
    if len(text) < 7 or text[0] not in "$!" or text[3:6] not in ("ACK", "ACN"):
        return None
    fields = parse_sentence(text)
    kind = fields[0][2:]
    try:
        if kind == "ACK":
            if len(fields) < 2:
                raise ValueError("ACK without an alarm number")
            return AlertCommand("ACK", int(fields[1]), ACN_ACKNOWLEDGE)
        if len(fields) < 6:
            raise ValueError(f"ACN needs 6 fields (got {len(fields) - 1})")
        command = fields[5]
        if command not in (ACN_ACKNOWLEDGE, ACN_REQUEST, ACN_RESPONSIBILITY, ACN_SILENCE):
            raise ValueError(f"ACN command must be A, Q, O or S (got {command!r})")
        instance = int(fields[4]) if fields[4] else None
        return AlertCommand("ACN", int(fields[3]), command, fields[2], instance)
    except ValueError as exc:
        raise ValueError(f"malformed {kind}: {line.strip()!r}: {exc}") from None


__all__ = [
    "ACN_ACKNOWLEDGE",
    "ACN_REQUEST",
    "ACN_RESPONSIBILITY",
    "ACN_SILENCE",
    "ALF_ACTIVE_ACKNOWLEDGED",
    "ALF_ACTIVE_UNACKNOWLEDGED",
    "ALF_NORMAL",
    "ALF_RECTIFIED_UNACKNOWLEDGED",
    "MAX_SENTENCE_CHARS",
    "AlcEntry",
    "AlertCommand",
    "alc",
    "alf",
    "alr",
    "arc",
    "hbt",
    "parse_alert_command",
    "utc_field",
]
