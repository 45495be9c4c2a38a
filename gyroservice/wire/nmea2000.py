"""Pure NMEA 2000 encoders/decoders for the PGNs the gyro service sends (no I/O).

Units on the API are SI: radians, radians per second, seconds. Every encoder returns a
:class:`CanFrame` (29-bit arbitration id + payload bytes); :func:`to_can_message` turns it
into a ``can.Message``.

Field conventions (NMEA 2000 / canboat): little-endian; for a field of N bits the all-ones
value (unsigned) or the maximum positive value (signed) means "not available", max-1 is
"error", max-2 is reserved. Encoders round to nearest and clamp into the *valid* range, so
an out-of-range input can never overflow into the reserved/error/n-a band. Non-finite input
(NaN, +-inf) or ``None`` encodes as "not available". Reserved bits are sent as 1.
"""

from __future__ import annotations

import enum
import functools
import math
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, TypeGuard

from ..state import DaemonState

if TYPE_CHECKING:
    import can

# --- PGNs -------------------------------------------------------------------------------
PGN_ISO_REQUEST = 59904
PGN_ISO_ADDRESS_CLAIM = 60928
PGN_HEARTBEAT = 126993
PGN_VESSEL_HEADING = 127250
PGN_RATE_OF_TURN = 127251
PGN_ATTITUDE = 127257
PGN_HEAVE = 127252
#: Our proprietary single-frame PDU2 status PGN (see docs/guide/nmea2000.md). Any value in
#: 65280..65535 is legal because proprietary PGNs are qualified by the manufacturer code.
PGN_GYRO_STATUS = 65420

PROPRIETARY_PDU2_FIRST_PGN = 65280
PROPRIETARY_PDU2_LAST_PGN = 65535

# --- default priorities (protocols.md) --------------------------------------------------
PRIORITY_VESSEL_HEADING = 2
PRIORITY_RATE_OF_TURN = 2
PRIORITY_ATTITUDE = 3
PRIORITY_HEAVE = 3
PRIORITY_ISO = 6
PRIORITY_HEARTBEAT = 7
PRIORITY_GYRO_STATUS = 6

# --- addresses --------------------------------------------------------------------------
ADDRESS_GLOBAL = 255
ADDRESS_NULL = 254
ADDRESS_MAX_USABLE = 253

# --- scale factors ----------------------------------------------------------------------
HEADING_LSB_RAD = 1e-4
ANGLE_LSB_RAD = 1e-4  # deviation, variation, yaw, pitch, roll, heading sigma
RATE_LSB_RAD_S = 3.125e-8
HEARTBEAT_INTERVAL_LSB_S = 0.001  # canboat: 1 ms (60 s = 0xEA60)
TWO_PI = 2.0 * math.pi
#: Largest raw int16 angle inside canboat's [-pi, pi] range for 127257 yaw/pitch/roll and
#: 127250 deviation/variation: 31415 (3.1415 rad). 31416 is 3.1416 > pi and decoders that
#: range-check (canboatjs) read it as null.
ANGLE_PI_RAW = int(math.pi / ANGLE_LSB_RAD)

# --- special raw values -----------------------------------------------------------------
UINT8_NA = 0xFF
UINT8_MAX_VALID = 0xFC
UINT16_NA = 0xFFFF
UINT16_MAX_VALID = 0xFFFC
INT16_NA = 0x7FFF
INT16_MAX_VALID = 0x7FFC
INT16_MIN_VALID = -0x8000
INT32_NA = 0x7FFFFFFF
INT32_MAX_VALID = 0x7FFFFFFC
INT32_MIN_VALID = -0x80000000

SID_NA = 0xFF
SID_MAX = 252  # SIDs cycle 0..252; 253..255 are not used as sequence values

HEADING_REF_TRUE = 0
HEADING_REF_MAGNETIC = 1

