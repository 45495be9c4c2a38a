"""Navigation after alignment: strapdown mechanisation in WGS84 from the IMU
increments (:mod:`.mechanisation`) and an error-state Kalman filter (:mod:`.filter`) that
carries on from the alignment's covariance, aided by the records of
:mod:`gyroservice.aiding.records` when present (:mod:`.measurements`); the
:class:`Navigator` puts them behind one streaming interface (docs/design/navigation.md)."""

from .navigator import Navigator, NavigatorOptions, NavSnapshot

__all__ = ["NavSnapshot", "Navigator", "NavigatorOptions"]
