"""The size budget of a rotating file set, shared by the raw recorder
(:mod:`gyroservice.daemon.recorder`) and the NMEA 2000 candump log
(:class:`gyroservice.output.candump.CandumpWriter`).

A file is closed when the next record would take it past ``max_file_bytes`` (a record
is never split, a file holding one oversized record is still written), and at most
``max_files`` files (the one being written included) are kept, oldest deleted first:
the set never holds more than ``max_files * max_file_bytes``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeVar

_MIB = 1024 * 1024
T = TypeVar("T")


@dataclass(frozen=True)
class SizeBudget:
    max_file_bytes: int
    max_files: int

    def __post_init__(self) -> None:
        if self.max_file_bytes < 1:
            raise ValueError(f"max_file_bytes must be at least 1 (got {self.max_file_bytes})")
        if self.max_files < 1:
            raise ValueError(f"max_files must be at least 1 (got {self.max_files})")

    @classmethod
    def from_mb(cls, max_file_mb: float, max_files: int) -> SizeBudget:
        """From the config's units: ``max_file_mb`` MiB per file."""
        if not max_file_mb > 0:
            raise ValueError(f"max_file_mb must be > 0 (got {max_file_mb})")
        return cls(max(1, int(max_file_mb * _MIB)), int(max_files))

    @property
    def budget_bytes(self) -> int:
        return self.max_file_bytes * self.max_files

    def full(self, size: int, n: int) -> bool:
        """True when a file of ``size`` bytes must be closed before ``n`` more are written."""
        return size > 0 and size + n > self.max_file_bytes

    def excess(self, files_oldest_first: Sequence[T], open_files: int = 0) -> list[T]:
        """The closed files to delete (oldest first) so that they and ``open_files``
        files being written stay within ``max_files``."""
        keep = max(0, self.max_files - open_files)
        return list(files_oldest_first[: max(0, len(files_oldest_first) - keep)])
