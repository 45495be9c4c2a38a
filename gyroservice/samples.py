"""The one in-memory form of IMU data that every part of the service passes around.

A block holds n consecutive samples in body axes FRD:

- ``t_s``         (n,)   sample time, s (monotonic; from the device or from a counter)
- ``gyro_rad_s``  (n, 3) angular rate, rad/s
- ``accel_mps2``  (n, 3) specific force, m/s^2
- ``valid``       (n,)   bool, False where the device flagged a channel invalid

Drivers produce blocks, aligners and the stationarity monitor consume them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class ImuBlock:
    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_mps2: np.ndarray
    valid: np.ndarray

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        if self.t_s.ndim != 1:
            raise ValueError("t_s must be 1-D")
        if self.gyro_rad_s.shape != (n, 3) or self.accel_mps2.shape != (n, 3):
            raise ValueError(f"gyro/accel must have shape ({n}, 3)")
        if self.valid.shape != (n,):
            raise ValueError(f"valid must have shape ({n},)")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @classmethod
    def empty(cls) -> ImuBlock:
        return cls(np.empty(0), np.empty((0, 3)), np.empty((0, 3)), np.empty(0, dtype=bool))

    @classmethod
    def from_arrays(
        cls, t_s: ArrayLike, gyro_rad_s: ArrayLike, accel_mps2: ArrayLike, valid: ArrayLike | None = None
    ) -> ImuBlock:
        t = np.ascontiguousarray(t_s, dtype=np.float64).reshape(-1)
        g = np.ascontiguousarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        a = np.ascontiguousarray(accel_mps2, dtype=np.float64).reshape(-1, 3)
        v = np.ones(t.shape[0], dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(-1)
        return cls(t, g, a, v)

    @classmethod
    def concat(cls, blocks: list[ImuBlock]) -> ImuBlock:
        blocks = [b for b in blocks if len(b)]
        if not blocks:
            return cls.empty()
        return cls(
            np.concatenate([b.t_s for b in blocks]),
            np.concatenate([b.gyro_rad_s for b in blocks]),
            np.concatenate([b.accel_mps2 for b in blocks]),
            np.concatenate([b.valid for b in blocks]),
        )

    def select(self, mask_or_slice: slice | np.ndarray) -> ImuBlock:
        return ImuBlock(
            self.t_s[mask_or_slice],
            self.gyro_rad_s[mask_or_slice],
            self.accel_mps2[mask_or_slice],
            self.valid[mask_or_slice],
        )
