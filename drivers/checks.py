"""Helpers for drivers (public, for third-party drivers too): the never-raise guard,
reject accounting, value checks, counter clocks.

Units: rad/s, m/s^2, s.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Concatenate, ParamSpec, TypeVar

import numpy as np

from gyroservice.constants import G0_MPS2
from gyroservice.drivers import Driver, DriverStats
from gyroservice.samples import ImuBlock

log = logging.getLogger("gyroservice_drivers")

G0 = G0_MPS2  # m/s^2 per g (standard gravity, as KVH defines its g)
MAX_GYRO_RAD_S = 50.0
MAX_ACCEL_MPS2 = 50.0 * G0


_P = ParamSpec("_P")
_D = TypeVar("_D", bound="Driver")


def never_raise(method: Callable[Concatenate[_D, _P], ImuBlock]) -> Callable[Concatenate[_D, _P], ImuBlock]:
    """Guard for ``feed``/``feed_can``: a bug costs the buffer, never the stream.

    An exception is logged once, counted in ``stats.flags["internal_error"]``, the driver
    is :meth:`reset` and an empty block returned."""

    @functools.wraps(method)
    def guarded(self: _D, /, *args: _P.args, **kwargs: _P.kwargs) -> ImuBlock:
        try:
            return method(self, *args, **kwargs)
        except Exception:  # the contract is "never raises"
            if not self.stats.flags["internal_error"]:
                log.exception("%s driver: internal error, state reset", self.name)
            self.stats.flags["internal_error"] += 1
            self.reset()
            return ImuBlock.empty()

    return guarded


def reject(stats: DriverStats, checks: list[tuple[str, np.ndarray]], k: int) -> np.ndarray:
    """Give each failing frame the first reason that applies; return the keep mask."""
    anybad = np.logical_or.reduce([bad for _, bad in checks]) if checks else np.zeros(k, dtype=bool)
    if not anybad.any():  # the common case, in one numpy call
        return ~anybad
    keep = np.ones(k, dtype=bool)
    for reason, bad in checks:
        hit = bad & keep
        nhit = int(hit.sum())
        if nhit:
            stats.rejects[reason] += nhit
            keep &= ~hit
    return keep


def value_checks(
    gyro: np.ndarray, accel: np.ndarray, max_gyro: float, max_accel: float
) -> list[tuple[str, np.ndarray]]:
    """``nonfinite`` and ``out_of_range`` masks for (k, 3) gyro [rad/s] / accel [m/s^2]."""
    finite = np.isfinite(gyro).all(axis=1) & np.isfinite(accel).all(axis=1)
    # NaN compares False, so no errstate needed; Inf is caught as nonfinite first
    big = (np.abs(gyro) > max_gyro).any(axis=1) | (np.abs(accel) > max_accel).any(axis=1)
    return [("nonfinite", ~finite), ("out_of_range", big)]


class WrapClock:
    """Unwrap a ``bits``-bit counter (sample counter or µs timestamp) across calls.

    :meth:`update` returns the unwrapped values, the steps taken, a ``dup`` mask
    (same value as the previous frame) and a ``back`` mask. With
    ``backwards=True`` (timestamps) a step of half the range or more reads as going
    backwards; otherwise (sample counters) every step is forward, so a gap of a
    multiple of ``2**bits`` samples is invisible. Duplicates and backward frames
    do not advance the clock; the next frame is measured from them, so a device
    reset costs one frame.
    """

    def __init__(self, bits: int, backwards: bool = False) -> None:
        self.mod = 1 << bits
        self.backwards = backwards
        self.last: int | None = None
        self.value = 0

    def reset(self) -> None:
        self.last = None

    def update(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        raw = np.asarray(raw, dtype=np.int64)
        if raw.size == 0:
            e = np.zeros(0, dtype=bool)
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), e, e
        first = self.last is None
        if self.last is None:
            self.last, self.value = int(raw[0]), int(raw[0])
        step = np.empty_like(raw)
        step[0] = raw[0] - self.last
        np.subtract(raw[1:], raw[:-1], out=step[1:])
        step &= self.mod - 1  # the power-of-two modulus of a negative step, as % gives it
        dup = step == 0
        if first:
            dup[0] = False
        if self.backwards:
            back = step >= self.mod // 2
            skip = dup | back
        else:
            back = np.zeros(raw.shape, dtype=bool)
            skip = dup
        step_eff = np.where(skip, 0, step) if skip.any() else step
        unwrapped = np.cumsum(step_eff)
        unwrapped += self.value
        self.last, self.value = int(raw[-1]), int(unwrapped[-1])
        return unwrapped, step_eff, dup, back


def as_bytes(data: bytes | bytearray | memoryview) -> bytes:
    if isinstance(data, bytes):
        return data
    if isinstance(data, (bytearray, memoryview)):
        return bytes(data)
    raise TypeError(f"expected bytes, got {type(data).__name__}")


def complete_lines(
    tail: bytes, data: bytes | bytearray | memoryview, stats: DriverStats, max_line: int
) -> tuple[list[bytes], bytes]:
    """The complete (LF-terminated) lines of ``tail + data``, unstripped, and the new tail:
    the partial line after the last LF, dropped and counted (``too_long``, its bytes
    skipped) when it is longer than ``max_line`` (an unterminated line that long is garbage,
    not a sample). The line-based stream drivers' byte handling, in one place."""
    buf = tail + as_bytes(data)
    cut = buf.rfind(b"\n") + 1
    tail = buf[cut:]
    if len(tail) > max_line:
        stats.rejects["too_long"] += 1
        stats.bytes_skipped += len(tail)
        tail = b""
    return buf[:cut].split(b"\n"), tail