#: NMEA 2000 industry group "Marine".
INDUSTRY_GROUP_MARINE = 4
#: canboat DEVICE_CLASS 60 = "Navigation".
DEVICE_CLASS_NAVIGATION = 60
#: canboat DEVICE_FUNCTION (class 60) 140 = "Ownship Attitude" (checked with the nmea2000
#: package's embedded canboat database). Class 40 / function 160 "Heading Sensors" is the
#: steering-class alternative.
DEVICE_FUNCTION_OWNSHIP_ATTITUDE = 140
#: Default manufacturer code: 2046, the highest below 2047 ("not available"). NMEA assigns the
#: codes to member companies and gyroservice has none; 2046 is in no registered project's name
#: (canboat's MANUFACTURER_CODE table has no entry from 1864 to 2047), and it is the
#: placeholder the open-source NMEA 2000 library uses for devices without a code, so a decoder
#: shows a bare number: honest for an unregistered device. An integrator with an assigned code
#: sets ``[output.nmea2000] manufacturer_code`` (docs/guide/nmea2000.md).
DEFAULT_MANUFACTURER_CODE = 2046
MANUFACTURER_CODE_MAX = 2046  # 11 bits; 2047 reads as "not available"


class CanFrame(NamedTuple):
    """One single-frame NMEA 2000 message: 29-bit id and 0..8 payload bytes. A named
    tuple (immutable, ``arb_id, data = frame``) because the publisher builds 20+ a second."""

    arbitration_id: int
    data: bytes

    @property
    def header(self) -> CanId:
        return parse_can_id(self.arbitration_id)

    @property
    def pgn(self) -> int:
        return self.header.pgn

    @property
    def source(self) -> int:
        return self.arbitration_id & 0xFF


@dataclass(frozen=True)
class CanId:
    """Decoded 29-bit identifier."""

    priority: int
    pgn: int
    source: int
    destination: int


# --- identifier -------------------------------------------------------------------------
@functools.lru_cache(maxsize=256)  # a node sends a handful of distinct ids, at 20+ frames/s
def can_id(priority: int, pgn: int, source: int, destination: int = ADDRESS_GLOBAL) -> int:
    """Build the 29-bit id. PDU1 (PF < 240) carries ``destination`` in PS; PDU2 ignores it."""
    if not 0 <= priority <= 7:
        raise ValueError(f"priority {priority} not in 0..7")
    if not 0 <= pgn <= 0x3FFFF:
        raise ValueError(f"pgn {pgn} not an 18-bit value")
    if not 0 <= source <= 255:
        raise ValueError(f"source {source} not in 0..255")
    pf = (pgn >> 8) & 0xFF
    if pf < 240:
        if pgn & 0xFF:
            raise ValueError(f"PDU1 pgn {pgn} must have a zero low byte")
        if not 0 <= destination <= 255:
            raise ValueError(f"destination {destination} not in 0..255")
        return (priority << 26) | (pgn << 8) | (destination << 8) | source
    return (priority << 26) | (pgn << 8) | source


def parse_can_id(arbitration_id: int) -> CanId:
    """Split a 29-bit id into priority, PGN, source and destination (255 for PDU2)."""
    priority = (arbitration_id >> 26) & 0x7
    pf = (arbitration_id >> 16) & 0xFF
    ps = (arbitration_id >> 8) & 0xFF
    source = arbitration_id & 0xFF
    if pf < 240:
        return CanId(priority, (arbitration_id >> 8) & 0x3FF00, source, ps)
    return CanId(priority, (arbitration_id >> 8) & 0x3FFFF, source, ADDRESS_GLOBAL)


def to_can_message(frame: CanFrame, timestamp: float = 0.0, channel: str | None = None) -> can.Message:
    """Wrap a frame as an extended-id ``can.Message``."""
    import can  # here: the codec itself needs no python-can (replay --out writes a file)

    return can.Message(
        timestamp=timestamp,
        arbitration_id=frame.arbitration_id,
        data=frame.data,
        is_extended_id=True,
        channel=channel,
    )


