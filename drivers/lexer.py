"""Fixed-length, header + CRC framed binary lexer, vectorised over whole buffers.

Semantics are those of gpsd's packet lexer, applied to a buffer at once:
walk from the start, hunt for the header; a complete frame whose CRC checks is
taken and the walk continues after it; on CRC failure the walk advances ONE
byte past the header start and hunts again (so a good frame overlapping a false
header is still found). Two exceptions, where an accepted frame yields to a valid
frame that overlaps it (a truncated copy whose missing CRC bytes equal the bytes that
follow): a frame whose last bytes are the next valid frame's header, and a byte-identical
repeat of the last frame. An incomplete frame at the end is kept for the next
call, as are the last ``len(header) - 1`` bytes (a possibly split header).

A clean stream (back-to-back frames from the first header on, all checking) is taken
in one reshape. Otherwise the walk is computed without a per-byte loop: all header positions are found
with numpy, all complete candidates are CRC-checked together, and since only an
accepted frame consumes more than one byte, the walk reduces to dropping the
candidates that fall inside an accepted frame. Accepted frames only overlap each
other with a CRC collision or crafted input; that case falls back to a Python walk
over the CRC-valid candidates.

Small buffers (a serial read of up to 128 frames) go through :func:`python_scan`, the
same walk byte-hunting with ``bytes.find``: numpy's per-call overhead would
dominate there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .crc import Crc

ByteOrder = Literal["big", "little"]


@dataclass
class Scan:
    """Result of one :meth:`FrameLexer.push`."""

    frames: np.ndarray  # (k, length) uint8, the accepted frames in stream order
    crc_rejects: int  # header candidates walked over whose CRC failed
    bytes_skipped: int  # bytes dropped that were not part of an accepted frame


class FrameLexer:
    """Split a byte stream into ``length``-byte frames starting with ``header``.

    The CRC (``crc``) covers every byte before it and sits in the last
    ``crc.nbytes`` bytes of the frame, in ``crc_byteorder``.
    """

    def __init__(self, header: bytes, length: int, crc: Crc, crc_byteorder: ByteOrder = "big") -> None:
        header = bytes(header)
        if not 1 <= len(header) < length - crc.nbytes:
            raise ValueError("header must be non-empty and shorter than the frame payload")
        if crc_byteorder not in ("big", "little"):
            raise ValueError("crc_byteorder must be 'big' or 'little'")
        self.header = header
        self.length = int(length)
        self.crc = crc
        self.crc_byteorder = crc_byteorder
        self._hdr = np.frombuffer(header, dtype=np.uint8)
        self._crc_dtype = np.dtype(("<" if crc_byteorder == "little" else ">") + f"u{crc.nbytes}")
        self._tail = b""
        # the header and the CRC field of a frame as two integers, for the clean-stream test
        # (one comparison per frame instead of one per byte); None for a header of another width
        self._words: tuple[np.dtype, int] | None = None
        if len(header) in (1, 2, 4, 8):
            words = np.dtype(
                {
                    "names": ["header", "crc"],
                    "formats": [f"<u{len(header)}", self._crc_dtype],
                    "offsets": [0, self.length - crc.nbytes],
                    "itemsize": self.length,
                }
            )
            self._words = (words, int.from_bytes(header, "little"))
        # below ~100-200 frames numpy's fixed per-call cost exceeds the per-frame walk
        self._small = 128 * self.length

    def reset(self) -> None:
        self._tail = b""

    @property
    def pending(self) -> int:
        """Bytes held back for the next call."""
        return len(self._tail)

    def push(self, data: bytes) -> Scan:
        buf = self._tail + bytes(data) if self._tail else bytes(data)
        frames, crc_bad, keep_from = self._scan(buf)
        self._tail = buf[keep_from:]
        return Scan(frames, crc_bad, keep_from - frames.shape[0] * self.length)

    # ------------------------------------------------------------------
    def _scan(self, buf: bytes) -> tuple[np.ndarray, int, int]:
        if len(buf) <= self._small:
            frames, bad, keep_from = python_scan(
                buf, self.header, self.length, self.crc.fast, self.crc.nbytes, self.crc_byteorder
            )
            arr = np.frombuffer(b"".join(frames), dtype=np.uint8).reshape(len(frames), self.length)
            return arr, bad, keep_from
        return self._scan_vectorised(buf)

    def _scan_back_to_back(self, buf: bytes, a: np.ndarray) -> tuple[np.ndarray, int, int] | None:
        """The clean stream at once: from the first header on, back-to-back frames that
        all carry the header and check (the walk then takes exactly these: each search
        for the next header stops at the next frame). None for anything else, including
        two identical frames in a row (the walk's repeat rule needs a look): the full
        walk decides."""
        L, H, nb = self.length, self._hdr.size, self.crc.nbytes
        p0 = buf.find(self.header)
        k = (len(buf) - p0) // L if p0 >= 0 else 0
        if k < 2:
            return None
        rows = a[p0 : p0 + k * L].reshape(k, L)
        if self._words is not None:
            words, header = self._words
            w = a[p0 : p0 + k * L].view(words)
            got = w["crc"]
            if not (w["header"] == header).all() or not (self.crc.rows(rows[:, :-nb]) == got).all():
                return None
            if (got[1:] == got[:-1]).any():
                return None
        else:
            if not (rows[:, :H] == self._hdr).all() or not self._crc_ok(rows).all():
                return None
            crc = rows[:, -nb:]
            if (crc[1:] == crc[:-1]).all(axis=1).any():
                return None
        end = p0 + k * L
        j = buf.find(self.header, end)  # an incomplete frame in the tail waits for more bytes
        return rows, 0, (j if j >= 0 else max(end, len(buf) - H + 1))

    def _scan_vectorised(self, buf: bytes) -> tuple[np.ndarray, int, int]:
        L, H = self.length, self._hdr.size
        a = np.frombuffer(buf, dtype=np.uint8)
        fast = self._scan_back_to_back(buf, a)
        if fast is not None:
            return fast
        n = a.size
        empty = np.empty((0, L), dtype=np.uint8)
        if n < H:
            return empty, 0, 0
        m = a[: n - H + 1] == self._hdr[0]
        for i in range(1, H):
            m &= a[i : n - H + 1 + i] == self._hdr[i]
        cand = np.flatnonzero(m)
        complete = cand[cand <= n - L]
        incomplete = cand[cand > n - L]

        if complete.size:
            rows = sliding_window_view(a, L)[complete]  # fancy index: a (k, L) copy
            ok = self._crc_ok(rows)
        else:
            rows, ok = empty, np.zeros(0, dtype=bool)
        good = np.flatnonzero(ok)
        pos = complete[good]
        if pos.size > 1 and np.any(np.diff(pos) < L):
            keep = self._walk(pos, rows[good])
            good, pos = good[keep], pos[keep]
        ends = pos + L

        bad = complete[~ok]
        if bad.size and pos.size:
            j = np.searchsorted(pos, bad, side="right") - 1
            inside = (j >= 0) & (bad < ends[np.maximum(j, 0)])
            bad = bad[~inside]

        end = int(ends[-1]) if pos.size else 0
        later = incomplete[incomplete >= end]
        keep_from = int(later[0]) if later.size else max(end, n - H + 1)
        return rows[good], int(bad.size), keep_from

    def _crc_ok(self, rows: np.ndarray) -> np.ndarray:
        nb = self.crc.nbytes
        got = np.ascontiguousarray(rows[:, -nb:]).view(self._crc_dtype)[:, 0]
        ok: np.ndarray = self.crc.rows(rows[:, :-nb]) == got
        return ok

    def _walk(self, pos: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Indices of the CRC-valid candidates a sequential walk accepts (see python_scan
        for the two exceptions where an accepted frame yields to an overlapping one)."""
        keep, end = [], -1
        for i, p in enumerate(pos.tolist()):
            if p >= end:
                keep.append(i)
                end = p + self.length
            elif p >= end - self._hdr.size or (
                len(keep) >= 2 and np.array_equal(rows[keep[-1]], rows[keep[-2]])
            ):
                keep[-1] = i
                end = p + self.length
        return np.array(keep, dtype=np.intp)


def python_scan(
    buf: bytes,
    header: bytes,
    length: int,
    crc_fn: Callable[[bytes], int],
    crc_nbytes: int,
    crc_byteorder: ByteOrder = "big",
) -> tuple[list[bytes], int, int]:
    """The gpsd-style walk, frame by frame; also the oracle the tests check the vectorised walk against.

    Returns ``(frames: list[bytes], crc_rejects, keep_from)``.
    """
    frames: list[bytes] = []
    bad, i, n, H, nb = 0, 0, len(buf), len(header), crc_nbytes
    while True:
        j = buf.find(header, i)
        if j < 0:
            return frames, bad, max(i, n - H + 1)
        if j + length > n:
            return frames, bad, j
        frame = buf[j : j + length]
        if crc_fn(frame[:-nb]) == int.from_bytes(frame[-nb:], crc_byteorder):
            # A valid frame whose last bytes are the header of another valid frame is a
            # truncated copy (garbage, a repeat of any earlier frame) whose missing CRC
            # bytes happen to equal that header's first bytes (1 in 256 per byte): the
            # later frame wins. A real frame cannot end inside the next one's header.
            if (k := _valid_in_tail(buf, j, header, length, crc_fn, nb, crc_byteorder)) is not None:
                i = k
                continue
            if frames and frame == frames[-1]:
                # A byte-identical repeat of the last frame that overlaps a valid frame is a
                # truncated repeat whose missing CRC byte happened to equal the next frame's
                # first byte (1 in 256 truncations): the repeat is garbage, the frame wins.
                k = buf.find(header, j + 1, j + length + H - 1)
                if k >= 0 and k + length <= n:
                    nxt = buf[k : k + length]
                    if crc_fn(nxt[:-nb]) == int.from_bytes(nxt[-nb:], crc_byteorder):
                        i = k
                        continue
            frames.append(frame)
            i = j + length
        else:
            bad += 1
            i = j + 1


def _valid_in_tail(
    buf: bytes,
    j: int,
    header: bytes,
    length: int,
    crc_fn: Callable[[bytes], int],
    nb: int,
    crc_byteorder: ByteOrder,
) -> int | None:
    """Start of the first complete CRC-valid frame whose header begins in the last
    ``len(header)`` bytes of the frame at ``j``, or None."""
    H, n = len(header), len(buf)
    k = buf.find(header, j + length - H, j + length + H - 1)
    while 0 <= k < j + length and k + length <= n:
        nxt = buf[k : k + length]
        if crc_fn(nxt[:-nb]) == int.from_bytes(nxt[-nb:], crc_byteorder):
            return k
        k = buf.find(header, k + 1, j + length + H - 1)
    return None
