"""The PSINS toolbox's compact text IMU format (``.imu``, "PSINS-format SIMU log file").

A recording of a strapdown unit as integer increment counts, written by the PSINS
toolbox (Gongmin Yan, BSD-2), whose demos ship a real ring-laser-gyro recording in it.
The layout, as the toolbox writes it:

- comment lines starting with ``%``; the first names the format ("PSINS ... SIMU");
- header row 1: pitch, roll, yaw (deg), VE, VN, VU (m/s): the initial attitude and
  velocity, "maybe inaccurate"; PSINS's attitude is of the body X-right Y-forward Z-up
  (RFU) in East-North-Up, its yaw counter-clockwise positive (west of north);
- header row 2: latitude, longitude (deg), height (m), t0 (s), sampling interval (ms),
  g (m/s^2);
- header row 3: scale factors per count: gyro x, y, z in arcsec, accelerometer x, y, z
  in ug*s, where ug is 1e-6 of the header's g (the toolbox reads them so);
- then one row per sample: gyro x, y, z and accelerometer x, y, z increment counts over
  the interval, and optionally a seventh column, the time dither of the sample in us.
  The counts are the differences of the rounded cumulative sums (the remainder is
  carried: the sum over any stretch of rows is within one count of the true increment).
  Sample k (k = 1, 2, ...) is at t0 + k * interval (+ the dither's cumulative sum).
  The header rows of a dithered file carry a trailing 0.

What the reader gives: :class:`PsinsHeader` (site, the header's attitude as a true
heading, roll and pitch of the body FRD, velocity NED, scale factors) and
:class:`~gyroservice.samples.ImuBlock` blocks in the project's units and frame: each
increment divided by its sample interval, rad/s and m/s^2, body axes FRD (forward =
PSINS y, right = PSINS x, down = -PSINS z). Like the CSV reader it is strict: a problem
raises :class:`PsinsFormatError` naming the line, memory stays O(chunk_rows), lines of at
most MAX_LINE_BYTES.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator, cast

import numpy as np

from .constants import RAD_PER_ARCSEC
from .earth import Site
from .errors import GyroserviceError
from .safe_io import UnsafeFileError, capped_lines, open_regular
from .samples import ImuBlock

#: Longest line read: 7 numbers of a count row or a header row are far below this.
MAX_LINE_BYTES = 4096

#: Body FRD axis i is PSINS RFU axis FRD_FROM_RFU[i] times FRD_SIGN[i].
FRD_FROM_RFU = (1, 0, 2)
FRD_SIGN = np.array([1.0, 1.0, -1.0])


class PsinsFormatError(GyroserviceError, ValueError):
    """The file is not a readable PSINS-format SIMU file: the message names the line."""


@dataclass(frozen=True)
class PsinsHeader:
    """The three header rows of a PSINS ``.imu`` file, in the project's conventions.

    ``yaw_ccw_deg`` is PSINS's own yaw (counter-clockwise positive, of the forward axis);
    ``heading_deg`` the true heading of the body forward axis, clockwise from north in
    [0, 360): -yaw. ``roll_deg`` and ``pitch_deg`` are those of the body FRD (PSINS's
    roll about forward, pitch about right, same signs: right side down and nose up
    positive). ``velocity_ned_mps`` is (VN, VE, -VU). ``gravity_mps2`` is the header's
    g, which also scales the accelerometer counts (ug = 1e-6 g).
    """

    pitch_deg: float
    roll_deg: float
    yaw_ccw_deg: float
    velocity_ned_mps: tuple[float, float, float]
    latitude_deg: float
    longitude_deg: float
    height_m: float
    t0_s: float
    interval_s: float
    gravity_mps2: float
    gyro_scale_arcsec: tuple[float, float, float]
    accel_scale_ug_s: tuple[float, float, float]
    dithered: bool

    @property
    def heading_deg(self) -> float:
        """True heading of the body forward axis, deg in [0, 360): PSINS's yaw negated."""
        return float((-self.yaw_ccw_deg) % 360.0)

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.interval_s

    def gyro_rad_per_count(self) -> np.ndarray:
        """Angle increment per count, rad, PSINS axes x, y, z (RFU)."""
        return np.asarray(self.gyro_scale_arcsec, dtype=float) * RAD_PER_ARCSEC

    def accel_mps_per_count(self) -> np.ndarray:
        """Velocity increment per count, m/s, PSINS axes x, y, z (RFU)."""
        return np.asarray(self.accel_scale_ug_s, dtype=float) * 1e-6 * self.gravity_mps2

    def site(self) -> Site:
        """The header's position as a :class:`~gyroservice.earth.Site`."""
        return Site.from_deg(self.latitude_deg, self.longitude_deg, self.height_m)


def rfu_to_frd(v_rfu: np.ndarray) -> np.ndarray:
    """Vectors (n, 3) in PSINS body axes X-right Y-forward Z-up to body FRD."""
    return np.asarray(v_rfu)[:, FRD_FROM_RFU] * FRD_SIGN


