"""Two-position runs: a stationary window, a turn about the local vertical, a second window.

The turn is a rotation of the body about the NED down axis by ``turn_deg`` over
``turn_s`` with a raised-cosine rate profile (zero rate and zero angular
acceleration at both ends, as a turntable or a careful operator gives):

    psi(t)  = theta (u - sin(2 pi u) / (2 pi)),   u = (t - t_turn) / turn_s
    psi'(t) = theta / turn_s (1 - cos(2 pi u))

so C_nb(t) = Rz(psi(t)) C_nb,1 and the final pose is the first with the yaw
increased by ``turn_deg`` (premultiplying by Rz adds to the 3-2-1 yaw exactly).
The gyros see the inertial body rate C_bn(t) (w_ie + psi' e_D); the accelerometers
see C_bn(t) (-g_n) (IMU at the centre of rotation). Sensor errors (eq. (32)-(33):
matrix, bias, white noise, bias instability drift) are applied sample by
sample and the bias-instability process runs continuously through the whole run.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from ..quat import exp_so3_n, rotate
from ..samples import ImuBlock
from .imu import ImuErrors, NoiseSource, Pose, measure


def final_pose(pose: Pose, turn_deg: float) -> Pose:
    """The pose after a turn of ``turn_deg`` about the local vertical (down axis)."""
    return replace(pose, yaw_rad=(pose.yaw_rad + np.radians(turn_deg)) % (2 * np.pi))


def two_position_truth(
    pose: Pose,
    t_s: np.ndarray,
    first_s: float,
    turn_deg: float,
    turn_s: float,
    axis_ned: ArrayLike = (0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """True (gyro rad/s, specific force m/s^2) in body FRD at the times ``t_s``.

    The turn is about the NED-fixed unit axis ``axis_ned`` (default: down, i.e. a
    heading change; another axis is for tests of degenerate geometry)."""
    th = np.radians(turn_deg)
    t = np.asarray(t_s, dtype=float)
    if turn_s > 0:
        u = np.clip((t - first_s) / turn_s, 0.0, 1.0)
        dpsi = th / turn_s * (1.0 - np.cos(2 * np.pi * u))
        dpsi[(u <= 0.0) | (u >= 1.0)] = 0.0
    else:
        u = (t >= first_s).astype(float)
        dpsi = np.zeros_like(u)
    psi = th * (u - np.sin(2 * np.pi * u) / (2 * np.pi))
    k = np.asarray(axis_ned, dtype=float)
    k = k / np.linalg.norm(k)
    w_ie = pose.site.earth_rate_ned_rad_s
    f_n = np.array([0.0, 0.0, -pose.site.gravity_mps2])
    C1_bn = pose.C_bn

    n = len(psi)
    E_t = exp_so3_n(-psi[:, None] * k[None, :])  # Exp(psi k)^T per sample

    def rot_t(v: np.ndarray) -> np.ndarray:
        return rotate(E_t, np.ascontiguousarray(v))

    w_n = np.broadcast_to(w_ie, (n, 3)) + dpsi[:, None] * k
    return rot_t(w_n) @ C1_bn.T, rot_t(np.broadcast_to(f_n, (n, 3))) @ C1_bn.T


def simulate_two_position(
    pose: Pose,
    errors: ImuErrors,
    rate_hz: float,
    first_s: float,
    turn_deg: float,
    turn_s: float,
    second_s: float,
    seed: int | None = 0,
    block_s: float = 10.0,
    t0_s: float = 0.0,
    axis_ned: ArrayLike = (0.0, 0.0, 1.0),
) -> Iterator[ImuBlock]:
    """Yield blocks of: ``first_s`` stationary at ``pose``, a turn of ``turn_deg``
    about the vertical over ``turn_s``, ``second_s`` stationary at
    :func:`final_pose`. Memory is one block."""
    if not (first_s > 0 and second_s > 0 and turn_s >= 0 and rate_hz > 0):
        raise ValueError("first_s and second_s must be > 0, turn_s >= 0, rate_hz > 0")
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n_total = int(round((first_s + turn_s + second_s) * rate_hz))
    per_block = max(1, int(round(block_s * rate_hz)))
    noise = NoiseSource(errors, dt, rng)
    k = 0
    while k < n_total:
        n = min(per_block, n_total - k)
        tr = (k + np.arange(n)) * dt  # time from the start of the run
        w_b, f_b = two_position_truth(pose, tr, first_s, turn_deg, turn_s, axis_ned)
        g, a = noise.output(tr, *measure(w_b, f_b, errors))
        yield ImuBlock(t0_s + tr, g, a, np.ones(n, dtype=bool))
        k += n
