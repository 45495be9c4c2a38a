"""Speed and latitude correction of a gyrocompass solution found under way (pure numerics).

A gyrocompass takes north from the horizontal part of the rate the level frame turns at
relative to inertial space. At rest that is the Earth rate's horizontal component,
Omega cos L, along north. Under way at velocity (v_N, v_E) over ground the level frame
turns by the transport rate too (NED, rad/s; R_M, R_N the meridian and prime-vertical
radii, h the height):

    omega_en = [v_E / (R_N + h), -v_N / (R_M + h), -v_E tan L / (R_N + h)]

so the horizontal rate the gyrocompass sees is (Omega cos L + v_E / (R_N + h),
-v_N / (R_M + h)): it points west of north on a northerly course, and the gyrocompass
heading is off by

    err = psi_gc - psi = atan2(v_N / (R_M + h), Omega cos L + v_E / (R_N + h))
        ~ v_N / (R_M Omega cos L)            (1.23 deg at 5 m/s north, 60 deg N).

The east component only scales the horizontal rate (no heading error, first order); the
vertical one does not enter a levelled gyrocompass.

**Corrected after, not removed before.** Every aligner of the project (``sway``'s
inertial-frame fit, the still methods) estimates the heading as the azimuth of the sensed
horizontal rate over its window. Over a straight leg at constant speed omega_en is constant
in NED, so its whole effect is the constant rotation ``err`` of the solution about the
local vertical: rotating the solution back by ``err`` is, to first order, the same as
removing C_b^n^T omega_en from every gyro sample before the north finding, and it needs no
aligner to change, no attitude per sample, and works for every method. Removing it before
would be needed only if the velocity changed within the window (a turn, a speed-up); the
classifier calls those moving and the window restarts. What is not corrected: the Coriolis
acceleration 2 Omega x v tilts the apparent vertical by 2 Omega sin L v_N / g, which leaks
into the heading as that times tan L: 0.5 % of ``err`` (0.006 deg at 5 m/s north, 60 deg N).

**The velocity.** From SOG/COG (velocity over ground, what the correction needs) when
fresh; else from the speed log (128259, VHW): speed through water along the heading, the
heading being the corrected gyrocompass heading itself, so the correction is iterated,
psi_{k+1} = psi_gc - err(stw cos psi_k, stw sin psi_k); its derivative is
|d err / d psi| ~ stw / (R_M Omega cos L) (0.02 at 5 m/s, 60 deg N), so each iteration
gains a factor ~50: two or three converge to 1e-9 rad. The log does not see the current:
a current c_N (over ground) is an error c_N / (R_M Omega cos L) (0.12 deg for 0.5 m/s at
60 deg N), and the log's own error d_stw adds d_stw cos psi / (R_M Omega cos L) (0.025 deg
for 0.1 m/s at 60 deg N, on a north course). Those set the floor, and the correction's
1-sigma (:func:`floor_rad`) is added to the solution's heading sigma.

:class:`SpeedAiding` keeps the last aiding records (speed log, SOG/COG, position) and says
what is known of the velocity at a data time. No I/O, no configuration: the engine hands
it records and numbers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..aiding.records import (
    MAX_SPEED_CEILING_KN,
    MPS_PER_KNOT,
    AidingRecord,
    Position,
    SpeedCourse,
    WaterSpeed,
    out_of_range,
)
from ..aligners.base import Solution
from ..constants import OMEGA_IE_RAD_S
from ..earth import radii_m_scalar
from ..quat import exp_so3

#: The one reason shown (status, journal) when the unit is under way and nothing gives its
#: speed: no gyrocompass solution can be trusted (it carries the speed error) or corrected
UNDER_WAY_NO_SPEED = "under way: needs speed aiding or a stop"
#: An aiding speed older than this (s, data clock) is not used for the correction
SPEED_MAX_AGE_S = 10.0
#: The iteration on the log's heading stops when a step is below this (rad), or after
#: MAX_ITERATIONS
TOLERANCE_RAD = 1e-10
MAX_ITERATIONS = 10


def transport_rate_ned_rad_s(
    v_north_mps: float, v_east_mps: float, latitude_rad: float, height_m: float = 0.0
) -> np.ndarray:
    """The transport rate omega_en (NED, rad/s) at velocity (v_N, v_E) over ground (m/s),
    latitude (rad) and height (m) on WGS84."""
    rm, rn = radii_m_scalar(latitude_rad)
    return np.array(
        [
            v_east_mps / (rn + height_m),
            -v_north_mps / (rm + height_m),
            -v_east_mps * math.tan(latitude_rad) / (rn + height_m),
        ]
    )


def speed_error_rad(
    v_north_mps: float, v_east_mps: float, latitude_rad: float, height_m: float = 0.0
) -> float:
    """The gyrocompass speed error (rad): the gyrocompass heading minus the true one, at
    velocity (v_N, v_E) over ground (m/s), latitude (rad), height (m): the azimuth of north
    seen from the sensed horizontal rate (module docstring)."""
    w = transport_rate_ned_rad_s(v_north_mps, v_east_mps, latitude_rad, height_m)
    return math.atan2(-float(w[1]), OMEGA_IE_RAD_S * math.cos(latitude_rad) + float(w[0]))


def floor_rad(v_north_sigma_mps: float, latitude_rad: float, height_m: float = 0.0) -> float:
    """The 1-sigma of the correction (rad) from the 1-sigma of the north velocity over
    ground (m/s) it used: v_N's error divided by (R_M + h) Omega cos L."""
    rm, _ = radii_m_scalar(latitude_rad)
    return v_north_sigma_mps / ((rm + height_m) * OMEGA_IE_RAD_S * math.cos(latitude_rad))


