"""The base of fixed-length binary stream drivers (KVH 1750, FOG100, third-party units).

A subclass builds a :class:`~gyroservice_drivers.lexer.FrameLexer` (header, length, CRC) and
implements :meth:`FramedStreamDriver.decode_frames`; the base does the rest: lexing,
sequence-counter gaps, duplicates, time order, value checks, reject counting.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np

from gyroservice.drivers import StreamDriver
from gyroservice.samples import ImuBlock

from .checks import G0, MAX_ACCEL_MPS2, MAX_GYRO_RAD_S, WrapClock, as_bytes, never_raise, reject, value_checks
from .lexer import FrameLexer


@dataclass
class Fields:
    """Decoded frames, SI units: gyro (k,3) rad/s, accel (k,3) m/s^2."""

    gyro: np.ndarray
    accel: np.ndarray
    status_ok: np.ndarray  # (k,) bool
    seq: np.ndarray  # (k,) raw sequence counter
    time_us: np.ndarray | None = None  # (k,) raw uint32 µs timestamp, if the format has one


class FramedStreamDriver(StreamDriver):
    """A stream driver over the central :class:`FrameLexer`; subclasses define the frame.

    In ``__init__`` (after ``super().__init__``) a subclass sets ``self.lexer``, ``self.seq``
    (the :class:`WrapClock` of the frame's sequence counter) and, if frames carry a µs
    timestamp, ``self.clock_us``; and it implements the template method
    :meth:`decode_frames`. Time is the unwrapped µs timestamp when there is one, else the
    unwrapped counter / ``rate_hz``. Options ``max_gyro_rad_s`` / ``max_accel_g`` set the
    plausibility limits (frames beyond them are rejected as ``out_of_range``).

    Rejects: ``crc`` (a header whose frame fails its CRC), ``duplicate`` (counter or
    timestamp repeated), ``time_order`` (timestamp went back), ``nonfinite``,
    ``out_of_range``. ``stats.gaps`` counts samples missing by the counter.
    """

    lexer: FrameLexer
    seq: WrapClock
    clock_us: WrapClock | None = None

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        if not (self.rate_hz > 0 and np.isfinite(self.rate_hz)):
            raise ValueError("rate_hz must be positive")
        self.max_gyro = float(self.options.get("max_gyro_rad_s", MAX_GYRO_RAD_S))
        self.max_accel = float(self.options.get("max_accel_g", MAX_ACCEL_MPS2 / G0)) * G0

    @abc.abstractmethod
    def decode_frames(self, frames: np.ndarray) -> Fields:
        """Decode ``frames``, a (k, length) uint8 array of frames whose CRC checked, to SI."""

    def reset(self) -> None:
        """Forget partial frames and counter history (stats are kept)."""
        self.lexer.reset()
        self.seq.reset()
        if self.clock_us is not None:
            self.clock_us.reset()

    def bytes_wanted(self, samples: int) -> int | None:
        return max(1, samples * self.lexer.length - self.lexer.pending)

    @never_raise
    def feed(self, data: bytes) -> ImuBlock:
        scan = self.lexer.push(as_bytes(data))
        st = self.stats
        st.bytes_skipped += scan.bytes_skipped
        if scan.crc_rejects:
            st.rejects["crc"] += scan.crc_rejects
        k = scan.frames.shape[0]
        if k == 0:
            return ImuBlock.empty()
        f = self.decode_frames(scan.frames)

        # every CRC-valid frame advances the counter, so gaps = frames lost on the link
        n, step, dup, _ = self.seq.update(f.seq)
        if step.size and step.max() > 1:
            st.gaps += int((step[step > 1] - 1).sum())
        # whole-block test for the clean case first (a NaN max compares False, so it fails too)
        fine = (
            np.abs(f.gyro).max() <= self.max_gyro
            and np.abs(f.accel).max() <= self.max_accel
            and not dup.any()
        )
        if self.clock_us is not None:
            if f.time_us is None:
                raise ValueError(f"{self.name}: decode_frames gave no time_us but the driver has clock_us")
            us, _, udup, back = self.clock_us.update(f.time_us)
            fine = fine and not (udup.any() or back.any())
            t = us * 1e-6
        else:
            t = n / self.rate_hz
        gyro, accel, valid = f.gyro, f.accel, f.status_ok
        if not fine:
            checks = value_checks(f.gyro, f.accel, self.max_gyro, self.max_accel)
            checks.append(("duplicate", dup))
            if self.clock_us is not None:
                checks += [("duplicate", udup), ("time_order", back)]
            keep = reject(st, checks, k)
            t, gyro, accel, valid = t[keep], gyro[keep], accel[keep], valid[keep]
        st.frames_ok += int(t.size)
        if not valid.all():
            st.flags["status_invalid"] += int((~valid).sum())
        return ImuBlock(
            np.ascontiguousarray(t, dtype=np.float64),
            np.ascontiguousarray(gyro, dtype=np.float64),
            np.ascontiguousarray(accel, dtype=np.float64),
            np.ascontiguousarray(valid, dtype=bool),
        )


def counter_of(t_s: np.ndarray, rate_hz: float, bits: int) -> np.ndarray:
    """Sequence counter a unit running at ``rate_hz`` shows at times ``t_s``."""
    return np.round(np.asarray(t_s, dtype=np.float64) * rate_hz).astype(np.int64) % (1 << bits)


def micros_of(t_s: np.ndarray) -> np.ndarray:
    """uint32 µs timestamp (wrapping) of times ``t_s``."""
    return np.round(np.asarray(t_s, dtype=np.float64) * 1e6).astype(np.int64) % (1 << 32)


def option_choice(options: dict[str, Any], key: str, default: str, choices: tuple[str, ...]) -> str:
    v = str(options.get(key, default)).strip()
    for c in choices:
        if v.lower() == c.lower():
            return c
    raise ValueError(f"option {key}={v!r}: expected one of {', '.join(choices)}")