def _numbers(line: str, path: Path, line_no: int, what: str) -> list[float]:
    try:
        vals = [float(x) for x in line.split()]
    except ValueError:
        raise PsinsFormatError(f"{path}: line {line_no}: {what}: not numbers: {line.strip()[:80]!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise PsinsFormatError(f"{path}: line {line_no}: {what}: NaN or infinite value")
    return vals


def parse_header_rows(head: list[list[float]], where: str = "") -> PsinsHeader:
    """The header from its three rows of numbers (6 each, or 7 with the dither column's
    trailing 0); :class:`PsinsFormatError` (prefixed with ``where``) if a value cannot be."""
    pre = f"{where}: " if where else ""
    if len(head) != 3 or any(len(r) not in (6, 7) for r in head):
        raise PsinsFormatError(f"{pre}the header is three rows of 6 numbers")
    if not all(math.isfinite(v) for r in head for v in r):
        raise PsinsFormatError(f"{pre}header: NaN or infinite value")
    (pitch, roll, yaw, ve, vn, vu), pos, sc = head[0][:6], head[1][:6], head[2][:6]
    lat, lon, h, t0, interval_ms, g = pos
    if not -90.0 <= lat <= 90.0:
        raise PsinsFormatError(f"{pre}header row 2: latitude {lat} deg is not between -90 and 90")
    if not interval_ms > 0:
        raise PsinsFormatError(f"{pre}header row 2: sampling interval {interval_ms} ms must be > 0")
    if not 9.0 < g < 10.5:
        raise PsinsFormatError(f"{pre}header row 2: g {g} m/s^2 is not a gravity (9..10.5)")
    if not all(s > 0 for s in sc):
        raise PsinsFormatError(f"{pre}header row 3: scale factors {sc} must all be > 0")
    hdr = PsinsHeader(pitch_deg=pitch, roll_deg=roll, yaw_ccw_deg=yaw, velocity_ned_mps=(vn, ve, 0.0 - vu),
                      latitude_deg=lat, longitude_deg=lon, height_m=h, t0_s=t0, interval_s=interval_ms * 1e-3,
                      gravity_mps2=g, gyro_scale_arcsec=(sc[0], sc[1], sc[2]),
                      accel_scale_ug_s=(sc[3], sc[4], sc[5]), dithered=any(len(r) == 7 for r in head))
    return hdr


def _header(path: Path, rows: Iterator[bytes | None]) -> tuple[PsinsHeader, int]:
    """Parse the comments and the three header rows; returns the header and the number
    of lines consumed."""
    first = next(rows, b"")
    if first is None or b"PSINS" not in first or b"SIMU" not in first:
        raise PsinsFormatError(f"{path}: line 1: not a PSINS-format SIMU file (the first line must name "
                               f"'PSINS' and 'SIMU', as the PSINS toolbox writes it)")
    line_no = 1
    head: list[list[float]] = []
    names = ("header row 1 (pitch, roll, yaw deg, VE, VN, VU m/s)",
             "header row 2 (latitude, longitude deg, height m, t0 s, interval ms, g m/s^2)",
             "header row 3 (gyro scale arcsec x3, accelerometer scale ug*s x3)")
    while len(head) < 3:
        raw = next(rows, b"")
        line_no += 1
        if raw is None:
            raise PsinsFormatError(f"{path}: line {line_no}: longer than {MAX_LINE_BYTES} bytes")
        if raw == b"":
            raise PsinsFormatError(f"{path}: ends before {names[len(head)]}")
        text = raw.decode("ascii", "replace").strip()
        if not text or text.startswith("%"):
            continue
        vals = _numbers(text, path, line_no, names[len(head)])
        if len(vals) not in (6, 7):
            raise PsinsFormatError(f"{path}: line {line_no}: {names[len(head)]}: {len(vals)} numbers, expected 6")
        head.append(vals)
    return parse_header_rows(head, str(path)), line_no


def _open(path: Path) -> BinaryIO:
    try:
        return open_regular(path)
    except UnsafeFileError as exc:
        raise PsinsFormatError(f"{path}: cannot open: {exc.problem}") from None


def read_psins_header(path: str | Path) -> PsinsHeader:
    """The header of a PSINS ``.imu`` file (reads only its first lines)."""
    path = Path(path)
    with _open(path) as fh:
        return _header(path, capped_lines(fh, MAX_LINE_BYTES))[0]


def read_psins_counts(path: str | Path, chunk_rows: int = 8_000) -> Iterator[tuple[PsinsHeader, np.ndarray]]:
    """Yield ``(header, counts)`` chunks: ``counts`` (n, 6) or (n, 7) as in the file
    (gyro x y z, accelerometer x y z in PSINS axes RFU, and the dither in us if present)."""
    path = Path(path)
    with _open(path) as fh:
        rows = capped_lines(fh, MAX_LINE_BYTES)
        hdr, line_no = _header(path, rows)
        ncols = None
        while True:
            raw = list(itertools.islice(rows, chunk_rows))
            if not raw:
                return
            if None in raw:
                k = raw.index(None)
                raise PsinsFormatError(f"{path}: line {line_no + 1 + k}: longer than {MAX_LINE_BYTES} bytes")
            lines = [r.decode("ascii", "replace") for r in cast("list[bytes]", raw)]  # no None: refused above
            keep = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("%")]
            first_no = line_no + 1
            line_no += len(lines)
            if not keep:
                continue
            try:
                data = np.loadtxt([lines[i] for i in keep], ndmin=2)
            except ValueError:
                bad = _first_bad(lines, keep, ncols)
                want = "6 or 7" if ncols is None else str(ncols)
                raise PsinsFormatError(f"{path}: line {first_no + bad}: not a row of {want} numbers: "
                                       f"{lines[bad].strip()[:80]!r}") from None
            if ncols is None:
                ncols = data.shape[1]
                if ncols not in (6, 7):
                    raise PsinsFormatError(f"{path}: line {first_no + keep[0]}: {ncols} columns, expected 6 "
                                           f"(gyro x y z, accelerometer x y z counts) or 7 (and the dither in us)")
            elif data.shape[1] != ncols:
                raise PsinsFormatError(f"{path}: line {first_no + keep[0]}: {data.shape[1]} columns, "
                                       f"the rows before have {ncols}")
            finite = np.isfinite(data).all(axis=1)
            if not finite.all():
                k = keep[int(np.argmin(finite))]
                raise PsinsFormatError(f"{path}: line {first_no + k}: NaN or infinite value")
            yield hdr, data


