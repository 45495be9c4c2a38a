"""The paper's 50 scenarios (Atashgah et al. 2023, Tables 1-3), shipped as CSV in
``gyroservice/data``. Units in the files: deg, m, ppm, arcsec, ug, deg/h; the
diagonal of each 3x3 block is the scale-factor error, the rest misalignment."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..constants import RAD_PER_ARCSEC, RAD_S_PER_DPH
from ..earth import G0_MPS2, Site
from .imu import ImuErrors, Pose

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
ARCSEC_RAD = RAD_PER_ARCSEC
MATRIX_KEYS = [
    ("Sx_ppm", 1e-6),
    ("Mxy_arcsec", ARCSEC_RAD),
    ("Mxz_arcsec", ARCSEC_RAD),
    ("Myx_arcsec", ARCSEC_RAD),
    ("Sy_ppm", 1e-6),
    ("Myz_arcsec", ARCSEC_RAD),
    ("Mzx_arcsec", ARCSEC_RAD),
    ("Mzy_arcsec", ARCSEC_RAD),
    ("Sz_ppm", 1e-6),
]


@dataclass(frozen=True)
class Scenario:
    number: int
    pose: Pose
    errors: ImuErrors  # deterministic part only; add noise with ``with_noise``

    def with_noise(self, gyro_arw_rad_sqrt_s: float, accel_vrw_mps_sqrt_s: float) -> ImuErrors:
        from dataclasses import replace

        return replace(
            self.errors, gyro_arw_rad_sqrt_s=gyro_arw_rad_sqrt_s, accel_vrw_mps_sqrt_s=accel_vrw_mps_sqrt_s
        )


def _rows(name: str) -> dict[int, dict[str, float]]:
    with open(DATA_DIR / name, newline="") as fh:
        return {int(r["scenario"]): {k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)}


def _matrix(row: dict[str, float]) -> np.ndarray:
    return np.array([row[k] * s for k, s in MATRIX_KEYS]).reshape(3, 3)


@lru_cache(maxsize=1)
def paper_scenarios() -> tuple[Scenario, ...]:
    t1 = _rows("paper2023_table1_site_attitude.csv")
    t2 = _rows("paper2023_table2_accelerometers.csv")
    t3 = _rows("paper2023_table3_gyros.csv")
    out = []
    for k in sorted(t1):
        r1, r2, r3 = t1[k], t2[k], t3[k]
        site = Site.from_deg(r1["latitude_deg"], r1["longitude_deg"], r1["height_m"])
        pose = Pose(site, *np.radians([r1["roll_deg"], r1["pitch_deg"], r1["yaw_deg"]]))
        errors = ImuErrors(
            gyro_matrix=_matrix(r3),
            gyro_bias_rad_s=np.array([r3["bx_dph"], r3["by_dph"], r3["bz_dph"]]) * RAD_S_PER_DPH,
            accel_matrix=_matrix(r2),
            accel_bias_mps2=np.array([r2["bx_ug"], r2["by_ug"], r2["bz_ug"]]) * 1e-6 * G0_MPS2,
        )
        out.append(Scenario(k, pose, errors))
    return tuple(out)


def paper_scenario(number: int) -> Scenario:
    for s in paper_scenarios():
        if s.number == number:
            return s
    raise KeyError(f"no paper scenario {number} (1-50)")
