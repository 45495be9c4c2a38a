"""Navigation after alignment (issue 12): strapdown mechanisation in WGS84 from the IMU
increments and an error-state Kalman filter that carries on from the alignment's
covariance, aided by the records of :mod:`gyroservice.aiding.records` when present."""