def _first_bad(lines: list[str], keep: list[int], ncols: int | None) -> int:
    for i in keep:
        parts = lines[i].split()
        if ncols is not None and len(parts) != ncols or len(parts) not in (6, 7):
            return i
        try:
            [float(p) for p in parts]
        except ValueError:
            return i
    return keep[0]


def read_psins_blocks(path: str | Path, chunk_rows: int = 8_000) -> Iterator[ImuBlock]:
    """Yield ImuBlocks of up to ``chunk_rows`` samples in the project's units and frame:
    ``t_s`` the sample time (t0 + k * interval, plus the dither's cumulative sum), gyro
    rad/s and specific force m/s^2 in body FRD: each row's increments divided by its own
    interval. Memory stays O(chunk_rows)."""
    clock: SampleClock | None = None
    for hdr, counts in read_psins_counts(path, chunk_rows):
        clock = clock or SampleClock(hdr)
        k0 = clock.samples
        t, dt = clock.times(counts)
        back = ~(dt > 0)
        if back.any():
            raise PsinsFormatError(f"{path}: sample {k0 + int(np.argmax(back)) + 1}: its time dither makes the time go back")
        yield counts_to_block(hdr, counts, t, dt)


class SampleClock:
    """The sample times of a PSINS file's rows, carried across chunks: row k (k = 1, 2, ...)
    at t0 + k * interval, plus the cumulative sum of the dither column (us) if there is one."""

    def __init__(self, hdr: PsinsHeader) -> None:
        self.hdr = hdr
        self.samples = 0
        self._dither_us = 0.0
        self._t_prev_s = hdr.t0_s

    def times(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t_s, dt_s) of the next ``counts`` rows; dt_s is each row's own interval (the
        first from the previous row, or from t0). Advances the clock."""
        n = counts.shape[0]
        k = self.samples + np.arange(1, n + 1, dtype=float)
        t = self.hdr.t0_s + k * self.hdr.interval_s
        if counts.shape[1] == 7 and n:
            cum = self._dither_us + np.cumsum(counts[:, 6])
            t = t + cum * 1e-6
            self._dither_us = float(cum[-1])
        dt = np.diff(np.concatenate([[self._t_prev_s], t]))
        if n:
            self._t_prev_s = float(t[-1])
        self.samples += n
        return t, dt


def counts_to_block(hdr: PsinsHeader, counts: np.ndarray, t_s: np.ndarray, dt_s: np.ndarray) -> ImuBlock:
    """Count rows (n, 6|7) to an ImuBlock: increments times the header's scale factors,
    divided by each row's interval ``dt_s``, PSINS RFU axes to body FRD; rad/s, m/s^2."""
    gyro = rfu_to_frd(counts[:, 0:3] * hdr.gyro_rad_per_count()) / dt_s[:, None]
    accel = rfu_to_frd(counts[:, 3:6] * hdr.accel_mps_per_count()) / dt_s[:, None]
    return ImuBlock(np.asarray(t_s, dtype=float), gyro, accel, np.ones(counts.shape[0], dtype=bool))