@dataclass(frozen=True)
class Correction:
    """One speed correction: the gyrocompass heading and the corrected one (rad), the
    correction subtracted (rad, ``heading_gc_rad - heading_rad``), the velocity over ground
    it used (m/s; from the log: along the corrected heading, the current unknown), its
    source (``"speed_log"`` or ``"sog_cog"``), the latitude (rad), the iterations taken and
    the correction's 1-sigma (rad)."""

    heading_gc_rad: float
    heading_rad: float
    correction_rad: float
    v_north_mps: float
    v_east_mps: float
    source: str
    latitude_rad: float
    iterations: int
    sigma_rad: float

    def as_dict(self) -> dict[str, Any]:
        """For the solution's details, the status and the journal (deg, m/s)."""
        return {
            "source": self.source,
            "correction_deg": math.degrees(self.correction_rad),
            "sigma_deg": math.degrees(self.sigma_rad),
            "velocity_ne_mps": [round(self.v_north_mps, 4), round(self.v_east_mps, 4)],
            "latitude_deg": math.degrees(self.latitude_rad),
            "iterations": self.iterations,
        }


def correct_with_log(
    heading_gc_rad: float,
    stw_mps: float,
    latitude_rad: float,
    height_m: float = 0.0,
    *,
    stw_sigma_mps: float = 0.1,
    current_sigma_mps: float = 0.0,
) -> Correction:
    """The correction of a gyrocompass heading (rad) from the speed through water along the
    heading (m/s), iterated on the corrected heading (module docstring). The sigma: the log's
    ``stw_sigma_mps`` along the heading and an unknown current of ``current_sigma_mps`` per
    axis, both m/s, 1-sigma."""
    psi, k = heading_gc_rad, 0
    while k < MAX_ITERATIONS:
        k += 1
        new = heading_gc_rad - speed_error_rad(
            stw_mps * math.cos(psi), stw_mps * math.sin(psi), latitude_rad, height_m
        )
        step, psi = abs(new - psi), new
        if step < TOLERANCE_RAD:
            break
    v_n, v_e = stw_mps * math.cos(psi), stw_mps * math.sin(psi)
    sigma_vn = math.hypot(stw_sigma_mps * math.cos(psi), current_sigma_mps)
    return Correction(
        heading_gc_rad,
        psi,
        heading_gc_rad - psi,
        v_n,
        v_e,
        "speed_log",
        latitude_rad,
        k,
        floor_rad(sigma_vn, latitude_rad, height_m),
    )


def correct_with_ground_track(
    heading_gc_rad: float,
    sog_mps: float,
    cog_rad: float,
    latitude_rad: float,
    height_m: float = 0.0,
    *,
    sog_sigma_mps: float = 0.1,
    cog_sigma_rad: float = math.radians(1.0),
) -> Correction:
    """The correction of a gyrocompass heading (rad) from speed (m/s) and course (rad) over
    ground: the velocity itself, no iteration, no current. Its sigma from the SOG's and the
    COG's 1-sigma (m/s, rad) through v_N = sog cos cog."""
    v_n, v_e = sog_mps * math.cos(cog_rad), sog_mps * math.sin(cog_rad)
    err = speed_error_rad(v_n, v_e, latitude_rad, height_m)
    sigma_vn = math.hypot(sog_sigma_mps * math.cos(cog_rad), sog_mps * cog_sigma_rad * math.sin(cog_rad))
    return Correction(
        heading_gc_rad,
        heading_gc_rad - err,
        err,
        v_n,
        v_e,
        "sog_cog",
        latitude_rad,
        1,
        floor_rad(sigma_vn, latitude_rad, height_m),
    )