# --- field helpers ----------------------------------------------------------------------
def _finite(value: float | None) -> TypeGuard[float]:
    return value is not None and math.isfinite(value)


def _scale(value: float | None, lsb: float, lo: int, hi: int, na: int) -> int:
    """Round ``value/lsb`` to nearest and clamp into [lo, hi]; n/a if missing/non-finite."""
    if not _finite(value):
        return na
    raw = round(value / lsb)
    return max(lo, min(hi, raw))


def wrap_two_pi(angle_rad: float) -> float:
    """Wrap into [0, 2pi)."""
    a = math.fmod(angle_rad, TWO_PI)
    if a < 0.0:
        a += TWO_PI
    return a + 0.0 if a < TWO_PI else 0.0


def wrap_pi(angle_rad: float) -> float:
    """Wrap into [-pi, pi)."""
    return wrap_two_pi(angle_rad + math.pi) - math.pi


def encode_heading_raw(heading_rad: float | None) -> int:
    """uint16 heading, 1e-4 rad, wrapped into [0, 2pi); a value that would round up to
    2pi is sent as 0 (same direction, within one LSB)."""
    if not _finite(heading_rad):
        return UINT16_NA
    raw = round(wrap_two_pi(heading_rad) / HEADING_LSB_RAD)
    if raw * HEADING_LSB_RAD >= TWO_PI:
        raw = 0
    return raw


def encode_angle16_raw(angle_rad: float | None, wrap: bool = True) -> int:
    """int16 angle, 1e-4 rad (attitude, deviation, variation); wrapped into [-pi, pi).

    With ``wrap`` the raw value is kept inside [-pi, pi] *after* rounding: an angle within
    half an LSB of +-pi rounds to +-31416 (3.1416 rad, outside the field's range), so it is
    sent as +-31415 (the same direction within one LSB)."""
    if _finite(angle_rad) and wrap:
        raw = round(wrap_pi(angle_rad) / ANGLE_LSB_RAD)
        return max(-ANGLE_PI_RAW, min(ANGLE_PI_RAW, raw))
    return _scale(angle_rad, ANGLE_LSB_RAD, INT16_MIN_VALID, INT16_MAX_VALID, INT16_NA)


def encode_rate_raw(rate_rad_s: float | None) -> int:
    """int32 rate of turn, 3.125e-8 rad/s, positive = turning to starboard."""
    return _scale(rate_rad_s, RATE_LSB_RAD_S, INT32_MIN_VALID, INT32_MAX_VALID, INT32_NA)


def _check_sid(sid: int) -> int:
    if not 0 <= sid <= 255:
        raise ValueError(f"SID {sid} not in 0..255")
    return sid


def next_sid(sid: int) -> int:
    """Next sequence id, cycling 0..252."""
    return 0 if sid >= SID_MAX else sid + 1


# --- 127252 ------------------------------------------------------------------------------
_HEAVE = struct.Struct("<Bh5s")  # SID, heave, delay (uint16) + delay source (4 bits) + reserved


def encode_heave(
    sid: int, heave_up_m: float | None, source: int, *, priority: int = PRIORITY_HEAVE
) -> CanFrame:
    """PGN 127252 Heave: int16 of 0.01 m, up positive (gyroservice.engine.heave; TSS1's
    sign: the field's sign is not in canboat's description); None or non-finite sends
    0x7FFF (not available). The delay and its source are sent as not available (the
    heave is of the sample it is published with)."""
    raw = _scale(heave_up_m, 0.01, INT16_MIN_VALID, INT16_MAX_VALID, INT16_NA)
    return CanFrame(can_id(priority, PGN_HEAVE, source), _HEAVE.pack(_check_sid(sid), raw, b"\xff" * 5))


