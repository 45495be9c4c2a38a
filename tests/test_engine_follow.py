"""gyroservice.engine.follow: the attitude carried from an anchor with the gyro.

Against the trajectory's truth (settle motion, 1 kHz, error-free increments) and bit for
bit the same however the samples are split into calls (what replay's byte-for-byte
equality with the live loop rests on)."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site
from gyroservice.engine.follow import MINOR_S, SEGMENT_S, AttitudeFollower, angles
from gyroservice.samples import ImuBlock
from gyroservice.sim.imu import ImuErrors
from gyroservice.sim.trajectory import Motion, Sinusoid, Trajectory, named_motion, simulate_trajectory

SITE = Site.from_deg(45.0)
RATE = 1000.0
ANCHOR = 5003  # off the 5 ms and 50 ms grids


def _data(motion):
    traj = Trajectory(SITE, 0.02, -0.01, 1.0, motion)
    b = ImuBlock.concat(list(simulate_trajectory(traj, ImuErrors(), RATE, 30.0)))
    return traj, b.gyro_rad_s / RATE


@pytest.fixture(scope="module")
def settle():
    return _data(named_motion("settle"))


#: Roll and pitch 5 deg at the same 2 s period, 90 deg apart: coning (0.012 rad/s of net
#: rotation that only the coning sum turns into the right attitude).
CONING = Motion(
    roll=(Sinusoid(np.radians(5.0), 2.0, 0.0),), pitch=(Sinusoid(np.radians(5.0), 2.0, np.pi / 2),)
)


def _run(traj, dth, splits, evals):
    f = AttitudeFollower(SITE.earth_rate_ned_rad_s, RATE)
    f.anchor(traj.C_bn(ANCHOR / RATE).T, ANCHOR)
    out, pos = {}, ANCHOR
    for s in splits:
        out.update(f.advance(dth[pos:s], [e for e in evals if pos < e <= s]))
        pos = s
    return out


@pytest.mark.parametrize("motion", [named_motion("settle"), CONING], ids=["settle", "coning"])
def test_carried_attitude_against_the_truth(motion):
    """Bound (derived as in tests/test_strapdown.py, T = 25 s after the anchor): the
    third-order terms over segments, T |w|^2 |w'| SEGMENT_S^3 / 36, plus the coning inside
    a minor interval the sums leave out, T |w| |w'| MINOR_S^2 / 6."""
    traj, dth = _data(motion)
    evals = list(range(ANCHOR + 1, len(dth) + 1, 37))
    out = _run(traj, dth, [len(dth)], evals)
    terms = traj.motion.roll + traj.motion.pitch + traj.motion.yaw
    w = sum(s.amplitude * 2 * np.pi / s.period_s for s in terms) + 7.3e-5
    w_dot = sum(s.amplitude * (2 * np.pi / s.period_s) ** 2 for s in terms)
    T = (len(dth) - ANCHOR) / RATE
    bound = T * w**2 * w_dot * SEGMENT_S**3 / 36 + T * w * w_dot * MINOR_S**2 / 6
    errs = [
        np.linalg.norm(attitude_error_ned(angles(q[None])[0][3].T, traj.C_bn(c / RATE)))
        for c, q in out.items()
    ]
    assert len(errs) == len(evals) + 1 and max(errs) < bound


def test_bit_identical_however_the_samples_are_split(settle):
    traj, dth = settle
    evals = list(range(ANCHOR + 1, len(dth) + 1, 37))
    whole = _run(traj, dth, [len(dth)], evals)
    for seed in range(3):
        cuts = np.random.default_rng(seed).integers(ANCHOR + 1, len(dth), 300)
        split = _run(traj, dth, sorted(set(cuts.tolist())) + [len(dth)], evals)
        common = [c for c in whole if c in split]
        assert len(common) > len(evals) // 2
        assert all(np.array_equal(whole[c], split[c]) for c in common)
