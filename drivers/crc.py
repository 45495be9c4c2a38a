"""Table-driven, non-reflected CRCs, scalar and vectorised over many frames.

crccheck / crcmod compute one message per Python call; on the hot path we have
thousands of equal-length frames per buffer, so :meth:`Crc.rows` works one byte
column at a time, each step vectorised over all frames (a 36-byte frame costs 32
numpy steps per buffer, whatever the frame count). For messages of a fixed length m a
CRC is affine over GF(2): crc(msg) = crc(m zero bytes) ^ XOR_i T_i[msg[i]], where T_i[b]
is the register contribution of byte b at position i (init 0, no xorout); the m small
tables (m x 256) are built once per length and each column step is one lookup and one xor.
"""

from __future__ import annotations

import binascii
from collections.abc import Callable
from typing import Any

import numpy as np

# Below this many frames 32+ numpy calls cost more than one C-backed CRC call per frame.
_VECTOR_MIN_ROWS = 128


class Crc:
    """A non-reflected CRC (``refin = refout = False``) of ``width`` 16 or 32 bits."""

    def __init__(
        self, width: int, poly: int, init: int, xorout: int = 0, fast: Callable[[bytes], int] | None = None
    ) -> None:
        if width not in (16, 32):
            raise ValueError("width must be 16 or 32")
        self.width = width
        self.nbytes = width // 8
        self.mask = (1 << width) - 1
        self.init = init & self.mask
        self.xorout = xorout & self.mask
        self._dtype: Any = np.uint16 if width == 16 else np.uint32  # numpy scalar type
        top = 1 << (width - 1)
        table = []
        for byte in range(256):
            c = byte << (width - 8)
            for _ in range(8):
                c = ((c << 1) ^ poly) if c & top else (c << 1)
            table.append(c & self.mask)
        self._table = table
        self._np_table = np.array(table, dtype=self._dtype)
        self._position_tables: dict[int, tuple[np.ndarray, int]] = {}
        #: scalar CRC for the per-frame path: a C implementation if one exists, else :meth:`calc`
        self.fast = fast or self.calc

    def calc(self, data: bytes) -> int:
        """CRC of one message (pure Python, for short inputs)."""
        c, t, shift, mask = self.init, self._table, self.width - 8, self.mask
        for b in data:
            c = ((c << 8) & mask) ^ t[(c >> shift) ^ b]
        return c ^ self.xorout

    def rows(self, frames: np.ndarray) -> np.ndarray:
        """CRC of each row of a ``(k, m)`` uint8 array, returned as ``(k,)`` ints."""
        frames = np.asarray(frames, dtype=np.uint8)
        k, m = frames.shape
        if k < _VECTOR_MIN_ROWS:
            return np.array([self.fast(r.tobytes()) for r in frames], dtype=self._dtype)
        tables, zeros_crc = self._tables_for(m)
        cols = np.ascontiguousarray(frames.T)  # one contiguous uint8 row per byte position
        c: np.ndarray = np.full(k, zeros_crc, dtype=self._dtype)
        for table, col in zip(tables, cols, strict=False):
            c ^= table.take(col)
        return c

    def _tables_for(self, m: int) -> tuple[np.ndarray, int]:
        """(T, crc of m zero bytes) with T[i, b] the contribution of byte b at position i."""
        got = self._position_tables.get(m)
        if got is None:
            T = np.empty((m, 256), dtype=self._dtype)
            c: Any = self._np_table.copy()  # the last byte: register after one byte b from 0
            for i in range(m - 1, -1, -1):
                T[i] = c
                # one more zero byte after it: c = (c << 8) ^ table[c >> (w - 8)]
                c = (c << self._dtype(8)) ^ self._np_table[c >> (self.width - 8)]
            got = (T, self.calc(bytes(m)))
            self._position_tables[m] = got
        return got


_REVERSE_BITS = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def _crc32_mpeg2_c(data: bytes) -> int:
    # zlib's CRC-32 is the bit-reflected twin of MPEG-2 (same poly and init):
    # reflect the input bytes, undo zlib's final xor, reflect the 32-bit result.
    raw = binascii.crc32(data.translate(_REVERSE_BITS)) ^ 0xFFFFFFFF
    return int.from_bytes(raw.to_bytes(4, "little").translate(_REVERSE_BITS), "big")


def _crc16_ccitt_false_c(data: bytes) -> int:
    return binascii.crc_hqx(data, 0xFFFF)  # crc_hqx is poly 0x1021, unreflected, no xorout


#: CRC-32/MPEG-2: poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, xorout 0 (KVH 1750/1775).
CRC32_MPEG2 = Crc(32, 0x04C11DB7, 0xFFFFFFFF, 0, fast=_crc32_mpeg2_c)
#: CRC-16/CCITT-FALSE (a.k.a. CRC-16/IBM-3740): poly 0x1021, init 0xFFFF, xorout 0.
CRC16_CCITT_FALSE = Crc(16, 0x1021, 0xFFFF, 0, fast=_crc16_ccitt_false_c)
