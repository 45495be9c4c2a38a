"""The paper's fast gyrocompassing by INS differential errors (Atashgah et al. 2023).

Three stages on the six averaged outputs:

1. coarse alignment;
2. differential calibration: free-run the stationary INS from the stage-1 attitude
   over T_f and read the N-frame sensor errors off its drift: accelerometers by
   eq. (23), gyros by eq. (25)-(27), the small rotation angles being the change of
   the computed frame (eq. (4), the exact form of the expanded eq. (11)-(12));
3. remove the N-frame errors, projected into the body frame with the stage-1
   attitude, from the averaged outputs, and run the coarse alignment again.

One position cannot observe the east gyro error (eq. (26) reads it as zero in the
stage-1 frame) nor the horizontal accelerometer errors (they are absorbed in the
stage-1 tilt): those are reported as ``None``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, TYPE_CHECKING

import numpy as np
from pydantic import BaseModel

from ..attitude import attitude_error_ned
from ..ranges import Bounded
from ..constants import MPS2_PER_UG, RAD_S_PER_DPH
from ..earth import Site, radii_m
from ..ins import free_run
from .base import AlignerOptions
from .coarse import COARSE_FORMULATIONS, StaticAligner

if TYPE_CHECKING:
    from ..sensor_profile import SensorProfile


def differential_calibration(C_bn0: np.ndarray, w: np.ndarray, f: np.ndarray, site: Site, tf_s: float, dt_s: float) -> dict[str, Any]:
    """Stage 2: N-frame gyro errors (rad/s) and accelerometer errors (m/s^2) from a free run."""
    steps = max(1, int(round(tf_s / dt_s)))
    run = free_run(C_bn0, w, f, site, dt_s, steps)
    t = run.t_s
    wn, _, wd = site.earth_rate_ned_rad_s  # paper's omega_n, omega_d (eq. 15)
    _, rn = radii_m(site.latitude_rad)
    re = rn + site.height_m
    tan_l = np.tan(site.latitude_rad)
    v, iv, e, ie = run.v_ned_mps, run.int_v_ned_m, run.eps_ned_rad, run.int_eps_ned_rad_s
    # eq. (23)
    df_n = (v[0] - 2 * wd * iv[1]) / t
    df_e = (v[1] + 2 * wd * iv[0] - 2 * wn * iv[2]) / t
    df_d = (v[2] + 2 * wn * iv[1]) / t
    # eq. (25)-(27), eps(0) = 0: the stage-1 attitude is the reference
    dw_n = (iv[1] / re + wd * ie[1] - e[0]) / t
    dw_e = (-iv[0] / re - wd * ie[0] + wn * ie[2] - e[1]) / t
    dw_d = (-tan_l * iv[1] / re - wn * ie[1] - e[2]) / t
    return {
        "steps": steps,
        "tf_s": t,
        "gyro_error_ned_rad_s": np.array([dw_n, dw_e, dw_d]),
        "accel_error_ned_mps2": np.array([df_n, df_e, df_d]),
    }


class DifferentialOptions(AlignerOptions):
    """``[alignment.differential]``."""

    #: length of the stage-2 free run, s (the paper's t_f)
    tf_s: Annotated[float, Bounded(1e-4, 3_600, "s")] = 0.05
    #: the coarse formulation of stages 1 and 3
    coarse: Literal["triad", "direct"] = "triad"
    #: integration steps of the free run
    steps: Annotated[int, Bounded(1, 100_000)] = 5


class DifferentialAligner(StaticAligner):
    """Coarse -> differential calibration -> coarse on the corrected means."""

    name = "differential"
    Options = DifferentialOptions

    @classmethod
    def check_options(cls, options: BaseModel, duration_s: float) -> None:
        tf_s = float(getattr(options, "tf_s"))
        if tf_s >= duration_s:
            raise ValueError(f"tf_s: must be shorter than duration_s ({duration_s:g}) (got {tf_s:g})")

    def __init__(self, site: Site, profile: SensorProfile | None = None,
                 options: DifferentialOptions | None = None) -> None:
        o: DifferentialOptions = self.checked_options(options)
        self.tf_s = float(o.tf_s)
        self.coarse = o.coarse
        self.steps = int(o.steps)
        self._cache: tuple[Any, ...] | None = None
        super().__init__(site, profile, o)

    def _coarse(self, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        return COARSE_FORMULATIONS[self.coarse](w, f, self.site)

    def stages(self, w: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, dict[str, Any], np.ndarray]:
        key = (w.tobytes(), f.tobytes())
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        C1 = self._coarse(w, f)
        # The free run integrates the *averaged* (constant) outputs, so its step is a
        # numerical choice, not the IMU's sample interval: ``steps`` steps over T_f
        # (default 5 = the paper's lab case, 100 Hz and T_f = 0.05 s). Stepping at the
        # IMU rate would cost 50x more at 5 kHz for the same answer.
        cal = differential_calibration(C1, w, f, self.site, self.tf_s, self.tf_s / self.steps)
        dw = cal["gyro_error_ned_rad_s"].copy()
        dw[1] = 0.0  # east gyro error: unobservable, nothing to remove
        df = cal["accel_error_ned_mps2"]
        C3 = self._coarse(w - C1 @ dw, f - C1 @ df)
        self._cache = (key, (C1, cal, C3))
        return C1, cal, C3

    def attitude(self, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        return self.stages(w, f)[2]

    def extras(self, w: np.ndarray, f: np.ndarray) -> dict[str, Any]:
        C1, cal, C3 = self.stages(w, f)
        dw = cal["gyro_error_ned_rad_s"] / RAD_S_PER_DPH
        df = cal["accel_error_ned_mps2"] / MPS2_PER_UG
        shift = attitude_error_ned(C3, C1)
        return {
            "gyro_bias_ned_dph": [float(dw[0]), None, float(dw[2])],
            "accel_bias_ned_ug": [None, None, float(df[2])],
            "coarse_formulation": self.coarse,
            "tf_s": cal["tf_s"],
            "free_run_steps": cal["steps"],
            "stage3_minus_stage1_ned_rad": shift,
            "stage1_C_bn": C1,
            "raw_eq26_east_gyro_dph": float(dw[1]),
            "raw_horizontal_accel_ug": [float(df[0]), float(df[1])],
        }
