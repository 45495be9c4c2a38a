"""The two-rate strapdown integration (gyroservice.strapdown) against the exact
increments of gyroservice.sim.trajectory at 1 kHz, and against itself at one sample per
major interval (the single-rate form it replaced).

The truth in the start body frame b0 (frozen in inertial space), for motions without
horizontal displacement (the local NED frame turns with the Earth only):
C_b^b0(t) = C_bn(0) exp([w_ie x] t) C_nb(t); alpha(T) = int_0^T C_b^b0 f_b dt and
A(T) = int_0^T (T - t) C_b^b0 f_b dt, by 4-point Gauss-Legendre per sample interval
(exact to float64 for these periods).

Error bounds (derived, with |w|, |w'| the largest body rate and its derivative of the
motion, T_M the major interval, t the elapsed time, |f| ~ g):
- attitude: the third-order terms the two-rate coning sum drops are at most
  |w|^2 |w'| T_M^4 / 36 per major interval (|[A, [A, B]]| / 12 with A = alpha_{l-1} <= |w| t_l
  and |alpha_{l-1} x dth_l| <= |w| |w'| t_l^2 dt), so t |w|^2 |w'| T_M^3 / 36 over t; plus
  float64 rounding, 10 ulp per sample;
- velocity: that attitude error times |alpha| <= g t; the dropped third-order rotation of
  the increments, t (|w| T_M)^3 |f| / 24; the coning part of the sample attitude left out
  of the increments' rotation (|beta| <= |w| |w'| T_M^3 / 6), t |w| |w'| T_M^3 |f| / 6;
- position: at most t times the velocity bound.
"""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
from gyroservice.earth import Site
from gyroservice.quat import exp_so3, quat_to_dcm, skew
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory
from gyroservice.strapdown import BodyFrameIntegrator, major_interval

SITE = Site.from_deg(45.0)
RATE = 1000.0
T_S = 20.0
ULP = np.finfo(float).eps
_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


def truth_b0(traj, t_ends):
    """C_b^b0, alpha, A at each of ``t_ends`` (whole seconds) from the exact rates."""
    dt = 1.0 / RATE
    n = int(round(t_ends[-1] * RATE))
    t_mid = (np.arange(n) + 0.5) * dt
    nodes = (t_mid[:, None] + 0.5 * dt * _GL_X[None, :]).reshape(-1)
    w_node = np.tile(0.5 * dt * _GL_W, n)
    _, f_b = traj.truth_rates(nodes)
    (r, p, y), _ = traj.euler_rad(nodes)
    C_nb = np.transpose(dcm_bn_from_euler(r, p, y), (0, 2, 1))
    w_ie = SITE.earth_rate_ned_rad_s
    th = np.linalg.norm(w_ie)
    K = skew(w_ie / th)
    s, c = np.sin(th * nodes), np.cos(th * nodes)
    E = np.eye(3)[None] + s[:, None, None] * K[None] + (1 - c)[:, None, None] * (K @ K)[None]
    g = np.einsum("ij,njk,nkl,nl->ni", traj.C_bn(0.0), E, C_nb, f_b)
    out = []
    for T in t_ends:
        m = nodes <= T
        alpha = (g[m] * w_node[m, None]).sum(0)
        A = (g[m] * ((T - nodes[m]) * w_node[m])[:, None]).sum(0)
        C = traj.C_bn(0.0) @ exp_so3(w_ie * T) @ traj.C_bn(T).T
        out.append((C, alpha, A))
    return out


def bounds(motion, T, T_M):
    """(attitude rad, velocity m/s) error bounds after T s (module docstring); |w|, |w'|
    from the sum of the axes' amplitudes (conservative)."""
    terms = motion.roll + motion.pitch + motion.yaw
    w = sum(s.amplitude * 2 * np.pi / s.period_s for s in terms) + 7.3e-5
    w_dot = sum(s.amplitude * (2 * np.pi / s.period_s) ** 2 for s in terms)
    g = SITE.gravity_mps2
    att = T * w**2 * w_dot * T_M**3 / 36 + 10 * ULP * T * RATE
    vel = (
        att * g * T
        + T * (w * T_M) ** 3 * g / 24
        + T * w * w_dot * T_M**3 * g / 6
        + 10 * ULP * g * T * T * RATE
    )
    return att, vel


@pytest.mark.parametrize("motion", ["quay", "settle"])
def test_two_rate_integration_against_the_exact_increments(motion):
    traj = Trajectory(SITE, 0.02, -0.01, 1.0, named_motion(motion))
    m = major_interval(int(RATE), 1.0 / RATE)
    assert m == 20  # 20 ms major intervals at 1 kHz
    integ = BodyFrameIntegrator(m)
    got = {}
    total = 0
    # 0.7 s blocks: major intervals straddle the calls (the carried open interval)
    for b in simulate_trajectory(traj, ImuErrors(), RATE, T_S, block_s=0.7):
        out = integ.integrate(b.gyro_rad_s / RATE, b.accel_mps2 / RATE, np.full(len(b), 1.0 / RATE))
        for i, e in enumerate(out["end"]):
            k = total + int(e) + 1
            if k % int(RATE) == 0:
                got[k // int(RATE)] = (out["C"][i], out["vel_b0"][i], out["pos_b0"][i])
        total += len(b)
    t_ends = sorted(got)
    assert t_ends == list(range(1, int(T_S) + 1))
    for T, (C, alpha, A) in zip(t_ends, truth_b0(traj, t_ends), strict=False):
        C_got, v_got, p_got = got[T]
        att_bound, vel_bound = bounds(traj.motion, T, m / RATE)
        assert np.linalg.norm(attitude_error_ned(C_got.T, C.T)) < att_bound
        assert np.linalg.norm(v_got - alpha) < vel_bound
        assert np.linalg.norm(p_got - A) < T * vel_bound
    # the latest-sample attitude is that of the last row when the block ends on one
    assert np.allclose(quat_to_dcm(integ.q[None])[0], got[int(T_S)][0], atol=1e-15)


def test_two_rate_equals_single_rate_to_the_dropped_terms():
    """The same data at one sample per major interval (the former single-rate
    integration) and at 20 ms: the same answer to the bounds above."""
    traj = Trajectory(SITE, 0.0, 0.0, 0.3, named_motion("settle"))
    res = {}
    for m in (1, 20):
        integ = BodyFrameIntegrator(m)
        for b in simulate_trajectory(traj, ImuErrors(), RATE, T_S, block_s=2.0):
            integ.integrate(b.gyro_rad_s / RATE, b.accel_mps2 / RATE, np.full(len(b), 1.0 / RATE))
        res[m] = (quat_to_dcm(integ.q[None])[0], integ.vel_b0, integ.pos_b0)
    att_bound, vel_bound = bounds(traj.motion, T_S, 0.02)
    assert np.linalg.norm(attitude_error_ned(res[1][0].T, res[20][0].T)) < att_bound
    assert np.linalg.norm(res[1][1] - res[20][1]) < vel_bound
    assert np.linalg.norm(res[1][2] - res[20][2]) < T_S * vel_bound
