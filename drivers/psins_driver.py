"""PSINS text IMU stream (``.imu``, the PSINS toolbox's "PSINS-format SIMU log file").

For replaying such a recording through the daemon (``transport = "file"``,
``gyroservice replay FILE.imu``): the first line names the format, comment lines start
with ``%``, three header rows give the attitude, the site and timing (t0, interval in ms,
g) and the scale factors (arcsec and ug*s per count), then one row of gyro x y z and
accelerometer x y z increment counts per sample (PSINS axes X right, Y forward, Z up), an
optional seventh column being the sample's time dither in us. The format is described in
:mod:`gyroservice.io_psins`, which this driver shares its conversions with: sample k at
t0 + k * interval (+ the dither's cumulative sum), each increment divided by its own
interval, body FRD, rad/s and m/s^2. All samples are ``valid``.

The header's site and attitude are not used here: the daemon's site is ``[site]``. The
sample times come from the header's interval, not from ``rate_hz``.

Reject reasons: ``not_psins`` (lines before a first line naming PSINS and SIMU),
``header`` (a header row that is not 6 numbers, or values that cannot be: the stream then
waits for a new header), ``columns`` (a count row that is not 6 or 7 numbers, or changes
their number), ``number`` (a field is not a number), ``nonfinite``, ``out_of_range``,
``time_order`` (a dither that takes the time back), ``too_long`` (an unterminated line over
4096 bytes).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gyroservice.drivers import DriverOptions, StreamDriver
from gyroservice.io_psins import (
    PsinsFormatError,
    PsinsHeader,
    SampleClock,
    counts_to_block,
    parse_header_rows,
)
from gyroservice.samples import ImuBlock

from .checks import G0, MAX_ACCEL_MPS2, MAX_GYRO_RAD_S, complete_lines, never_raise, reject, value_checks

MAX_LINE = 4096  # a longer unterminated line is garbage, not a sample


class PsinsOptions(DriverOptions):
    """``[input.psins]``: only the plausibility limits."""


class PsinsDriver(StreamDriver):
    """PSINS ``.imu`` text stream driver (decoding only).

    Options (``[input.psins]``): ``max_gyro_rad_s`` (50), ``max_accel_g`` (50).
    """

    name = "psins"
    Options = PsinsOptions

    def __init__(self, rate_hz: float, options: dict[str, Any] | None = None) -> None:
        super().__init__(rate_hz, options)
        self.max_gyro = float(self.options.get("max_gyro_rad_s", MAX_GYRO_RAD_S))
        self.max_accel = float(self.options.get("max_accel_g", MAX_ACCEL_MPS2 / G0)) * G0
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next bytes must start with the format line and header."""
        self._tail = b""
        self._named = False  # the first line naming PSINS and SIMU was seen
        self._head: list[list[float]] = []
        self.header: PsinsHeader | None = None
        self._clock: SampleClock | None = None
        self._ncols: int | None = None
        self._last_t = -np.inf

    @never_raise
    def feed(self, data: bytes) -> ImuBlock:
        lines, self._tail = complete_lines(self._tail, data, self.stats, MAX_LINE)
        i = 0
        while self.header is None and i < len(lines):  # the format line and the header, line by line
            self._header_line(lines[i].strip())
            i += 1
        rows = [ln.strip() for ln in lines[i:]]
        rows = [ln for ln in rows if ln and not ln.startswith(b"%")]
        if self.header is None or not rows:
            return ImuBlock.empty()
        counts, parsed = self._parse(rows)
        if counts.shape[0] == 0:
            return ImuBlock.empty()
        clock = self._clock
        assert clock is not None
        if counts.shape[1] == 7:  # an unknown dither must not poison the clock: its row is dropped below
            bad = ~np.isfinite(counts[:, 6])
            if bad.any():
                counts[bad, 6] = 0.0
                counts[bad & parsed, 0] = np.nan
        t, dt = clock.times(counts)  # every count row is a sample slot, a malformed one too
        counts, t, dt = counts[parsed], t[parsed], dt[parsed]
        in_order = self._in_order(t)
        if not in_order.all():  # a dither that takes the time back: drop those rows
            self.stats.rejects["time_order"] += int((~in_order).sum())
            counts, t, dt = counts[in_order], t[in_order], dt[in_order]
        if counts.shape[0] == 0:
            return ImuBlock.empty()
        block = counts_to_block(self.header, counts, t, dt)
        keep = reject(
            self.stats,
            value_checks(block.gyro_rad_s, block.accel_mps2, self.max_gyro, self.max_accel),
            len(block),
        )
        if keep.any():
            self._last_t = float(block.t_s[keep][-1])
        self.stats.frames_ok += int(keep.sum())
        return block if keep.all() else block.select(keep)

    def _in_order(self, t: np.ndarray) -> np.ndarray:
        """Rows whose time is after every earlier row passed on (a dropped row does not
        raise the bar)."""
        ok = np.diff(np.concatenate([[self._last_t], t])) > 0
        if ok.all():
            return ok
        ok, last = np.zeros(t.size, dtype=bool), self._last_t
        for i, ti in enumerate(t):
            if ti > last:
                ok[i], last = True, float(ti)
        return ok

    def _header_line(self, line: bytes) -> None:
        if not self._named:
            if b"PSINS" in line and b"SIMU" in line:
                self._named = True
            elif line:
                self.stats.rejects["not_psins"] += 1
                self.stats.bytes_skipped += len(line)
            return
        if not line or line.startswith(b"%"):
            return
        try:
            vals = [float(x) for x in line.split()]
        except ValueError:
            vals = []
        if len(vals) not in (6, 7):
            self.stats.rejects["header"] += 1
            return
        self._head.append(vals)
        if len(self._head) == 3:
            try:
                self.header = parse_header_rows(self._head)
            except PsinsFormatError:
                self.stats.rejects["header"] += 1
                self._head = []
                return
            self._clock = SampleClock(self.header)

    def _parse(self, rows: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
        """(k, 6|7) floats of the rows (NaN for a malformed one) and the mask of the rows
        that parsed; counts ``columns``/``number`` rejects."""
        widths = np.array([len(r.split()) for r in rows])
        if self._ncols is None:
            first = widths[np.isin(widths, (6, 7))]
            if first.size == 0:
                self.stats.rejects["columns"] += len(rows)
                return np.empty((0, 6)), np.zeros(0, dtype=bool)
            self._ncols = int(first[0])
        ncols = self._ncols
        parsed = widths == ncols
        n_bad = int((~parsed).sum())
        if n_bad:
            self.stats.rejects["columns"] += n_bad
        out = np.full((len(rows), ncols), np.nan)
        idx = np.flatnonzero(parsed)
        try:  # fast path: numpy parses all fields in C
            out[idx] = np.array(b" ".join(rows[i] for i in idx).split()).astype(np.float64).reshape(-1, ncols)
        except ValueError:
            for i in idx:
                try:
                    out[i] = [float(x) for x in rows[i].split()]
                except ValueError:
                    self.stats.rejects["number"] += 1
                    parsed[i] = False
        return out, parsed
