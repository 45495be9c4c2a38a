"""The error budget of one IMU model (:class:`SensorProfile`): what the aligners, the
navigator, the fault detector and the simulator read of a sensor.

A model of numbers only, below the config floor; reading, finding and writing profile
files (``config/sensors/*.toml``, ``/etc/gyroservice/sensors``) is
:mod:`gyroservice.config.profiles`.
"""

from __future__ import annotations

from typing import Annotated, Optional

from .constants import G0_MPS2, RAD_PER_DEG, S_PER_H, SQRT_S_PER_SQRT_H
from .model_base import StrictModel
from .ranges import Bounded, SampleRateHz

class SensorProfile(StrictModel):
    """Error budget of one IMU model. Units are in the names:

    ``dph`` deg/h, ``dpsh`` deg/sqrt(h), ``ug`` micro-g (g = 9.80665 m/s^2),
    ``mpsph`` m/s/sqrt(h), ``ppm`` parts per million, ``arcsec`` arc seconds.
    ``*_sigma_*`` are 1-sigma turn-on (repeatability) values.
    """

    name: str
    rate_hz: SampleRateHz
    # Upper bounds: the worst consumer MEMS parts (turn-on bias ~10 deg/s, ARW
    # ~3 deg/sqrt(h), 40 mg bias) with a wide margin. Beyond them a profile is a typo
    # (units mixed up), not a sensor. Lower bounds: a turn-on bias sigma and a white-noise
    # density are strictly positive, far below any unit built (the best navigation-grade
    # gyros have ~1e-4 deg/h and ~1e-4 deg/sqrt(h), accelerometers ~1 ug and ~1 ug/sqrt(Hz)):
    # a zero there is an unmeasured figure (``characterize`` on a record that cannot resolve
    # it), and the alignment's information filter would divide by it. The bias-instability
    # floors and the optional terms may be 0 (not modelled): they only add to the others.
    gyro_bias_sigma_dph: Annotated[float, Bounded(1e-6, 1e5, "deg/h")]
    gyro_arw_dpsh: Annotated[float, Bounded(1e-7, 100, "deg/sqrt(h)")]
    gyro_bias_instability_dph: Annotated[float, Bounded(0, 1e5, "deg/h")]
    accel_bias_sigma_ug: Annotated[float, Bounded(1e-3, 1e6, "ug")]  # 1 g
    accel_vrw_mpsph: Annotated[float, Bounded(1e-6, 100, "m/s/sqrt(h)")]
    accel_bias_instability_ug: Annotated[float, Bounded(0, 1e6, "ug")]
    gyro_scale_factor_sigma_ppm: Annotated[float, Bounded(0, 1e5, "ppm")] | None = None  # 10 %
    gyro_misalignment_sigma_arcsec: Annotated[float, Bounded(0, 36_000, "arcsec")] | None = None  # 10 deg
    accel_scale_factor_sigma_ppm: Annotated[float, Bounded(0, 1e5, "ppm")] | None = None
    accel_misalignment_sigma_arcsec: Annotated[float, Bounded(0, 36_000, "arcsec")] | None = None
    notes: Optional[str] = None

    # --- SI helpers -----------------------------------------------------------
    @property
    def gyro_arw_rad_sqrt_s(self) -> float:
        """Angle random walk, rad/sqrt(s) (= rad/s/sqrt(Hz))."""
        return self.gyro_arw_dpsh * RAD_PER_DEG / SQRT_S_PER_SQRT_H

    @property
    def gyro_bias_sigma_rad_s(self) -> float:
        return self.gyro_bias_sigma_dph * RAD_PER_DEG / S_PER_H

    @property
    def gyro_bias_instability_rad_s(self) -> float:
        return self.gyro_bias_instability_dph * RAD_PER_DEG / S_PER_H

    @property
    def accel_vrw_mps_sqrt_s(self) -> float:
        """Velocity random walk, m/s/sqrt(s) (= m/s^2/sqrt(Hz))."""
        return self.accel_vrw_mpsph / SQRT_S_PER_SQRT_H

    @property
    def accel_bias_sigma_mps2(self) -> float:
        return self.accel_bias_sigma_ug * 1e-6 * G0_MPS2

    @property
    def accel_bias_instability_mps2(self) -> float:
        return self.accel_bias_instability_ug * 1e-6 * G0_MPS2
