"""GEM Elettronica FOG100 raw-data frame -- ASSUMED layout.

GEM publishes no interface control document for the FOG100's raw IMU output
(only its IEC 61162 heading sentences are standard). The layout below is an
assumption of this project, made configurable so that a field engineer can match
the real unit through ``[input.fog100]`` options without touching code.

Default frame, 35 bytes, big-endian (offsets 0-based)::

    0   2     sync AA 55                                   option sync
    2   u16   sequence counter, wraps at 65536
    4   u32   timestamp, µs, wraps at 2**32
    8   3x i32 gyro x, y, z  * gyro_lsb  [rad/s]           option value_type, gyro_lsb
    20  3x i32 accel x, y, z * accel_lsb [m/s^2]           option accel_lsb
    32  u8    status: bits 0-2 gyro valid, bits 4-6 accel valid (0x77 all good)
    33  u16   CRC-16/CCITT-FALSE of bytes 0..32            option crc ("crc32": u32 CRC-32/MPEG-2)

With ``value_type = "float32"`` the six values are IEEE float32 (still times the
LSB options, which then default to 1.0). All multi-byte fields, CRC included, follow
option ``byteorder``. Time is the unwrapped µs timestamp; gaps and duplicates come
from the sequence counter.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Annotated, Any, Literal, SupportsInt, cast

import numpy as np
from pydantic import field_validator, model_validator

from gyroservice.drivers import Bounded, DriverOptions
from gyroservice.samples import ImuBlock

from .checks import WrapClock
from .crc import CRC16_CCITT_FALSE, CRC32_MPEG2
from .framed import Fields, FramedStreamDriver, counter_of, micros_of, option_choice
from .lexer import FrameLexer

SYNONYMS = {"endianness": "byteorder", "gyro_lsb_rad_s": "gyro_lsb", "accel_lsb_mps2": "accel_lsb"}
DEFAULT_SYNC = bytes.fromhex("AA55")
DEFAULT_GYRO_LSB = 1e-9  # rad/s per count: +-2.147 rad/s range
DEFAULT_ACCEL_LSB = 1e-6  # m/s^2 per count: +-2147 m/s^2 range, 0.1 ug resolution


def _parse_sync(v: str | bytes | bytearray | Iterable[SupportsInt]) -> bytes:
    if isinstance(v, (bytes, bytearray)):
        b = bytes(v)
    elif isinstance(v, str):
        b = bytes.fromhex(v.replace("0x", "").replace(" ", "").replace(":", ""))
    else:
        b = bytes(int(x) & 0xFF for x in v)
    if not 1 <= len(b) <= 8:
        raise ValueError('option sync: 1 to 8 bytes, e.g. "AA55"')
    return b


class Fog100Options(DriverOptions):
    """``[input.fog100]`` (see :class:`Fog100Driver`); the aliases of :data:`SYNONYMS`
    are accepted and must agree with their key."""

    sync: str | list[int] | None = None
    endianness: Literal["big", "little"] | None = None
    byteorder: Literal["big", "little"] | None = None
    value_type: Literal["int32", "float32"] | None = None
    crc: Literal["crc16", "crc32"] | None = None
    # one count of the frame's int32 (or the float32 scale, 1.0): 1e-12 rad/s is far
    # finer than any FOG's resolution, 1 rad/s per count far coarser than any IMU's
    gyro_lsb_rad_s: Annotated[float, Bounded(1e-12, 1, "rad/s")] | None = None
    gyro_lsb: Annotated[float, Bounded(1e-12, 1, "rad/s")] | None = None
    accel_lsb_mps2: Annotated[float, Bounded(1e-12, 10, "m/s^2")] | None = None
    accel_lsb: Annotated[float, Bounded(1e-12, 10, "m/s^2")] | None = None
    status_ok_mask: Annotated[int, Bounded(0, 255)] | None = None  # the status byte

    @field_validator("sync")
    @classmethod
    def _sync(cls, v: str | list[int] | None) -> str | list[int] | None:
        if v is None:
            return v
        if isinstance(v, list):
            if not 1 <= len(v) <= 8 or not all(0 <= b <= 255 for b in v):
                raise ValueError(f"must be 1 to 8 byte values 0..255 (got {v!r})")
            return v
        s = v.replace("0x", "").replace("0X", "").replace(" ", "").replace(":", "")
        try:
            n = len(bytes.fromhex(s))
        except ValueError:
            n = 0
        if not 1 <= n <= 8:
            raise ValueError(
                f"must be a hex string of 1 to 8 whole bytes, e.g. 'A55A' or '0xA5 0x5A' (got {v!r})"
            )
        return v

    @model_validator(mode="after")
    def _synonyms(self) -> Fog100Options:
        for a, b in SYNONYMS.items():
            va, vb = getattr(self, a), getattr(self, b)
            if va is not None and vb is not None and va != vb:
                raise ValueError(f"{b}: conflicts with {a} (same setting): {vb!r} != {va!r}")
        return self

    def driver_dict(self) -> dict[str, Any]:
        d = super().driver_dict()
        for a, b in SYNONYMS.items():
            if a in d or b in d:
                d[a] = d[b] = d.get(a, d.get(b))
        return d


class Fog100Driver(FramedStreamDriver):
    """FOG100 decoder/encoder for the assumed frame (see module docstring).

    Options (``[input.fog100]``, :class:`Fog100Options`; in a dict built in code other
    keys are ignored):

    - ``sync``: header bytes, hex string (``"AA55"``) or list of ints
    - ``byteorder`` (alias ``endianness``): ``"big"`` (default) or ``"little"``
    - ``value_type``: ``"int32"`` (default) or ``"float32"``
    - ``gyro_lsb`` (alias ``gyro_lsb_rad_s``): rad/s per count (default 1e-9; 1.0 for float32)
    - ``accel_lsb`` (alias ``accel_lsb_mps2``): m/s^2 per count (default 1e-6; 1.0 for float32)
    - ``crc``: ``"crc16"`` (CRC-16/CCITT-FALSE, default) or ``"crc32"`` (CRC-32/MPEG-2)
    - ``status_ok_mask``: bits that must all be set for ``valid`` (default 0x77)
    - ``max_gyro_rad_s`` (50), ``max_accel_g`` (50)
    """

    name = "fog100"
    Options = Fog100Options

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        o = self.options
        for alias, key in SYNONYMS.items():
            if alias in o:
                if key in o and o[key] != o[alias]:
                    raise ValueError(f"options {alias} and {key} are the same setting and disagree")
                o.setdefault(key, o[alias])
        self.sync = _parse_sync(o.get("sync", DEFAULT_SYNC))
        self.byteorder = cast(
            Literal["big", "little"],  # one of the choices given
            option_choice(o, "byteorder", "big", ("big", "little")),
        )
        self.value_type = option_choice(o, "value_type", "int32", ("int32", "float32"))
        self.crc_kind = option_choice(o, "crc", "crc16", ("crc16", "crc32"))
        is_float = self.value_type == "float32"
        self.gyro_lsb = float(o.get("gyro_lsb", 1.0 if is_float else DEFAULT_GYRO_LSB))
        self.accel_lsb = float(o.get("accel_lsb", 1.0 if is_float else DEFAULT_ACCEL_LSB))
        if not (self.gyro_lsb > 0 and self.accel_lsb > 0):
            raise ValueError("gyro_lsb and accel_lsb must be positive")
        self.status_ok_mask = int(o.get("status_ok_mask", 0x77)) & 0xFF
        e = ">" if self.byteorder == "big" else "<"
        crc = CRC32_MPEG2 if self.crc_kind == "crc32" else CRC16_CCITT_FALSE
        self._crc = crc
        v = e + ("f4" if is_float else "i4")
        self._dtype = np.dtype(
            [
                ("sync", "u1", (len(self.sync),)),
                ("seq", e + "u2"),
                ("time_us", e + "u4"),
                ("gyro", v, (3,)),
                ("accel", v, (3,)),
                ("status", "u1"),
                ("crc", e + f"u{crc.nbytes}"),
            ]
        )
        self.lexer = FrameLexer(self.sync, self._dtype.itemsize, crc, self.byteorder)
        self.seq = WrapClock(16)
        self.clock_us = WrapClock(32, backwards=True)

    @property
    def frame_length(self) -> int:
        return self._dtype.itemsize

    def decode_frames(self, frames: np.ndarray) -> Fields:
        rec = frames.view(self._dtype)[:, 0]
        m = self.status_ok_mask
        return Fields(
            gyro=rec["gyro"].astype(np.float64) * self.gyro_lsb,
            accel=rec["accel"].astype(np.float64) * self.accel_lsb,
            status_ok=(rec["status"] & m) == m,
            seq=rec["seq"].astype(np.int64),
            time_us=rec["time_us"].astype(np.int64),
        )

    def _to_wire(self, x: np.ndarray, lsb: float) -> np.ndarray:
        v = np.asarray(x, dtype=np.float64) / lsb
        if self.value_type == "float32":
            return v
        # an integer field cannot carry NaN/Inf: saturate as a real ADC would
        v = np.nan_to_num(v, nan=0.0, posinf=2**31 - 1, neginf=-(2**31))
        return np.clip(np.round(v), -(2**31), 2**31 - 1).astype(np.int64)

    def encode(self, block: ImuBlock) -> bytes:
        """Frames of ``block``: counter ``t_s * rate_hz``, µs timestamp from ``t_s``,
        status 0x77 (0x00 where ``valid`` is False)."""
        k = len(block)
        rec = np.zeros(k, dtype=self._dtype)
        rec["sync"] = np.frombuffer(self.sync, dtype=np.uint8)
        rec["seq"] = counter_of(block.t_s, self.rate_hz, 16)
        rec["time_us"] = micros_of(block.t_s)
        with np.errstate(over="ignore", invalid="ignore"):  # float32 overflow -> inf, on purpose
            rec["gyro"] = self._to_wire(block.gyro_rad_s, self.gyro_lsb)
            rec["accel"] = self._to_wire(block.accel_mps2, self.accel_lsb)
        rec["status"] = np.where(block.valid, 0x77 | self.status_ok_mask, 0)
        nb = self._crc.nbytes
        raw = rec.view(np.uint8).reshape(k, self._dtype.itemsize)
        rec["crc"] = self._crc.rows(raw[:, :-nb])
        return rec.tobytes()
