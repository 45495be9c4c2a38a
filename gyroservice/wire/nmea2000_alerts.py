"""NMEA 2000 alert PGNs: 126983 Alert and 126985 Alert Text (payloads; fast packet, split by
:func:`gyroservice.output.n2k_management.fast_packet`).

The layouts, as canboat and the NMEA2000 library's alert extension (N2kAlertMessages) publish
them, little-endian:

* 126983 Alert (28 bytes): alert type (4 bits: 1 emergency alarm, 2 alarm, 5 warning,
  8 caution) | alert category (4 bits: 0 navigational, 1 technical); alert system (8);
  alert sub-system (8); alert ID (16); data source network ID NAME (64); data source
  instance (8); data source index-source (8); alert occurrence number (8); temporary silence
  status, acknowledge status, escalation status, temporary silence support, acknowledge
  support, escalation support (1 bit each), 2 reserved bits (1s); acknowledge source network
  ID NAME (64, all 1s: none); trigger condition (4 bits: 0 manual, 1 auto, 2 test, 3
  disabled) | threshold status (4 bits: 0 normal, 1 threshold exceeded); alert priority (8);
  alert state (8: 0 disabled, 1 normal, 2 active, 3 silenced, 4 acknowledged, 5 awaiting
  acknowledge).
* 126985 Alert Text: the first 15 bytes as 126983 (type / category to occurrence number),
  language ID (8: 0 English US), alert text description and alert location text
  description (each a string of length byte + encoding byte 1 = ASCII + text).
"""

from __future__ import annotations

from dataclasses import dataclass

PGN_ALERT = 126983
PGN_ALERT_TEXT = 126985
PRIORITY_ALERT = 2

TYPE_EMERGENCY_ALARM, TYPE_ALARM, TYPE_WARNING, TYPE_CAUTION = 1, 2, 5, 8
CATEGORY_NAVIGATIONAL, CATEGORY_TECHNICAL = 0, 1
STATE_NORMAL, STATE_ACTIVE, STATE_SILENCED, STATE_ACKNOWLEDGED, STATE_AWAITING_ACK = 1, 2, 3, 4, 5
TRIGGER_AUTO = 1
THRESHOLD_NORMAL, THRESHOLD_EXCEEDED = 0, 1
LANGUAGE_ENGLISH_US = 0
NAME_NONE = 0xFFFF_FFFF_FFFF_FFFF


@dataclass(frozen=True)
class AlertHeader:
    """The fields 126983 and 126985 share: which alert of which source."""

    alert_type: int
    category: int
    alert_id: int
    source_name: int
    occurrence: int
    system: int = 0
    sub_system: int = 0
    instance: int = 0
    index_source: int = 0

    def payload(self) -> bytes:
        if not 0 <= self.alert_id <= 0xFFFF or not 0 <= self.source_name <= NAME_NONE:
            raise ValueError("alert ID is 16 bits, the NAME 64 bits")
        return (
            bytes(
                [
                    (self.category & 0xF) << 4 | (self.alert_type & 0xF),
                    self.system & 0xFF,
                    self.sub_system & 0xFF,
                ]
            )
            + self.alert_id.to_bytes(2, "little")
            + self.source_name.to_bytes(8, "little")
            + bytes([self.instance & 0xFF, self.index_source & 0xFF, self.occurrence & 0xFF])
        )


def alert_payload(
    header: AlertHeader,
    *,
    state: int,
    priority: int,
    acknowledged: bool,
    acknowledge_support: bool = False,
    threshold_exceeded: bool = False,
) -> bytes:
    """126983's 28 bytes (no silence, no escalation; acknowledged by no N2K device)."""
    flags = 0xC0 | (int(acknowledge_support) << 4) | (int(acknowledged) << 1)
    trigger = (THRESHOLD_EXCEEDED if threshold_exceeded else THRESHOLD_NORMAL) << 4 | TRIGGER_AUTO
    return (
        header.payload()
        + bytes([flags])
        + NAME_NONE.to_bytes(8, "little")
        + bytes([trigger, priority & 0xFF, state & 0xFF])
    )


def _lau(text: str) -> bytes:
    raw = text.encode("ascii")
    if len(raw) > 253:
        raise ValueError("alert text too long")
    return bytes([len(raw) + 2, 1]) + raw


def alert_text_payload(header: AlertHeader, text: str, location: str = "") -> bytes:
    """126985: the header, language English (US), the text and the location text."""
    return header.payload() + bytes([LANGUAGE_ENGLISH_US]) + _lau(text) + _lau(location)


__all__ = [
    "CATEGORY_NAVIGATIONAL",
    "CATEGORY_TECHNICAL",
    "PGN_ALERT",
    "PGN_ALERT_TEXT",
    "PRIORITY_ALERT",
    "STATE_ACKNOWLEDGED",
    "STATE_ACTIVE",
    "STATE_AWAITING_ACK",
    "STATE_NORMAL",
    "TYPE_ALARM",
    "TYPE_CAUTION",
    "TYPE_WARNING",
    "AlertHeader",
    "alert_payload",
    "alert_text_payload",
]
