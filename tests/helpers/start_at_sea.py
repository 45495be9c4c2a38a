"""Starts at sea against the independent truth: a ship already under way when the daemon
starts (PyPI ``python-ins`` trajectory and IMU increments through :func:`voyage.ship_truth`),
the FOG-class unit's errors, and GNSS aiding at 1 Hz (SOG sigma 0.05 m/s, COG sigma 0.3 deg,
position sigma 2 m) through the engine's pipeline, as the daemon runs it.

:func:`sea_start` returns the rows (data time since the start s, heading error deg: the down
component of the attitude error rotation vector, NED; sigma deg; state) of every step, the
pipeline and the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .voyage import DEG, Turns, draw_errors, fog_class_profile, noisy_blocks, ship_truth

#: the aiding's noise (the start-at-sea numbers)
SOG_SIGMA_MPS = 0.05
COG_SIGMA_DEG = 0.3
POSITION_SIGMA_M = 2.0


@dataclass(frozen=True)
class SeaStart:
    rows: list[tuple[float, float | None, float | None, str]]
    pipe: Any
    truth: Any
    start_s: float


def aiding_records(truth: Any, t_s: float, rng: np.random.Generator, gnss: bool = True) -> list[Any]:
    """The GNSS records at data time ``t_s`` from the truth, with the stated noise: SOG along
    the track, COG across it (sigma COG x SOG), a 2 m fix (empty with ``gnss`` off)."""
    from gyroservice.aiding.records import Position, SpeedCourse
    from gyroservice.earth import radii_m

    if not gnss:
        return []
    rate_hz = 1.0 / (truth.t_s[1] - truth.t_s[0])
    k = int(round(t_s * rate_hz))
    vn, ve = truth.v_ned_mps[k, :2]
    sog = float(np.hypot(vn, ve))
    cog = math.atan2(ve, vn)
    sog_m = max(0.0, sog + rng.normal(0.0, SOG_SIGMA_MPS))
    cog_m = (cog + rng.normal(0.0, COG_SIGMA_DEG * DEG)) % (2 * math.pi)
    lat, lon, _h = truth.lla[k]
    rm, rn = radii_m(lat)
    dn, de = rng.normal(0.0, POSITION_SIGMA_M, 2)
    return [
        SpeedCourse(t_s, sog_m, cog_m, "sim:129026"),
        Position(t_s, lat + dn / rm, lon + de / (rn * math.cos(lat)), None, POSITION_SIGMA_M, "sim:129029"),
    ]


def sea_start(
    *,
    duration_s: float,
    start_s: float = 80.0,
    lat_deg: float = 45.0,
    heading0_deg: float = 30.0,
    speed_mps: float = 5.0,
    turns: Turns = (),
    seed: int = 0,
    rate_hz: float = 100.0,
    gnss: bool = True,
    step_s: float = 0.5,
    stop_s: float | None = None,
) -> SeaStart:
    """The daemon starting ``start_s`` into the voyage (the ship at ``speed_mps`` by then: it
    speeds up from rest in the first 60 s; turns at absolute voyage times), run for
    ``duration_s`` of data in ``step_s`` steps, aided at 1 Hz unless ``gnss`` is off; with
    ``stop_s`` (voyage time) it slows to rest again over 60 s."""
    from gyroservice.attitude import attitude_error_ned
    from gyroservice.earth import Site
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from gyroservice.nav import NavigatorOptions

    tr = ship_truth(
        rate_hz,
        start_s + duration_s,
        lat_deg=lat_deg,
        heading0_deg=heading0_deg,
        speed_mps=speed_mps,
        start_s=0.0,
        speed_up_s=60.0,
        turns=turns,
        seed=seed,
        stop_s=stop_s,
    )
    profile = fog_class_profile(rate_hz)
    k0 = int(round(start_s * rate_hz))
    opts = EngineOptions(
        rate_hz=rate_hz,
        site=Site(math.radians(lat_deg), math.radians(10.0), 0.0),  # the configured site
        profile=profile,
        duration_s=120.0,
        aiding_expected=True,
        nav_filter=NavigatorOptions(
            sog_sigma_mps=SOG_SIGMA_MPS, cog_sigma_deg=COG_SIGMA_DEG, position_sigma_m=POSITION_SIGMA_M
        ),
    )
    pipe = Pipeline(replace(opts))
    err = draw_errors(profile, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1000)
    rows: list[tuple[float, float | None, float | None, str]] = []
    next_aid = start_s + 0.5
    for b in noisy_blocks(tr, err, seed, block_s=step_s, start=k0):
        t_end = float(b.t_s[-1])
        while next_aid <= t_end + 1e-9:
            for r in aiding_records(tr, next_aid, rng, gnss):
                pipe.aid(r)
            next_aid += 1.0
        pipe.process(b)
        k = pipe.samples_in + k0
        snap = pipe.snapshot
        if snap.publishes_heading and pipe._C_nb is not None:
            e = math.degrees(float(attitude_error_ned(pipe._C_nb.T, tr.C_bn(k))[2]))
            s = None if snap.sigma_rad is None else math.degrees(snap.sigma_rad)
            rows.append((t_end - start_s, e, s, str(pipe.state)))
        else:
            rows.append((t_end - start_s, None, None, str(pipe.state)))
    return SeaStart(rows, pipe, tr, start_s)