# --- 127250 / 127251 / 127257 -----------------------------------------------------------
# Payload layouts, little-endian. Reserved bits are 1s: the trailing "s" fields get _RESERVED.
_VESSEL_HEADING = struct.Struct("<BHhhB")  # SID, heading, deviation, variation, 6 reserved + reference
_RATE_OF_TURN = struct.Struct("<Bi3s")  # SID, rate, 3 reserved bytes
_ATTITUDE = struct.Struct("<Bhhh1s")  # SID, yaw, pitch, roll, 1 reserved byte
_GYRO_STATUS_BODY = struct.Struct("<BBHB1s")  # state, progress, sigma, SID, 1 reserved byte
_RESERVED = b"\xff\xff\xff"


def encode_vessel_heading(
    sid: int,
    heading_rad: float | None,
    source: int,
    *,
    deviation_rad: float | None = None,
    variation_rad: float | None = None,
    reference: int = HEADING_REF_TRUE,
    priority: int = PRIORITY_VESSEL_HEADING,
) -> CanFrame:
    """PGN 127250. ``heading_rad=None`` (no heading yet) sends 0xFFFF."""
    if reference not in (0, 1, 2, 3):
        raise ValueError(f"reference {reference} not a 2-bit value")
    data = _VESSEL_HEADING.pack(
        _check_sid(sid),
        encode_heading_raw(heading_rad),
        INT16_NA if deviation_rad is None else encode_angle16_raw(deviation_rad),
        INT16_NA if variation_rad is None else encode_angle16_raw(variation_rad),
        0xFC | reference,
    )
    return CanFrame(can_id(priority, PGN_VESSEL_HEADING, source), data)


def encode_rate_of_turn(
    sid: int, rate_rad_s: float | None, source: int, *, priority: int = PRIORITY_RATE_OF_TURN
) -> CanFrame:
    """PGN 127251; rate in rad/s, positive = bow to starboard."""
    data = _RATE_OF_TURN.pack(_check_sid(sid), encode_rate_raw(rate_rad_s), _RESERVED)
    return CanFrame(can_id(priority, PGN_RATE_OF_TURN, source), data)


def encode_attitude(
    sid: int,
    yaw_rad: float | None,
    pitch_rad: float | None,
    roll_rad: float | None,
    source: int,
    *,
    priority: int = PRIORITY_ATTITUDE,
) -> CanFrame:
    """PGN 127257; each angle int16 1e-4 rad, wrapped into [-pi, pi)."""
    data = _ATTITUDE.pack(
        _check_sid(sid),
        encode_angle16_raw(yaw_rad),
        encode_angle16_raw(pitch_rad),
        encode_angle16_raw(roll_rad),
        _RESERVED,
    )
    return CanFrame(can_id(priority, PGN_ATTITUDE, source), data)


# --- 60928 NAME -------------------------------------------------------------------------
_NAME_FIELDS = (  # (field, bit offset, width)
    ("unique_number", 0, 21),
    ("manufacturer_code", 21, 11),
    ("device_instance_lower", 32, 3),
    ("device_instance_upper", 35, 5),
    ("device_function", 40, 8),
    ("spare", 48, 1),
    ("device_class", 49, 7),
    ("system_instance", 56, 4),
    ("industry_group", 60, 3),
    ("arbitrary_address_capable", 63, 1),
)


