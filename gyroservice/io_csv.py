"""The offline CSV contract: header ``t,gx,gy,gz,ax,ay,az``; t in s, gyro rate in
rad/s, specific force in m/s^2, body axes FRD.

The reader is strict (an offline alignment must not silently use bad rows): it
streams the file in chunks, lines of at most MAX_LINE_BYTES (memory stays bounded
whatever the file holds; a directory, FIFO or device is refused), and raises :class:`CsvFormatError` naming the line and
the problem. The live csv *driver* is the lenient one that counts and skips.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Iterable, Iterator, cast

import numpy as np

from .errors import GyroserviceError
from .safe_io import UnsafeFileError, capped_lines, open_regular
from .samples import ImuBlock

COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
HEADER = ",".join(COLUMNS)


#: Longest CSV line read: 7 numbers at full float precision are under 200 bytes.
MAX_LINE_BYTES = 4096


class CsvFormatError(GyroserviceError, ValueError):
    pass


def read_csv_blocks(path: str | Path, chunk_rows: int = 8_000) -> Iterator[ImuBlock]:
    """Yield ImuBlocks of up to ``chunk_rows`` rows; memory stays O(chunk_rows)."""
    path = Path(path)
    try:
        fh = open_regular(path)
    except UnsafeFileError as exc:
        raise CsvFormatError(f"{path}: cannot open: {exc.problem}") from None
    with fh:
        rows = capped_lines(fh, MAX_LINE_BYTES)
        first = next(rows, b"")
        if first is None:
            raise CsvFormatError(f"{path}: line 1: longer than {MAX_LINE_BYTES} bytes: not a {HEADER} header")
        header = first.decode("utf-8", "replace").strip()
        names = [h.strip() for h in header.split(",")]
        missing = [c for c in COLUMNS if c not in names]
        if missing:
            raise CsvFormatError(f"{path}: missing column(s) {', '.join(missing)} in header {header!r} (need {HEADER})")
        idx = [names.index(c) for c in COLUMNS]
        line_no = 1
        t_prev = -np.inf
        while True:
            raw = list(itertools.islice(rows, chunk_rows))
            if not raw:
                return
            if None in raw:
                k = raw.index(None)
                raise CsvFormatError(f"{path}: line {line_no + 1 + k}: longer than {MAX_LINE_BYTES} bytes")
            lines = [r.decode("utf-8", "replace") for r in cast("list[bytes]", raw)]  # no None: refused above
            try:
                data = np.loadtxt(lines, delimiter=",", ndmin=2, usecols=idx)
            except ValueError as exc:
                bad = _first_bad_line(lines, len(names))
                raise CsvFormatError(f"{path}: line {line_no + 1 + bad}: not {len(names)} numbers ({exc})") from None
            if data.shape[1] != 7:
                raise CsvFormatError(f"{path}: line {line_no + 1}: expected 7 columns")
            finite = np.isfinite(data).all(axis=1)
            if not finite.all():
                k = int(np.argmin(finite))
                raise CsvFormatError(f"{path}: line {line_no + 1 + k}: NaN or infinite value")
            t = data[:, 0]
            dt = np.diff(np.concatenate([[t_prev], t]))
            if not (dt > 0).all():
                k = int(np.argmin(dt > 0))
                raise CsvFormatError(f"{path}: line {line_no + 1 + k}: time {t[k]!r} is not after the previous sample (time must increase)")
            t_prev = t[-1]
            line_no += len(lines)
            yield ImuBlock(t.copy(), data[:, 1:4].copy(), data[:, 4:7].copy(), np.ones(len(t), dtype=bool))


def _first_bad_line(lines: list[str], ncols: int) -> int:
    for i, line in enumerate(lines):
        parts = line.strip().split(",")
        if len(parts) != ncols:
            return i
        try:
            [float(p) for p in parts]
        except ValueError:
            return i
    return 0


def write_csv(path: str | Path, blocks: Iterable[ImuBlock]) -> int:
    """Write blocks in the contract format; returns the number of rows."""
    n = 0
    with open(path, "w", newline="") as fh:
        fh.write(HEADER + "\n")
        for b in blocks:
            arr = np.column_stack([b.t_s, b.gyro_rad_s, b.accel_mps2])
            np.savetxt(fh, arr, delimiter=",", fmt=["%.6f"] + ["%.12g"] * 6)
            n += len(b)
    return n
