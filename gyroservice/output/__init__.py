"""Output side: NMEA 2000 (CAN) and NMEA 0183 (serial) heading publishers.

Modules: :mod:`.nmea2000` (pure PGN encoders), :mod:`.address` (address claim state
machine), :mod:`.candump` (candump -L writer/reader), :mod:`.nmea0183` (THS/HDT/ROT
sentences), :mod:`.publisher` (bus/serial owners polled by the daemon).
"""

from .address import AddressClaimer, ClaimState
from .candump import CandumpReader, CandumpWriter, format_line, parse_line
from .nmea2000 import AlignmentState, CanFrame, IsoName, to_can_message
from .publisher import Nmea0183Writer, Nmea2000Publisher

__all__ = [
    "AddressClaimer",
    "AlignmentState",
    "CandumpReader",
    "CandumpWriter",
    "CanFrame",
    "ClaimState",
    "IsoName",
    "Nmea0183Writer",
    "Nmea2000Publisher",
    "format_line",
    "parse_line",
    "to_can_message",
]
