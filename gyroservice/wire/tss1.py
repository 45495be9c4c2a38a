"""TSS1: the fixed-length ASCII heave, roll and pitch record motion sensors send to
multibeam echosounders and cranes (Teledyne TSS's format, read by most hydrographic
software).

The format, from the public descriptions (NovAtel OEM7 "TSS1" log,
https://docs.novatel.com/OEM7/Content/SPAN_Logs/TSS1.htm; Norwegian Subsea "TSS1",
https://support.norwegian-subsea.no/apidocumentation/tss1; Kongsberg EK80 help,
"Teledyne TSS1 datagram format"), 27 characters::

    :XXAAAASMHHHHQMRRRRSMPPPP<CR><LF>

- ``:`` start;
- ``XX`` horizontal acceleration, unsigned hex byte, 3.83 cm/s^2 a bit (0 to 9.81 m/s^2);
- ``AAAA`` vertical acceleration, 16-bit two's complement hex, 0.0625 cm/s^2 a bit
  (+-20.48 m/s^2), positive up;
- ``S`` a space;
- ``MHHHH`` heave: sign (space or ``-``) and 4 digits of cm, positive up (elevated);
- ``Q`` status: ``U`` unaided and settled, ``u`` unaided and settling (``G``/``g``,
  ``H``/``h``, ``F``/``f``: GPS-, heading-, fully aided, which this unit does not claim);
- ``MRRRR`` roll: sign and 4 digits of 0.01 deg, positive port up (starboard down);
- ``S`` a space;
- ``MPPPP`` pitch: sign and 4 digits of 0.01 deg, positive bow up.

The TSS roll is not the Euler roll (Kongsberg's description): it is measured in the plane
of the athwartships axis, ``sin(roll_tss) = sin(roll) cos(pitch)``; pitch is the Euler
pitch. Values beyond a field's range are clamped to it (a heave of 100 m is sent as 99.99).
"""

from __future__ import annotations

import math

#: bits of the horizontal acceleration field, m/s^2
HORIZONTAL_ACCEL_LSB_MPS2 = 0.0383
#: bits of the vertical acceleration field, m/s^2
VERTICAL_ACCEL_LSB_MPS2 = 0.000625
LENGTH = 27
STATUS_SETTLED, STATUS_SETTLING = "U", "u"


def _signed(value: float, lsb: float) -> str:
    """Sign character and 4 decimal digits of ``value / lsb``, clamped to +-9999."""
    n = min(9999, round(abs(value) / lsb))
    return f"{'-' if n and value < 0 else ' '}{n:04d}"


def tss_roll_rad(roll_rad: float, pitch_rad: float) -> float:
    """The TSS roll of an Euler roll and pitch: asin(sin(roll) cos(pitch))."""
    return math.asin(max(-1.0, min(1.0, math.sin(roll_rad) * math.cos(pitch_rad))))


def tss1(
    heave_up_m: float,
    roll_rad: float,
    pitch_rad: float,
    *,
    accel_up_mps2: float = 0.0,
    accel_horizontal_mps2: float = 0.0,
    settled: bool = True,
) -> str:
    """One TSS1 record with CR LF (module docstring for fields, units and signs); the roll
    is the Euler roll (FRD in NED), turned into the TSS roll here."""
    xx = max(0, min(0xFF, round(accel_horizontal_mps2 / HORIZONTAL_ACCEL_LSB_MPS2)))
    aaaa = max(-0x8000, min(0x7FFF, round(accel_up_mps2 / VERTICAL_ACCEL_LSB_MPS2))) & 0xFFFF
    heave = _signed(heave_up_m, 0.01)
    roll = _signed(math.degrees(tss_roll_rad(roll_rad, pitch_rad)), 0.01)
    pitch = _signed(math.degrees(pitch_rad), 0.01)
    q = STATUS_SETTLED if settled else STATUS_SETTLING
    return f":{xx:02X}{aaaa:04X} {heave}{q}{roll} {pitch}\r\n"


__all__ = ["LENGTH", "STATUS_SETTLED", "STATUS_SETTLING", "tss1", "tss_roll_rad"]
