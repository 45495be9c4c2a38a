"""Independent truth of a ship steaming straight (PyPI ``python-ins``, ``pyins.sim.generate_imu``)
and the daemon's pipeline run on it, for the speed-correction tests and benchmark.

:func:`straight_leg`: a straight leg at a constant speed through water from the first sample,
in some fraction of the under-way voyage's narrow-band random swell (:mod:`.voyage`), with an
optional water current (the velocity over ground is the speed along the course plus it).
:func:`north_finder`: the daemon's defaults (method ``auto``), FOG class, fed that truth in
1 s blocks with aiding records from a callback. SI units, body FRD, NED.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from . import voyage as vy

DEG = math.pi / 180.0


@lru_cache(maxsize=16)
def straight_leg(
    lat_deg: float,
    course_deg: float,
    speed_mps: float,
    swell: float,
    *,
    duration_s: float = 300.0,
    current_ne_mps: tuple[float, float] = (0.0, 0.0),
    rate_hz: float = 100.0,
    seed: int = 0,
) -> vy.VoyageTruth:
    """A ship heading ``course_deg`` at ``speed_mps`` through water (plus its surge in the
    swell) from the first sample, in ``swell`` of the open sea's swell (0: calm), carried by
    ``current_ne_mps`` (north, east, m/s). Cached."""
    from pyins import sim  # type: ignore[import-untyped]

    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n + 1) / rate_hz
    sea = {k: vy.narrow_band(t, swell * a, p, rng) for k, (a, p) in vy.SWELL.items()}
    course = course_deg * DEG
    rph = np.column_stack([sea["roll"][0] * DEG, sea["pitch"][0] * DEG, course + sea["yaw"][0] * DEG])
    along = speed_mps + sea["surge"][1]
    v = np.column_stack(
        [
            along * np.cos(course) + current_ne_mps[0],
            along * np.sin(course) + current_ne_mps[1],
            sea["heave"][1],
        ]
    )
    traj, imu = sim.generate_imu(t, np.array([lat_deg, 10.0, 0.0]), rph / DEG, v, sensor_type="increment")
    dt = 1.0 / rate_hz
    lla = traj[["lat", "lon", "alt"]].to_numpy().copy()
    lla[:, :2] *= DEG
    return vy.VoyageTruth(
        t,
        lla,
        rph,
        traj[["VN", "VE", "VD"]].to_numpy(),
        imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] / dt,
        imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] / dt,
        0.0,
        0.0,
    )


def north_finder(
    d: Path,
    truth: vy.VoyageTruth,
    lat_deg: float,
    aid: Callable[[float], list[Any]] | None = None,
    *,
    align_s: float = 120.0,
    seed: int = 3,
    navigation: bool = False,
) -> tuple[Any, list[tuple[float, float, float]]]:
    """The daemon's pipeline (method ``auto``, ``[alignment] duration_s = align_s``, the FOG
    class profile, navigation off unless asked) on ``truth`` in 1 s blocks, ``aid(t_s)`` ->
    the aiding records handed to it before the block ending at ``t_s``. Returns the pipeline
    and one row per published block: (data time s, heading error deg (down component of the
    rotation vector, NED), sigma deg)."""
    from gyroservice.attitude import attitude_error_ned
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline

    rate_hz = 1.0 / float(truth.t_s[1] - truth.t_s[0])
    cfg = vy.daemon_config(d, lat_deg, align_s, rate_hz)
    profile = vy.fog_class_profile(rate_hz)
    opts = dataclasses.replace(EngineOptions.from_config(cfg), profile=profile, navigation=navigation)
    pipe = Pipeline(opts)
    errors = vy.draw_errors(profile, np.random.default_rng(seed))
    rows = []
    for b in vy.noisy_blocks(truth, errors, seed, block_s=1.0):
        for rec in aid(float(b.t_s[-1])) if aid is not None else ():
            pipe.aid(rec)
        pipe.process(b)
        if pipe.state.publishes_heading and pipe._C_nb is not None:
            k = pipe.samples_in
            e = math.degrees(float(attitude_error_ned(pipe._C_nb.T, truth.C_bn(k))[2]))
            rows.append((k / rate_hz, e, math.degrees(pipe.snapshot.sigma_rad)))
    return pipe, rows
