"""Offline CSV format: ``t,gx,gy,gz,ax,ay,az``.

t in s, gyro in rad/s, specific force in m/s^2, body axes FRD, one sample per
line, ``\\n`` or ``\\r\\n`` line ends. The header line, blank lines and lines starting
with ``#`` are skipped without counting. All samples are ``valid``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gyroservice.drivers import DriverOptions, StreamDriver
from gyroservice.samples import ImuBlock

from .checks import G0, MAX_ACCEL_MPS2, MAX_GYRO_RAD_S, complete_lines, never_raise, reject, value_checks

HEADER = "t,gx,gy,gz,ax,ay,az"
NCOLS = 7
MAX_LINE = 4096  # a longer unterminated line is garbage, not a sample


class CsvOptions(DriverOptions):
    """``[input.csv]``: only the plausibility limits."""


class CsvDriver(StreamDriver):
    """CSV stream driver.

    Options (``[input.csv]``): ``max_gyro_rad_s`` (50), ``max_accel_g`` (50).
    ``rate_hz`` is not used for decoding (times come from the file).

    Reject reasons: ``columns`` (not 7 fields), ``number`` (a field is not a float),
    ``nonfinite``, ``out_of_range``, ``time_order`` (t not after the previous
    accepted sample), ``too_long`` (unterminated line over 4096 bytes).
    """

    name = "csv"
    Options = CsvOptions

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        self.max_gyro = float(self.options.get("max_gyro_rad_s", MAX_GYRO_RAD_S))
        self.max_accel = float(self.options.get("max_accel_g", MAX_ACCEL_MPS2 / G0)) * G0
        self._tail = b""
        self._last_t = -np.inf
        self._header_written = False

    def reset(self) -> None:
        self._tail = b""
        self._last_t = -np.inf

    @never_raise
    def feed(self, data: bytes) -> ImuBlock:
        lines, self._tail = complete_lines(self._tail, data, self.stats, MAX_LINE)
        lines = [ln.strip() for ln in lines]
        lines = [
            ln for ln in lines if ln and not ln.startswith(b"#") and ln.replace(b" ", b"") != HEADER.encode()
        ]
        if not lines:
            return ImuBlock.empty()
        vals = self._parse(lines)
        if vals.shape[0] == 0:
            return ImuBlock.empty()
        t, g, a = vals[:, 0], vals[:, 1:4], vals[:, 4:7]
        checks = value_checks(g, a, self.max_gyro, self.max_accel)
        checks[0] = ("nonfinite", checks[0][1] | ~np.isfinite(t))
        keep = reject(self.stats, checks, t.size)
        t_ok = np.where(keep, t, -np.inf)
        before = np.maximum.accumulate(np.concatenate(([self._last_t], t_ok[:-1])))
        order_bad = keep & (t <= before)
        if order_bad.any():
            # a rejected sample must not raise the bar for the next one: walk in Python
            keep, last = keep.copy(), self._last_t
            for i in np.flatnonzero(keep):
                if t[i] <= last:
                    keep[i] = False
                    self.stats.rejects["time_order"] += 1
                else:
                    last = t[i]
        if keep.any():
            self._last_t = float(t[keep][-1])
        self.stats.frames_ok += int(keep.sum())
        return ImuBlock(t[keep].copy(), g[keep].copy(), a[keep].copy(), np.ones(int(keep.sum()), dtype=bool))

    def _parse(self, lines: list[bytes]) -> np.ndarray:
        """(k, 7) floats of the well-formed lines; counts ``columns``/``number`` rejects."""
        good = [ln for ln in lines if ln.count(b",") == NCOLS - 1]
        if len(good) != len(lines):
            self.stats.rejects["columns"] += len(lines) - len(good)
        if not good:
            return np.empty((0, NCOLS))
        try:  # fast path: numpy parses all fields in C
            return np.array(b",".join(good).split(b",")).astype(np.float64).reshape(-1, NCOLS)
        except ValueError:
            pass
        rows = []
        for ln in good:
            try:
                rows.append([float(x) for x in ln.split(b",")])
            except ValueError:
                self.stats.rejects["number"] += 1
        return np.array(rows, dtype=np.float64).reshape(-1, NCOLS)

    def encode(self, block: ImuBlock) -> bytes:
        """CSV lines of ``block`` (shortest round-trip float repr); the header on the first call."""
        out = []
        if not self._header_written:
            out.append(HEADER)
            self._header_written = True
        data = np.column_stack([block.t_s, block.gyro_rad_s, block.accel_mps2]).tolist()
        out.extend(",".join(map(repr, row)) for row in data)
        return ("\n".join(out) + "\n").encode() if out else b""
