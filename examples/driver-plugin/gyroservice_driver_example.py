"""gyroservice driver for the EXIMU frame, a small binary IMU format (README.md).

EXIMU frame, 34 bytes, little-endian (offsets 0-based)::

    0   2      sync E5 1A
    2   u8     sequence counter, +1 per sample, wraps at 256
    3   u32    timestamp, µs, wraps at 2**32
    7   3x i32 gyro x, y, z   [counts of gyro_lsb_rad_s]
    19  3x i32 accel x, y, z  [counts of accel_lsb_mps2]
    31  u8     status: bit 0 set = all six sensors valid
    32  u16    CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 0..31

Axes are as mounted on the unit (option ``axes``): FRD (x forward, y right, z down, what
gyroservice uses) or FLU (x forward, y left, z up; y and z are negated on decode).

The whole driver is the frame layout, the scaling and an encoder; finding frames in the
byte stream, CRC rejects, sequence gaps, duplicates, time order and range checks come from
:class:`gyroservice_drivers.framed.FramedStreamDriver`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np

from gyroservice.drivers import Bounded, DriverOptions
from gyroservice.samples import ImuBlock
from gyroservice_drivers.checks import WrapClock
from gyroservice_drivers.crc import CRC16_CCITT_FALSE
from gyroservice_drivers.framed import Fields, FramedStreamDriver, counter_of, micros_of
from gyroservice_drivers.lexer import FrameLexer

SYNC = bytes.fromhex("E51A")
STATUS_VALID = 0x01
DTYPE = np.dtype(
    [
        ("sync", "u1", (2,)),
        ("seq", "u1"),
        ("time_us", "<u4"),
        ("gyro", "<i4", (3,)),
        ("accel", "<i4", (3,)),
        ("status", "u1"),
        ("crc", "<u2"),
    ]
)
assert DTYPE.itemsize == 34
DEFAULT_GYRO_LSB_RAD_S = 1e-9  # +-2.1 rad/s full scale
DEFAULT_ACCEL_LSB_MPS2 = 1e-6  # +-2147 m/s^2 full scale
FLU_TO_FRD = np.array([1.0, -1.0, -1.0])  # a rotation of pi about x: (x, y, z) -> (x, -y, -z)


class ExampleImuOptions(DriverOptions):
    """``[input.example-imu]``: every key optional; unknown keys are refused by name."""

    gyro_lsb_rad_s: Annotated[float, Bounded(1e-12, 1e-3, "rad/s")] | None = None  # rad/s per count
    accel_lsb_mps2: Annotated[float, Bounded(1e-9, 1e-1, "m/s^2")] | None = None  # m/s^2 per count
    axes: Literal["FRD", "FLU"] | None = None  # as mounted on the unit


class ExampleImuDriver(FramedStreamDriver):
    """EXIMU decoder/encoder (module docstring). Options: :class:`ExampleImuOptions`."""

    name = "example-imu"
    Options = ExampleImuOptions

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        o = ExampleImuOptions.model_validate(self.options)  # code that builds the driver directly
        self.gyro_lsb_rad_s = o.gyro_lsb_rad_s or DEFAULT_GYRO_LSB_RAD_S
        self.accel_lsb_mps2 = o.accel_lsb_mps2 or DEFAULT_ACCEL_LSB_MPS2
        self.axes_sign = FLU_TO_FRD if o.axes == "FLU" else np.ones(3)
        self.lexer = FrameLexer(SYNC, DTYPE.itemsize, CRC16_CCITT_FALSE, crc_byteorder="little")
        self.seq = WrapClock(8)
        self.clock_us = WrapClock(32, backwards=True)

    def decode_frames(self, frames: np.ndarray) -> Fields:
        rec = frames.view(DTYPE)[:, 0]
        return Fields(
            gyro=rec["gyro"].astype(np.float64) * (self.gyro_lsb_rad_s * self.axes_sign),
            accel=rec["accel"].astype(np.float64) * (self.accel_lsb_mps2 * self.axes_sign),
            status_ok=(rec["status"] & STATUS_VALID) != 0,
            seq=rec["seq"].astype(np.int64),
            time_us=rec["time_us"].astype(np.int64),
        )

    def encode(self, block: ImuBlock) -> bytes:
        """The frames a unit would send for ``block`` (gyroservice simulate, tests);
        values beyond the int32 range saturate."""
        k = len(block)
        rec = np.zeros(k, dtype=DTYPE)
        rec["sync"] = np.frombuffer(SYNC, dtype=np.uint8)
        rec["seq"] = counter_of(block.t_s, self.rate_hz, 8)
        rec["time_us"] = micros_of(block.t_s)
        rec["gyro"] = _counts(block.gyro_rad_s * self.axes_sign, self.gyro_lsb_rad_s)
        rec["accel"] = _counts(block.accel_mps2 * self.axes_sign, self.accel_lsb_mps2)
        rec["status"] = np.where(block.valid, STATUS_VALID, 0)
        raw = rec.view(np.uint8).reshape(k, DTYPE.itemsize)
        rec["crc"] = CRC16_CCITT_FALSE.rows(raw[:, :-2])
        return rec.tobytes()


def _counts(x: np.ndarray, lsb: float) -> np.ndarray:
    v = np.nan_to_num(np.asarray(x, dtype=np.float64) / lsb, nan=0.0, posinf=2**31 - 1, neginf=-(2**31))
    return np.clip(np.round(v), -(2**31), 2**31 - 1).astype(np.int64)
