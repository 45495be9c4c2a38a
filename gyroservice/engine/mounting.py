"""The IMU's mounting on the vessel: what turns the IMU box's solution into the vessel's.

Frames (all FRD, right-handed):

- ``b``: the IMU body frame, the axes printed on the box (x forward, y starboard, z down
  as the box is marked);
- ``v``: the vessel frame, x to the bow along the keel, y to starboard, z down, level
  when the ship is on an even keel;
- ``n``: the local navigation frame, NED.

The offsets ``roll_rad``, ``pitch_rad``, ``heading_rad`` are the attitude of the IMU box
in the vessel frame, exactly as the vessel's attitude is its attitude in NED: start with
the box on the vessel's axes, roll it by ``roll`` about the vessel's x, then pitch it by
``pitch`` about the vessel's y, then turn it by ``heading`` about the vessel's z (rotations
about the fixed vessel axes, in that order: scipy ``Rotation.from_euler("xyz", [roll,
pitch, heading])``, the same rotation as the intrinsic ``"ZYX"`` sequence [heading,
pitch, roll]). That rotation is ``C_b^v`` (:attr:`Mounting.C_bv`), which takes IMU
coordinates to vessel coordinates; an IMU turned 10 deg to starboard of the bow has
``heading = +10 deg`` and, on a level ship heading 0, reads 10 deg.

The vessel's attitude is ``C_v^n = C_b^n C_v^b`` (``C_v^b = C_b^v^T``); its body rate is
``w_v = C_b^v w_b`` (the hull and the box turn together). A fixed, known offset adds no
uncertainty: the heading's 1-sigma is carried over as it is.

The lever arm ``lever_arm_v_m`` goes from the IMU to the output reference point, in the
vessel frame (m). The reference point moves at ``v_ref = v_imu + C_v^n (w_v x r_v)`` and
sits at ``p_imu + C_v^n r_v``; :func:`reference_specific_force_b` and
:func:`reference_down_offset_m` are what a heave filter at the reference point reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..attitude import dcm_bn_from_euler, euler_from_dcm_bn
from ..quat import cross
from ..snapshot import Snapshot


@dataclass(frozen=True)
class Mounting:
    """The IMU-to-vessel offsets (rad, module docstring for the convention) and the lever
    arm from the IMU to the output reference point (m, vessel FRD)."""

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    heading_rad: float = 0.0
    lever_arm_v_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_deg(
        cls,
        roll_deg: float = 0.0,
        pitch_deg: float = 0.0,
        heading_deg: float = 0.0,
        lever_arm_v_m: tuple[float, float, float] | list[float] = (0.0, 0.0, 0.0),
    ) -> Mounting:
        """The offsets in degrees (the ``[mounting]`` table's units)."""
        x, y, z = (float(c) for c in lever_arm_v_m)
        return cls(math.radians(roll_deg), math.radians(pitch_deg), math.radians(heading_deg), (x, y, z))

    @property
    def rotates(self) -> bool:
        """Whether the offsets turn anything (all zero: the vessel's angles are the IMU's)."""
        return bool(self.roll_rad or self.pitch_rad or self.heading_rad)

    @property
    def configured(self) -> bool:
        """Whether there is anything to apply: offsets or a lever arm."""
        return self.rotates or any(self.lever_arm_v_m)

    @cached_property
    def C_vb(self) -> np.ndarray:
        """C_v^b: vessel coordinates to IMU body coordinates, (3, 3) (C_b^v transposed)."""
        return dcm_bn_from_euler(self.roll_rad, self.pitch_rad, self.heading_rad)

    @property
    def C_bv(self) -> np.ndarray:
        """C_b^v: IMU body coordinates to vessel coordinates, (3, 3)."""
        return self.C_vb.T

    def vessel_C_nb(self, C_nb: np.ndarray) -> np.ndarray:
        """C_v^n (vessel to NED) from the IMU's C_b^n: C_b^n C_v^b."""
        return np.asarray(C_nb) @ self.C_vb

    def vessel_rate_v(self, w_b: np.ndarray) -> np.ndarray:
        """A body rate (rad/s) of the IMU in vessel axes: C_b^v w_b."""
        return self.C_bv @ np.asarray(w_b, dtype=float)

    def vessel_snapshot(self, snap: Snapshot) -> Snapshot:
        """``snap`` (the IMU's, its rate of turn already the vessel's: the engine computes it
        from the gyro in vessel axes) with heading, roll, pitch, yaw and ``C_nb`` of the
        vessel; sigma, progress and the rest as they are. Unchanged when nothing rotates."""
        if not self.rotates or (snap.roll_rad is None and snap.C_nb is None):
            return snap
        C_nb = snap.C_nb
        if C_nb is None:  # the angles alone: the IMU's C_b^n from them (yaw 0 when none)
            assert snap.roll_rad is not None
            yaw = snap.heading_rad if snap.heading_rad is not None else snap.yaw_rad
            C_nb = dcm_bn_from_euler(snap.roll_rad, snap.pitch_rad or 0.0, yaw or 0.0).T
        C_vn = self.vessel_C_nb(C_nb)
        roll, pitch, yaw_v = euler_from_dcm_bn(C_vn.T)  # roll and pitch do not depend on the yaw
        return Snapshot(
            snap.state,
            None if snap.heading_rad is None else yaw_v,
            snap.rate_rad_s,
            None if snap.roll_rad is None else roll,
            None if snap.pitch_rad is None else pitch,
            None if snap.yaw_rad is None else yaw_v,
            snap.progress_pct,
            snap.sigma_rad,
            None if snap.C_nb is None else C_vn,
            snap.navigating,
            snap.method_used,
            snap.motion,
        )

    def reference_velocity_ned_mps(
        self, v_imu_ned_mps: np.ndarray, C_vn: np.ndarray, w_nv_v_rad_s: np.ndarray
    ) -> np.ndarray:
        """The reference point's velocity, NED m/s: v_imu + C_v^n (w_v x r_v), with ``C_vn``
        the vessel's C_v^n and ``w_nv_v_rad_s`` its rate relative to NED in vessel axes."""
        r = np.asarray(self.lever_arm_v_m, dtype=float)
        return np.asarray(v_imu_ned_mps, dtype=float) + np.asarray(C_vn) @ cross(
            np.asarray(w_nv_v_rad_s, dtype=float), r
        )

    def reference_offset_ned_m(self, C_vn: np.ndarray) -> np.ndarray:
        """Where the reference point is from the IMU, NED m: C_v^n r_v (add to the IMU's
        position for a position output)."""
        return np.asarray(C_vn) @ np.asarray(self.lever_arm_v_m, dtype=float)


def reference_specific_force_b(
    f_b_mps2: np.ndarray, w_b_rad_s: np.ndarray, w_dot_b_rad_s2: np.ndarray, r_b_m: np.ndarray
) -> np.ndarray:
    """The specific force at a point ``r_b_m`` from the IMU (m, IMU axes), in IMU axes, m/s^2:
    f + w_dot x r + w x (w x r) (rigid body; the Earth's rate is negligible here). What a
    heave filter at the reference point double-integrates (its down component in NED, after
    C_b^n and gravity); ``r_b_m`` is ``C_v^b`` of the lever arm (``Mounting.C_bv.T @ r_v``)."""
    f = np.asarray(f_b_mps2, dtype=float)
    w = np.asarray(w_b_rad_s, dtype=float)
    r = np.asarray(r_b_m, dtype=float)
    return f + cross(np.asarray(w_dot_b_rad_s2, dtype=float), r) + cross(w, cross(w, r))


def reference_down_offset_m(C_vn: np.ndarray, lever_arm_v_m: np.ndarray) -> float:
    """The reference point's height change from the hull's roll and pitch, m, down
    positive: (C_v^n r_v)_D - r_z (0 on an even keel). A heave filter at the IMU adds it
    (heave up positive: subtract it) to give the heave at the reference point."""
    r = np.asarray(lever_arm_v_m, dtype=float)
    return float(np.asarray(C_vn)[2] @ r - r[2])


@dataclass(frozen=True)
class TiltEstimate:
    """The IMU's mean tilt over a window (rad) with its 1-sigma from the noise (rad), the
    roll and pitch offsets of a level ship (module docstring)."""

    roll_rad: float
    pitch_rad: float
    roll_sigma_rad: float
    pitch_sigma_rad: float
    #: the pieces (of ``piece_s`` each) the means came from
    pieces: int


def estimate_tilt(f_b_mps2: np.ndarray, rate_hz: float, piece_s: float = 1.0) -> TiltEstimate:
    """Roll and pitch of the IMU from its mean specific force (``(n, 3)``, m/s^2, IMU FRD)
    over a window where the ship is level (or at the mean attitude the offsets are then
    relative to): f = C_n^b (0, 0, -g), so roll = atan2(-f_y, -f_z) and pitch =
    atan2(f_x, hypot(f_y, f_z)). On a level ship the IMU's roll and pitch are the mounting's
    whatever its heading offset (C_b^n = Rz(H + heading) Ry(pitch) Rx(roll)).

    The sigma is the spread of the means of ``piece_s`` pieces (sway and noise both) over
    the root of their number, divided by |f|: honest while the pieces are longer than the
    sway's correlation; at least 2 pieces are needed (ValueError otherwise)."""
    f = np.asarray(f_b_mps2, dtype=float)
    k = max(1, int(round(piece_s * rate_hz)))
    m = len(f) // k
    if m < 2:
        raise ValueError(f"{len(f)} samples: at least {2 * k} needed (two pieces of {piece_s:g} s)")
    means = f[: m * k].reshape(m, k, 3).mean(axis=1)
    fx, fy, fz = means.mean(axis=0).tolist()
    g = math.sqrt(fx * fx + fy * fy + fz * fz)
    sd = means.std(axis=0, ddof=1) / math.sqrt(m)
    roll = math.atan2(-fy, -fz)
    pitch = math.atan2(fx, math.hypot(fy, fz))
    # first order: d roll = (cos(roll) d f_y - sin(roll) d f_z) / |f_yz| (up to sign),
    # d pitch = (cos(pitch) d f_x - sin(pitch) d |f_yz|) / g, d |f_yz| ~ d f_z near level
    sx, sy, sz = sd.tolist()
    sigma_roll = math.hypot(math.cos(roll) * sy, math.sin(roll) * sz) / math.hypot(fy, fz)
    sigma_pitch = math.hypot(math.cos(pitch) * sx, math.sin(pitch) * sz) / g
    return TiltEstimate(roll, pitch, sigma_roll, sigma_pitch, m)
