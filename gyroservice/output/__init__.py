"""Output side: the heading publishers the daemon polls (NMEA 2000 on CAN, NMEA 0183 on
serial) and the candump -L files.

Modules: :mod:`.address` (address claim state machine), :mod:`.candump` (candump -L file
writer/reader), :mod:`.n2k_management` (product information, PGN lists, NAK),
:mod:`.publisher` (bus/serial owners polled by the daemon). The frames and sentences
themselves are built by the codecs in :mod:`gyroservice.wire`.
"""

from .address import AddressClaimer, ClaimState
from .candump import CandumpReader, CandumpWriter
from .publisher import Nmea0183Writer, Nmea2000Publisher

__all__ = [
    "AddressClaimer",
    "CandumpReader",
    "CandumpWriter",
    "ClaimState",
    "Nmea0183Writer",
    "Nmea2000Publisher",
]
