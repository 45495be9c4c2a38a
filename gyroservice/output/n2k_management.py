"""NMEA 2000 network management beyond the address claim: the answers to ISO Requests.

* 126996 Product Information (fast packet, 134 bytes): what chartplotters and network
  tools show in their device lists;
* 126464 PGN List, one message for what we transmit and one for what we receive
  (fast packet);
* 59392 ISO Acknowledgement with NAK for a request addressed to us for a PGN we do not
  have. A request to the global address gets no NAK (J1939-21: "a NACK is not sent in
  response to a global request").

The periodic data PGNs (127250, 127251, 127257, the status PGN, 126993) are answered by
the publisher itself (it sends them at its next poll); 60928 by the address claimer.

Hand-written with ``struct``, like :mod:`.nmea2000`: the tests decode these frames with
the independent canboat-based ``nmea2000`` package, which as a runtime dependency would
make those tests check the package against itself.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass

from .. import __version__
from ..wire.nmea2000 import ADDRESS_GLOBAL, PRIORITY_ISO, CanFrame, can_id

PGN_ISO_ACK = 59392
PGN_PGN_LIST = 126464
PGN_PRODUCT_INFO = 126996

ACK, NAK, ACCESS_DENIED, CANNOT_RESPOND = 0, 1, 2, 3
PGN_LIST_TRANSMIT, PGN_LIST_RECEIVE = 0, 1

FAST_PACKET_MAX_BYTES = 223  # 6 in the first frame + 31 x 7
STRING_FIELD_BYTES = 32  # the four text fields of 126996
NMEA2000_VERSION_LSB = 0.001

_PRODUCT_HEAD = struct.Struct("<HH")  # NMEA 2000 database version (0.001), product code
_PRODUCT_TAIL = struct.Struct("<BB")  # certification level, load equivalency (x 50 mA)


def fast_packet(
    pgn: int,
    payload: bytes,
    source: int,
    sequence: int,
    *,
    priority: int = PRIORITY_ISO,
    destination: int = ADDRESS_GLOBAL,
) -> list[CanFrame]:
    """Split ``payload`` into NMEA 2000 fast-packet frames: byte 0 = sequence (3 bits) and
    frame counter (5 bits); the first frame carries the length and 6 bytes, the others 7;
    the last frame is padded with 0xFF."""
    n = len(payload)
    if n > FAST_PACKET_MAX_BYTES:
        raise ValueError(f"fast packet payload {n} bytes > {FAST_PACKET_MAX_BYTES}")
    arb = can_id(priority, pgn, source, destination)
    seq = (sequence & 0x7) << 5
    frames = [CanFrame(arb, bytes([seq, n]) + payload[:6].ljust(6, b"\xff"))]
    for k, i in enumerate(range(6, n, 7), start=1):
        frames.append(CanFrame(arb, bytes([seq | k]) + payload[i : i + 7].ljust(7, b"\xff")))
    return frames


def _text(value: str) -> bytes:
    """A fixed 32-byte ASCII field, padded with 0xFF (non-ASCII characters become '?')."""
    raw = value.encode("ascii", errors="replace")[:STRING_FIELD_BYTES]
    return raw.ljust(STRING_FIELD_BYTES, b"\xff")


@dataclass(frozen=True)
class ProductInfo:
    """The fields of PGN 126996. ``product_code`` is assigned by the NMEA with the
    manufacturer code: 0 until we have one (like the placeholder manufacturer code)."""

    model_id: str = "gyroservice north finder"
    software_version: str = f"gyroservice {__version__}"
    model_version: str = ""
    serial_code: str = ""
    product_code: int = 0
    nmea2000_version: float = 2.1
    certification_level: int = 0xFF  # n/a: not certified (0 would read "Level A")
    load_equivalency: int = 0  # x 50 mA from the bus: powered by the host, not the bus

    def payload(self) -> bytes:
        version_raw = round(self.nmea2000_version / NMEA2000_VERSION_LSB)
        return (
            _PRODUCT_HEAD.pack(version_raw, self.product_code)
            + _text(self.model_id)
            + _text(self.software_version)
            + _text(self.model_version)
            + _text(self.serial_code)
            + _PRODUCT_TAIL.pack(self.certification_level, self.load_equivalency)
        )


def encode_iso_ack(
    control: int, requested_pgn: int, source: int, destination: int, *, priority: int = PRIORITY_ISO
) -> CanFrame:
    """PGN 59392 (PDU1, to ``destination``): control, group function (0xFF: n/a),
    3 reserved bytes, the requested PGN."""
    data = bytes([control & 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]) + (requested_pgn & 0xFFFFFF).to_bytes(3, "little")
    return CanFrame(can_id(priority, PGN_ISO_ACK, source, destination), data)


def pgn_list_payload(function_code: int, pgns: Iterable[int]) -> bytes:
    """PGN 126464 payload: function code (0 transmit, 1 receive), then 3-byte PGNs."""
    return bytes([function_code]) + b"".join((p & 0xFFFFFF).to_bytes(3, "little") for p in pgns)


class RequestResponder:
    """Frames answering an ISO Request for 126996, 126464 or a PGN we do not have. Keeps
    the fast-packet sequence counter per PGN (3 bits, one step a message)."""

    def __init__(
        self,
        product: ProductInfo,
        transmit_pgns: Iterable[int],
        receive_pgns: Iterable[int],
        *,
        priority: int = PRIORITY_ISO,
    ) -> None:
        self.product = product
        self.transmit_pgns = sorted(set(transmit_pgns) | {PGN_ISO_ACK, PGN_PGN_LIST, PGN_PRODUCT_INFO})
        self.receive_pgns = sorted(set(receive_pgns))
        self.priority = priority
        self._seq: dict[int, int] = {}

    def announce(self, pgns: Iterable[int]) -> None:
        """Add ``pgns`` to what 126464 lists as transmitted (an output that sends more PGNs
        through the publisher's hooks, as the alerts' 126983 / 126985)."""
        self.transmit_pgns = sorted(set(self.transmit_pgns) | set(pgns))

    def _fast(self, pgn: int, payload: bytes, source: int) -> list[CanFrame]:
        seq = self._seq.get(pgn, -1) + 1 & 0x7
        self._seq[pgn] = seq
        return fast_packet(pgn, payload, source, seq, priority=self.priority)

    def respond(
        self, requested_pgn: int, requester: int, to_global: bool, our_address: int
    ) -> list[CanFrame]:
        """What to send for a request from ``requester`` (``to_global``: sent to 255)."""
        if requested_pgn == PGN_PRODUCT_INFO:
            return self._fast(PGN_PRODUCT_INFO, self.product.payload(), our_address)
        if requested_pgn == PGN_PGN_LIST:
            return self._fast(
                PGN_PGN_LIST, pgn_list_payload(PGN_LIST_TRANSMIT, self.transmit_pgns), our_address
            ) + self._fast(PGN_PGN_LIST, pgn_list_payload(PGN_LIST_RECEIVE, self.receive_pgns), our_address)
        if to_global:
            return []
        return [encode_iso_ack(NAK, requested_pgn, our_address, requester, priority=self.priority)]