@dataclass(frozen=True, order=False)
class IsoName:
    """The 64-bit ISO 11783 / NMEA 2000 NAME. Lower numeric value wins address arbitration."""

    unique_number: int
    manufacturer_code: int = DEFAULT_MANUFACTURER_CODE
    device_instance_lower: int = 0
    device_instance_upper: int = 0
    device_function: int = DEVICE_FUNCTION_OWNSHIP_ATTITUDE
    device_class: int = DEVICE_CLASS_NAVIGATION
    system_instance: int = 0
    industry_group: int = INDUSTRY_GROUP_MARINE
    arbitrary_address_capable: bool = True
    spare: int = 0

    def __post_init__(self) -> None:
        for field, _, width in _NAME_FIELDS:
            value = int(getattr(self, field))
            if not 0 <= value < (1 << width):
                raise ValueError(f"NAME field {field}={value} does not fit {width} bits")

    def to_int(self) -> int:
        value = 0
        for field, offset, _ in _NAME_FIELDS:
            value |= int(getattr(self, field)) << offset
        return value

    def to_bytes(self) -> bytes:
        return self.to_int().to_bytes(8, "little")

    @classmethod
    def from_int(cls, value: int) -> IsoName:
        if not 0 <= value < (1 << 64):
            raise ValueError("NAME must be a 64-bit unsigned value")
        kwargs: dict[str, Any] = {f: (value >> off) & ((1 << w) - 1) for f, off, w in _NAME_FIELDS}
        kwargs["arbitrary_address_capable"] = bool(kwargs["arbitrary_address_capable"])
        return cls(**kwargs)

    @classmethod
    def from_bytes(cls, data: bytes) -> IsoName:
        if len(data) != 8:
            raise ValueError("NAME is 8 bytes")
        return cls.from_int(int.from_bytes(data, "little"))


def encode_address_claim(name: IsoName, source: int, *, priority: int = PRIORITY_ISO) -> CanFrame:
    """PGN 60928 to global (255). ``source=254`` is the "cannot claim" message."""
    return CanFrame(can_id(priority, PGN_ISO_ADDRESS_CLAIM, source, ADDRESS_GLOBAL), name.to_bytes())


def _is_pdu1(arbitration_id: int, pgn: int) -> bool:
    """Whether the frame carries the PDU1 (addressed) ``pgn``: ``parse_can_id(..).pgn == pgn``
    without building a CanId (the publisher asks for every frame it receives)."""
    return (arbitration_id >> 8) & 0x3FF00 == pgn


def decode_address_claim(arbitration_id: int, data: bytes) -> tuple[int, IsoName] | None:
    """(source address, NAME) if this is a 60928 frame with 8 bytes, else None."""
    if not _is_pdu1(arbitration_id, PGN_ISO_ADDRESS_CLAIM) or len(data) < 8:
        return None
    return arbitration_id & 0xFF, IsoName.from_bytes(bytes(data[:8]))


# --- 59904 ISO Request ------------------------------------------------------------------
@dataclass(frozen=True)
class IsoRequest:
    requested_pgn: int
    source: int
    destination: int


def encode_iso_request(
    requested_pgn: int, source: int, destination: int = ADDRESS_GLOBAL, *, priority: int = PRIORITY_ISO
) -> CanFrame:
    """PGN 59904 (PDU1): 3-byte little-endian requested PGN."""
    return CanFrame(
        can_id(priority, PGN_ISO_REQUEST, source, destination), requested_pgn.to_bytes(3, "little")
    )


def decode_iso_request(arbitration_id: int, data: bytes) -> IsoRequest | None:
    """Decode a 59904 request; None if the frame is not one (or is shorter than 3 bytes)."""
    if not _is_pdu1(arbitration_id, PGN_ISO_REQUEST) or len(data) < 3:
        return None
    hdr = parse_can_id(arbitration_id)
    return IsoRequest(int.from_bytes(bytes(data[:3]), "little"), hdr.source, hdr.destination)


# --- 126993 Heartbeat -------------------------------------------------------------------
CONTROLLER_ERROR_ACTIVE = 0
CONTROLLER_ERROR_PASSIVE = 1
CONTROLLER_BUS_OFF = 2
CONTROLLER_NA = 3
EQUIPMENT_OPERATIONAL = 0
EQUIPMENT_FAULT = 1