def corrected_solution(sol: Solution, corr: Correction) -> Solution:
    """``sol`` rotated about the local vertical (NED down) by ``-corr.correction_rad``, its
    heading sigma grown by the correction's (root sum square), the correction in its
    details (``speed_correction``) and its sigma basis."""
    C_nb = exp_so3(np.array([0.0, 0.0, -corr.correction_rad])) @ np.asarray(sol.C_bn, dtype=float).T
    sigma_deg = math.hypot(float(sol.heading_sigma_deg), math.degrees(corr.sigma_rad))
    details = dict(sol.details) if isinstance(sol.details, dict) else {}
    details["speed_correction"] = corr.as_dict()
    basis = f"{sol.sigma_basis} + speed correction ({corr.source})" if sol.sigma_basis else ""
    return dataclasses.replace(
        sol, C_bn=C_nb.T, heading_sigma_deg=sigma_deg, details=details, sigma_basis=basis
    )


class SpeedAiding:
    """What the aiding tells of the velocity, for the correction: the last speed log
    (:class:`~gyroservice.aiding.records.WaterSpeed`), SOG/COG
    (:class:`~gyroservice.aiding.records.SpeedCourse`) and position records (decoded and in
    range), their sigmas (m/s, rad: the navigation filter's), the latitude (rad) and height
    (m) to use when no position came. Speeds older than ``max_age_s`` (data clock) are not
    used."""

    def __init__(
        self,
        latitude_rad: float,
        height_m: float,
        *,
        stw_sigma_mps: float,
        current_sigma_mps: float,
        sog_sigma_mps: float,
        cog_sigma_rad: float,
        max_age_s: float = SPEED_MAX_AGE_S,
    ) -> None:
        self.latitude_rad, self.height_m = float(latitude_rad), float(height_m)
        self.stw_sigma_mps, self.current_sigma_mps = float(stw_sigma_mps), float(current_sigma_mps)
        self.sog_sigma_mps, self.cog_sigma_rad = float(sog_sigma_mps), float(cog_sigma_rad)
        self.max_age_s = float(max_age_s)
        self.water: WaterSpeed | None = None
        self.ground: SpeedCourse | None = None

    def take(self, record: AidingRecord) -> None:
        """A record (the newest of each kind is kept); one whose numbers are not physical
        (non-finite, out of range: the decoders drop those already) is ignored."""
        if out_of_range(record, MAX_SPEED_CEILING_KN * MPS_PER_KNOT) is not None:
            return
        if isinstance(record, WaterSpeed):
            if self.water is None or record.t_s >= self.water.t_s:
                self.water = record
        elif isinstance(record, SpeedCourse):
            if self.ground is None or record.t_s >= self.ground.t_s:
                self.ground = record
        elif isinstance(record, Position):
            self.latitude_rad = record.latitude_rad
            if record.height_m is not None:
                self.height_m = record.height_m

    def _fresh(self, record: WaterSpeed | SpeedCourse | None, t_s: float) -> bool:
        return record is not None and t_s - record.t_s <= self.max_age_s

    def speed_mps(self, t_s: float) -> float | None:
        """The speed known at data time ``t_s`` (m/s: over ground if fresh, else through
        water), None when neither is fresh."""
        if self._fresh(self.ground, t_s):
            assert self.ground is not None
            return self.ground.sog_mps
        if self._fresh(self.water, t_s):
            assert self.water is not None
            return self.water.stw_mps
        return None

    def correction(self, heading_gc_rad: float, t_s: float) -> Correction | None:
        """The correction of a gyrocompass heading (rad) solved at data time ``t_s``: from
        SOG/COG when fresh, else from the speed log, None when neither is fresh."""
        if self._fresh(self.ground, t_s):
            g = self.ground
            assert g is not None
            return correct_with_ground_track(
                heading_gc_rad,
                g.sog_mps,
                g.cog_rad,
                self.latitude_rad,
                self.height_m,
                sog_sigma_mps=self.sog_sigma_mps,
                cog_sigma_rad=self.cog_sigma_rad,
            )
        if self._fresh(self.water, t_s):
            w = self.water
            assert w is not None
            return correct_with_log(
                heading_gc_rad,
                w.stw_mps,
                self.latitude_rad,
                self.height_m,
                stw_sigma_mps=self.stw_sigma_mps,
                current_sigma_mps=self.current_sigma_mps,
            )
        return None
