"""KVH 1750 / 1775 IMU, binary output Format A and Format B (RS-422, big-endian).

Format A, 36 bytes (offsets 0-based)::

    0  u32  header FE 81 FF 55
    4  3xf32 gyro x, y, z   rate [rad/s or deg/s] or delta angle [rad or deg]
    16 3xf32 accel x, y, z  [g]
    28 u8   status: bits 0-2 gyro x,y,z valid, bits 4-6 accel x,y,z valid (0x77 = all good)
    29 u8   sequence counter 0..127, wraps
    30 i16  temperature [deg C]
    32 u32  CRC-32/MPEG-2 of bytes 0..31

Format B, 40 bytes: header FE 81 FF 56, then as A with a u32 µs timestamp at 28;
status 32, sequence 33, temperature 34, CRC 36.

Time: Format A has no clock, ``t = unwrapped counter / rate_hz`` (origin = the
first counter value / rate_hz); Format B uses the unwrapped µs timestamp.
Gaps are counted from the sequence counter in both formats.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np

from gyroservice.drivers import Bounded, DriverOptions
from gyroservice.samples import ImuBlock

from .checks import G0, WrapClock
from .crc import CRC32_MPEG2
from .framed import Fields, FramedStreamDriver, counter_of, micros_of, option_choice
from .lexer import FrameLexer

HEADER_A = bytes.fromhex("FE81FF55")
HEADER_B = bytes.fromhex("FE81FF56")
STATUS_ALL_GOOD = 0x77

DTYPE_A = np.dtype(
    [
        ("header", ">u4"),
        ("gyro", ">f4", (3,)),
        ("accel", ">f4", (3,)),
        ("status", "u1"),
        ("seq", "u1"),
        ("temp", ">i2"),
        ("crc", ">u4"),
    ]
)
DTYPE_B = np.dtype(
    [
        ("header", ">u4"),
        ("gyro", ">f4", (3,)),
        ("accel", ">f4", (3,)),
        ("time_us", ">u4"),
        ("status", "u1"),
        ("seq", "u1"),
        ("temp", ">i2"),
        ("crc", ">u4"),
    ]
)
assert DTYPE_A.itemsize == 36 and DTYPE_B.itemsize == 40


class Kvh1750Options(DriverOptions):
    """``[input.kvh1750]``: as configured on the unit (see :class:`Kvh1750Driver`)."""

    format: Literal["A", "B"] | None = None
    gyro_output: Literal["rate", "delta"] | None = None
    gyro_unit: Literal["rad", "deg"] | None = None
    temperature_c: Annotated[int, Bounded(-100, 200, "deg C")] | None = (
        None  # temperature the simulator encodes
    )


class Kvh1750Driver(FramedStreamDriver):
    """KVH 1750/1775 decoder/encoder.

    Options (``[input.kvh1750]``, :class:`Kvh1750Options`; a dict built in code may hold
    other keys, they are ignored):

    - ``format``: ``"A"`` (default) or ``"B"``
    - ``gyro_output``: ``"rate"`` (default) or ``"delta"`` (delta angle per sample;
      rate = delta * rate_hz)
    - ``gyro_unit``: ``"rad"`` (default) or ``"deg"``, as configured on the unit
    - ``max_gyro_rad_s`` (50), ``max_accel_g`` (50): larger values reject the frame
    - ``temperature_c``: temperature written by :meth:`encode` (default 25)

    ``temperature_c`` attribute: temperature of the last decoded frame, deg C.
    """

    name = "kvh1750"
    Options = Kvh1750Options

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        o = self.options
        self.format = option_choice(o, "format", "A", ("A", "B"))
        self.gyro_output = option_choice(o, "gyro_output", "rate", ("rate", "delta"))
        self.gyro_unit = option_choice(o, "gyro_unit", "rad", ("rad", "deg"))
        self.encode_temperature_c = int(o.get("temperature_c", 25))
        self.temperature_c: float | None = None
        b = self.format == "B"
        self._dtype = DTYPE_B if b else DTYPE_A
        self._header = HEADER_B if b else HEADER_A
        self.lexer = FrameLexer(self._header, self._dtype.itemsize, CRC32_MPEG2)
        self.seq = WrapClock(7)
        self.clock_us = WrapClock(32, backwards=True) if b else None
        # wire gyro value * _gyro_scale = rad/s
        self._gyro_scale = (np.pi / 180.0 if self.gyro_unit == "deg" else 1.0) * (
            self.rate_hz if self.gyro_output == "delta" else 1.0
        )

    def decode_frames(self, frames: np.ndarray) -> Fields:
        rec = frames.view(self._dtype)[:, 0]
        self.temperature_c = float(rec["temp"][-1])
        gyro = rec["gyro"].astype(np.float64)
        if self._gyro_scale != 1.0:  # x * 1.0 is x: the common rate-in-rad output skips a pass
            gyro *= self._gyro_scale
        return Fields(
            gyro=gyro,
            accel=np.multiply(rec["accel"], G0, dtype=np.float64),  # one pass: cast and scale
            status_ok=(rec["status"] & STATUS_ALL_GOOD) == STATUS_ALL_GOOD,
            seq=rec["seq"].astype(np.int64),
            time_us=rec["time_us"].astype(np.int64) if self.format == "B" else None,
        )

    def encode(self, block: ImuBlock) -> bytes:
        """Frames as the unit sends them: counter from ``t_s * rate_hz``, status 0x77
        (0x00 where ``valid`` is False), CRC-32/MPEG-2."""
        k = len(block)
        rec = np.zeros(k, dtype=self._dtype)
        rec["header"] = int.from_bytes(self._header, "big")
        with np.errstate(over="ignore", invalid="ignore"):
            rec["gyro"] = block.gyro_rad_s / self._gyro_scale
            rec["accel"] = block.accel_mps2 / G0
        rec["status"] = np.where(block.valid, STATUS_ALL_GOOD, 0)
        rec["seq"] = counter_of(block.t_s, self.rate_hz, 7)
        if self.format == "B":
            rec["time_us"] = micros_of(block.t_s)
        rec["temp"] = self.encode_temperature_c
        raw = rec.view(np.uint8).reshape(k, self._dtype.itemsize)
        rec["crc"] = CRC32_MPEG2.rows(raw[:, :-4])
        return rec.tobytes()