def encode_heartbeat(
    sequence: int,
    source: int,
    *,
    interval_s: float = 60.0,
    equipment_status: int = EQUIPMENT_OPERATIONAL,
    controller1_state: int = CONTROLLER_ERROR_ACTIVE,
    controller2_state: int = CONTROLLER_NA,
    priority: int = PRIORITY_HEARTBEAT,
) -> CanFrame:
    """PGN 126993: interval uint16 (1 ms), sequence uint8, two controller states and
    equipment status (2 bits each), 34 reserved bits (1s)."""
    interval_raw = _scale(interval_s, HEARTBEAT_INTERVAL_LSB_S, 0, UINT16_MAX_VALID, UINT16_NA)
    flags = (controller1_state & 3) | (controller2_state & 3) << 2 | (equipment_status & 3) << 4 | 0xC0
    data = interval_raw.to_bytes(2, "little") + bytes([sequence & 0xFF, flags]) + b"\xff" * 4
    return CanFrame(can_id(priority, PGN_HEARTBEAT, source), data)


# --- proprietary gyro status ------------------------------------------------------------
class AlignmentState(enum.IntEnum):
    """Alignment state carried in the status PGN (byte 2)."""

    WAITING_STATIONARY = 0
    ALIGNING = 1
    ALIGNED = 2
    MOTION = 3
    FAULT = 4
    NAVIGATING = 5
    DEGRADED = 6
    RESTORED = 7
    ALIGNING_UNDER_WAY = 8

    @classmethod
    def of(cls, state: DaemonState | AlignmentState | None) -> AlignmentState | None:
        """The status PGN's code for the daemon's state (an AlignmentState as it is; None:
        not available). Anything else is refused with TypeError."""
        if state is None or isinstance(state, cls):
            return state
        if isinstance(state, DaemonState):
            return _STATE_CODES[state]
        raise TypeError(f"state must be a DaemonState, an AlignmentState or None (got {state!r})")


#: the code each daemon state is sent as (written out: a new state needs a code chosen here)
_STATE_CODES: dict[DaemonState, AlignmentState] = {
    DaemonState.WAITING_STATIONARY: AlignmentState.WAITING_STATIONARY,
    DaemonState.ALIGNING: AlignmentState.ALIGNING,
    DaemonState.ALIGNED: AlignmentState.ALIGNED,
    DaemonState.MOTION: AlignmentState.MOTION,
    DaemonState.FAULT: AlignmentState.FAULT,
    DaemonState.NAVIGATING: AlignmentState.NAVIGATING,
    DaemonState.DEGRADED: AlignmentState.DEGRADED,
    DaemonState.RESTORED: AlignmentState.RESTORED,
    DaemonState.ALIGNING_UNDER_WAY: AlignmentState.ALIGNING_UNDER_WAY,
}


@dataclass(frozen=True)
class GyroStatus:
    manufacturer_code: int
    industry_group: int
    state: AlignmentState | None
    progress_pct: int | None
    heading_sigma_rad: float | None
    sid: int | None


def proprietary_header(manufacturer_code: int, industry_group: int = INDUSTRY_GROUP_MARINE) -> bytes:
    """First two bytes of a proprietary PGN: 11-bit code, 2 reserved bits (1), 3-bit group."""
    if not 0 <= manufacturer_code < 2048 or not 0 <= industry_group < 8:
        raise ValueError("manufacturer code is 11 bits, industry group 3 bits")
    return (manufacturer_code | (0b11 << 11) | (industry_group << 13)).to_bytes(2, "little")


def encode_gyro_status(
    state: DaemonState | AlignmentState | None,
    progress_pct: float | None,
    heading_sigma_rad: float | None,
    source: int,
    *,
    sid: int = SID_NA,
    manufacturer_code: int = DEFAULT_MANUFACTURER_CODE,
    industry_group: int = INDUSTRY_GROUP_MARINE,
    pgn: int = PGN_GYRO_STATUS,
    priority: int = PRIORITY_GYRO_STATUS,
) -> CanFrame:
    """Our proprietary status PGN (layout in docs/guide/nmea2000.md):
    bytes 0-1 proprietary header, 2 state enum (0xFF n/a), 3 progress % 0..100 (0xFF n/a),
    4-5 heading 1-sigma uint16 1e-4 rad (0xFFFF n/a), 6 SID of the latest fix, 7 reserved."""
    if not PROPRIETARY_PDU2_FIRST_PGN <= pgn <= PROPRIETARY_PDU2_LAST_PGN:
        raise ValueError(f"proprietary single-frame PDU2 PGN must be 65280..65535, not {pgn}")
    st = AlignmentState.of(state)
    data = proprietary_header(manufacturer_code, industry_group) + _GYRO_STATUS_BODY.pack(
        UINT8_NA if st is None else int(st),
        _scale(progress_pct, 1.0, 0, 100, UINT8_NA),
        _scale(heading_sigma_rad, ANGLE_LSB_RAD, 0, UINT16_MAX_VALID, UINT16_NA),
        _check_sid(sid),
        _RESERVED,
    )
    return CanFrame(can_id(priority, pgn, source), data)


_STATE_VALUES = frozenset(int(s) for s in AlignmentState)


def decode_gyro_status(arbitration_id: int, data: bytes, pgn: int = PGN_GYRO_STATUS) -> GyroStatus | None:
    """Decode our status PGN (for tools and tests); None if not that PGN / too short."""
    if parse_can_id(arbitration_id).pgn != pgn or len(data) < 8:
        return None
    header = int.from_bytes(bytes(data[0:2]), "little")
    sigma_raw = int.from_bytes(bytes(data[4:6]), "little")
    return GyroStatus(
        manufacturer_code=header & 0x7FF,
        industry_group=(header >> 13) & 0x7,
        state=AlignmentState(data[2]) if data[2] in _STATE_VALUES else None,
        progress_pct=None if data[3] == UINT8_NA else data[3],
        heading_sigma_rad=None if sigma_raw == UINT16_NA else sigma_raw * ANGLE_LSB_RAD,
        sid=None if data[6] == SID_NA else data[6],
    )


# --- decoders for our own data PGNs (replay tools, tests) -------------------------------
@dataclass(frozen=True)
class DecodedFix:
    """Values from 127250 / 127251 / 127257; None = not available."""

    pgn: int
    sid: int | None
    values: dict[str, float | None]


def _u16(data: bytes, i: int, lsb: float) -> float | None:
    raw = int.from_bytes(bytes(data[i : i + 2]), "little")
    return None if raw == UINT16_NA else raw * lsb


def _s16(data: bytes, i: int, lsb: float) -> float | None:
    raw = int.from_bytes(bytes(data[i : i + 2]), "little", signed=True)
    return None if raw == INT16_NA else raw * lsb


def decode_fix(arbitration_id: int, data: bytes) -> DecodedFix | None:
    """Decode 127250 (heading, deviation, variation, reference), 127251 (rate) or 127257
    (yaw, pitch, roll). Units rad and rad/s. None for any other PGN or a short frame."""
    pgn = parse_can_id(arbitration_id).pgn
    if len(data) < 8:
        return None
    sid = None if data[0] == SID_NA else data[0]
    if pgn == PGN_VESSEL_HEADING:
        values = {
            "heading": _u16(data, 1, HEADING_LSB_RAD),
            "deviation": _s16(data, 3, ANGLE_LSB_RAD),
            "variation": _s16(data, 5, ANGLE_LSB_RAD),
            "reference": float(data[7] & 0x3),
        }
    elif pgn == PGN_RATE_OF_TURN:
        raw = int.from_bytes(bytes(data[1:5]), "little", signed=True)
        values = {"rate": None if raw == INT32_NA else raw * RATE_LSB_RAD_S}
    elif pgn == PGN_ATTITUDE:
        values = {
            "yaw": _s16(data, 1, ANGLE_LSB_RAD),
            "pitch": _s16(data, 3, ANGLE_LSB_RAD),
            "roll": _s16(data, 5, ANGLE_LSB_RAD),
        }
    else:
        return None
    return DecodedFix(pgn, sid, values)
